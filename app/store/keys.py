"""API keys: created with a random token shown once, stored as the token's sha256, looked up per request."""

from __future__ import annotations

import hashlib
import secrets
import uuid
from typing import Any

from sqlalchemy import Engine, bindparam, insert, select, update

from .models import ApiKey, utcnow

#: Tokens start with this, so a leaked one is recognizable (e.g. by secret scanners).
TOKEN_PREFIX = "mrs_"

#: The per-request reads, built once (a request only binds the hash).
_ANY_ACTIVE = select(ApiKey.id).where(ApiKey.revoked_at.is_(None)).limit(1)
_ACTIVE_BY_HASH = select(*ApiKey.__table__.c).where(ApiKey.token_sha256 == bindparam("sha256"),
                                                    ApiKey.revoked_at.is_(None))


def token_hash(token: str) -> str:
    """The stored form of a token (a 256-bit random token needs no slow hash)."""
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).hexdigest()


def _public(row: Any) -> dict[str, Any]:
    return {k: v for k, v in dict(row).items() if k != "token_sha256"}


class KeyStore:
    """Create, list, revoke and look up API keys on one engine."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine

    def create(self, name: str, admin: bool = False) -> tuple[dict[str, Any], str]:
        """A new key and its token (the token is not stored and cannot be shown again)."""
        token = TOKEN_PREFIX + secrets.token_urlsafe(32)
        values = dict(id=uuid.uuid4().hex, name=name, token_sha256=token_hash(token), admin=admin,
                      created_at=utcnow(), revoked_at=None)
        with self.engine.begin() as conn:
            row = conn.execute(insert(ApiKey).values(**values).returning(*ApiKey.__table__.c)).mappings().one()
        return _public(row), token

    def list(self) -> list[dict[str, Any]]:
        with self.engine.connect() as conn:
            rows = conn.execute(select(*ApiKey.__table__.c).order_by(ApiKey.created_at)).mappings().all()
        return [_public(r) for r in rows]

    def revoke(self, key_id: str) -> bool:
        """Revoke a key (its jobs stay); False when there is no such active key."""
        with self.engine.begin() as conn:
            row = conn.execute(update(ApiKey).where(ApiKey.id == key_id, ApiKey.revoked_at.is_(None))
                               .values(revoked_at=utcnow()).returning(ApiKey.id)).first()
        return row is not None

    def any_active(self) -> bool:
        """Whether any key is active (none: the service is open)."""
        with self.engine.connect() as conn:
            return conn.execute(_ANY_ACTIVE).first() is not None

    def lookup(self, token: str) -> dict[str, Any] | None:
        """The active key whose token this is, or None."""
        with self.engine.connect() as conn:
            row = conn.execute(_ACTIVE_BY_HASH, {"sha256": token_hash(token)}).mappings().first()
        return _public(row) if row else None
