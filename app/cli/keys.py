"""`mrs keys create|list|revoke`: manage the API keys (the token is printed once; only its hash is stored)."""

from __future__ import annotations

import argparse
import sys


def _store(args: argparse.Namespace):  # noqa: ANN202 - KeyStore, imported late
    from ..config import Settings
    from ..store.db import make_engine
    from ..store.keys import KeyStore
    from ..store.migrate import upgrade

    url = args.database_url or Settings().database_url
    upgrade(url)
    return KeyStore(make_engine(url, pool_size=1))


def cmd_create(args: argparse.Namespace) -> int:
    key, token = _store(args).create(args.name, admin=args.admin)
    print(f"created key {key['id']} ({key['name']}{', admin' if key['admin'] else ''}); its token, shown only now:",
          file=sys.stderr)
    print(token)
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    print(f"{'id':<34}{'name':<24}{'admin':<7}{'created':<27}revoked")
    for key in _store(args).list():
        revoked = key["revoked_at"].isoformat(timespec="seconds") if key["revoked_at"] else "-"
        print(f"{key['id']:<34}{key['name'][:22]:<24}{'yes' if key['admin'] else 'no':<7}"
              f"{key['created_at'].isoformat(timespec='seconds'):<27}{revoked}")
    return 0


def cmd_revoke(args: argparse.Namespace) -> int:
    if _store(args).revoke(args.id):
        print(f"revoked key {args.id}")
        return 0
    print(f"no active key {args.id}", file=sys.stderr)
    return 1


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``mrs keys`` to the ``mrs`` parser."""
    keys = sub.add_parser("keys", help="create, list and revoke API keys")
    keys_sub = keys.add_subparsers(dest="keys_command", required=True)
    for name, func, helptext in (("create", cmd_create, "create a key and print its token"),
                                 ("list", cmd_list, "list the keys"),
                                 ("revoke", cmd_revoke, "revoke a key (its jobs are kept)")):
        cmd = keys_sub.add_parser(name, help=helptext)
        cmd.add_argument("--database-url", default=None, help="SQLAlchemy URL (default: MRS_DATABASE_URL)")
        cmd.set_defaults(func=func)
        if name == "create":
            cmd.add_argument("name", help="who or what the key is for")
            cmd.add_argument("--admin", action="store_true", help="the key sees and changes every job")
        elif name == "revoke":
            cmd.add_argument("id", help="the key's id (from `mrs keys list`)")
