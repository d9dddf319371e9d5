"""`mrs serve`, `mrs worker` and `mrs migrate`: run the service, its workers, its migrations."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pydantic-settings loads only when a command runs
    from ..config import Settings


def _settings(args: argparse.Namespace) -> Settings:
    """The settings from the environment, with this command's flags on top."""
    from ..config import Settings

    overrides = {key: getattr(args, key) for key in ("database_url", "host", "port", "workers")
                 if getattr(args, key, None) is not None}
    return Settings(**overrides)


def _logging(level: str = "INFO") -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def cmd_migrate(args: argparse.Namespace) -> int:
    from ..store.migrate import current_revision, upgrade

    settings = _settings(args)
    upgrade(settings.database_url)
    print(f"database at revision {current_revision(settings.database_url)}")
    return 0


def open_access_refusal(settings: Settings, allow_open: bool | None) -> str | None:
    """Why `mrs serve` must not start open to the network: no API key, a non-loopback address, not allowed."""
    import ipaddress

    from ..store.db import make_engine
    from ..store.keys import KeyStore

    host = settings.host.strip("[]")
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if loopback or allow_open or settings.allow_open:
        return None
    engine = make_engine(settings.database_url, pool_size=1)
    try:
        if KeyStore(engine).any_active():
            return None
    finally:
        engine.dispose()
    return (f"refusing to listen on {settings.host} with no API key: anyone who reaches the port could read, "
            "cancel and delete every job. Create a key (`mrs keys create NAME --admin`), or pass --allow-open "
            "(MRS_ALLOW_OPEN=1) to serve without access control.")


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from ..http.main import create_app
    from ..http.protocol import limited_protocol
    from ..store.migrate import upgrade
    from ..worker.processes import WorkerPool

    _logging(args.log_level)
    settings = _settings(args)
    upgrade(settings.database_url)
    refusal = open_access_refusal(settings, args.allow_open)
    if refusal:
        print(refusal, file=sys.stderr)
        return 2
    n_workers = 0 if args.no_worker else settings.workers

    def terminate(_signum: int, _frame: Any) -> None:
        raise SystemExit(0)

    # uvicorn restores and re-raises the handler it found; make SIGTERM end serve() through `finally`.
    signal.signal(signal.SIGTERM, terminate)
    pool = (WorkerPool(n_workers, settings.database_url, settings.shutdown_grace_seconds, log_level=args.log_level)
            if n_workers else None)
    try:
        if pool is not None:
            pool.start()
        # httptools with a bound on the request head (it would buffer a header of any size)
        config = uvicorn.Config(create_app(settings), host=settings.host, port=settings.port,
                                http=limited_protocol(settings.max_header_bytes),
                                log_level=args.log_level.lower(), access_log=args.access_log)
        uvicorn.Server(config).run()
    except KeyboardInterrupt:
        pass
    finally:
        if pool is not None:
            pool.stop()
    return 0


def cmd_worker(args: argparse.Namespace) -> int:
    _logging(args.log_level)
    settings = _settings(args)
    if args.concurrency > 1:
        from ..worker.processes import WorkerPool

        pool = WorkerPool(args.concurrency, settings.database_url, settings.shutdown_grace_seconds,
                          log_level=args.log_level)

        def stop(_signum: int, _frame: Any) -> None:
            pool.request_stop()

        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)
        pool.start()
        pool.wait()
        pool.stop()
        return 0
    from ..worker.loop import Worker

    worker = Worker(settings, parent_pid=args.parent_pid)
    worker.install_signal_handlers()
    worker.run(max_jobs=args.max_jobs)
    return 0


def _database_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--database-url", default=None,
                        help="SQLAlchemy URL of the job store (default: MRS_DATABASE_URL or sqlite:///./mrs.db)")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the service commands to the ``mrs`` parser."""
    serve = sub.add_parser("serve", help="run the HTTP API and its worker processes")
    serve.add_argument("--host", default=None, help="listen address (default 127.0.0.1, MRS_HOST)")
    serve.add_argument("--port", type=int, default=None, help="listen port (default 8000, MRS_PORT)")
    serve.add_argument("--workers", type=int, default=None, help="worker processes to start (default 1, MRS_WORKERS)")
    serve.add_argument("--no-worker", action="store_true", help="start no worker (run `mrs worker` elsewhere)")
    serve.add_argument("--log-level", default="info", help="debug, info, warning, error")
    serve.add_argument("--access-log", action="store_true", help="log every request")
    serve.add_argument("--allow-open", action="store_true", default=None,
                       help="listen on a non-loopback address although no API key exists (MRS_ALLOW_OPEN)")
    _database_arg(serve)
    serve.set_defaults(func=cmd_serve)

    worker = sub.add_parser("worker", help="run standalone workers against the configured database")
    worker.add_argument("--concurrency", type=int, default=1, help="worker processes (default 1)")
    worker.add_argument("--log-level", default="info")
    worker.add_argument("--parent-pid", type=int, default=None, help=argparse.SUPPRESS)
    worker.add_argument("--max-jobs", type=int, default=None, help=argparse.SUPPRESS)
    _database_arg(worker)
    worker.set_defaults(func=cmd_worker)

    migrate = sub.add_parser("migrate", help="apply the database migrations and exit")
    _database_arg(migrate)
    migrate.set_defaults(func=cmd_migrate)
