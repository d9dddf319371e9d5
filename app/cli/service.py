"""`mrs serve`, `mrs worker` and `mrs migrate`: run the service, its workers, its migrations."""

from __future__ import annotations

import argparse
import gc
import logging
import signal
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pydantic-settings and uvicorn load only when a command runs
    import uvicorn

    from ..config import Settings


def _settings(args: argparse.Namespace) -> Settings:
    """The settings from the environment, with this command's flags on top."""
    from ..config import Settings

    overrides = {key: getattr(args, key) for key in ("database_url", "host", "port", "workers", "api_processes")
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


def _api_server(settings: Settings, args: argparse.Namespace) -> uvicorn.Server:
    """uvicorn serving the API: httptools with a bound on the request head (it would buffer a header of any size);
    the objects made so far frozen out of the garbage collector's full collections."""
    import uvicorn

    from ..http.main import create_app
    from ..http.protocol import limited_protocol

    config = uvicorn.Config(create_app(settings), host=settings.host, port=settings.port,
                            http=limited_protocol(settings.max_header_bytes),
                            log_level=args.log_level.lower(), access_log=args.access_log)
    # What the process holds now (modules, the app, its schemas: about 130 000 objects) lives as long as it does.
    # Frozen, a full collection scans only the objects made since, instead of pausing the process to scan them all
    # (gc.collect() took about 100 ms on a shared 2-core machine), a pause every request in flight waits out.
    gc.freeze()
    return uvicorn.Server(config)


def _terminate(_signum: int, _frame: Any) -> None:
    raise SystemExit(0)


def _serve_extra(args: argparse.Namespace, settings: Settings) -> int:
    """One extra API process of a `mrs serve` (its hidden ``--api-socket-fd``): serve on the inherited socket until
    SIGTERM, or until the parent is gone."""
    import socket
    import threading

    from .api_processes import stop_with_parent

    server = _api_server(settings, args)
    sock = socket.socket(fileno=args.api_socket_fd)
    parent_gone = threading.Event()
    if args.parent_pid is not None:
        stop_with_parent(args.parent_pid, parent_gone, lambda: setattr(server, "should_exit", True))
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:
        pass
    finally:
        parent_gone.set()
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    from ..store.migrate import upgrade
    from ..worker.processes import WorkerPool
    from .api_processes import ApiProcesses, default_count

    _logging(args.log_level)
    settings = _settings(args)
    # uvicorn restores and re-raises the handler it found; make SIGTERM end serve() through `finally`.
    signal.signal(signal.SIGTERM, _terminate)
    if args.api_socket_fd is not None:
        return _serve_extra(args, settings)
    upgrade(settings.database_url)
    refusal = open_access_refusal(settings, args.allow_open)
    if refusal:
        print(refusal, file=sys.stderr)
        return 2
    n_workers = 0 if args.no_worker else settings.workers
    n_api = settings.api_processes or default_count()
    server = _api_server(settings, args)
    sock = server.config.bind_socket()  # this process and the extra API processes accept on it
    extra = (ApiProcesses(n_api - 1, sock, settings.database_url, args.log_level, args.access_log)
             if n_api > 1 else None)
    pool = (WorkerPool(n_workers, settings.database_url, settings.shutdown_grace_seconds, log_level=args.log_level)
            if n_workers else None)
    try:
        if pool is not None:
            pool.start()
        if extra is not None:
            extra.start()
        server.run(sockets=[sock])
    except KeyboardInterrupt:
        pass
    finally:
        if extra is not None:
            extra.stop()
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
    serve.add_argument("--api-processes", type=int, default=None,
                       help="processes serving the API on the one port, so that requests use every core (default: "
                            "the cores, at most 4; MRS_API_PROCESSES); 1 serves in this process only")
    serve.add_argument("--log-level", default="info", help="debug, info, warning, error")
    serve.add_argument("--access-log", action="store_true", help="log every request")
    serve.add_argument("--allow-open", action="store_true", default=None,
                       help="listen on a non-loopback address although no API key exists (MRS_ALLOW_OPEN)")
    serve.add_argument("--api-socket-fd", type=int, default=None, help=argparse.SUPPRESS)
    serve.add_argument("--parent-pid", type=int, default=None, help=argparse.SUPPRESS)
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
