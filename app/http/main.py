"""The FastAPI application factory and its lifespan. The API only validates, queues and reads: workers solve."""

from __future__ import annotations

from contextlib import asynccontextmanager
from pathlib import Path
from typing import AsyncIterator

import anyio.to_thread
from fastapi import FastAPI
from fastapi.routing import APIRoute
from fastapi.staticfiles import StaticFiles

from ..config import Settings, get_settings
from ..store.db import make_engine
from ..store.keys import KeyStore
from ..store.queue import Queue
from . import docs, errors
from .bodylimit import BodySizeLimit
from .headerlimit import HeaderLimit
from .job_watch import JobWatcher
from .keycache import KeyCache
from .pages import routes as pages
from .routes import batch_imports, batches, calibrations, figures, jobs, opensim, service

API_THREADS = 8
STATIC_DIR = Path(__file__).parent / "static"

DESCRIPTION = """Solves the muscle redundancy problem (static optimization, the De Groote et al. 2016
direct-collocation formulations, planar-leg parameter optimization) as queued jobs.

POST gait data to `/jobs`, poll `/jobs/{id}`, fetch `/jobs/{id}/result`. Every invalid request gets
a 422 whose `detail[].field` names the offending field."""


def operation_id(route: APIRoute) -> str:
    """OpenAPI operation ids are the route functions' names (``create_job``, ``get_health``, ...)."""
    return route.name


def create_app(settings: Settings | None = None) -> FastAPI:
    """The API on ``settings`` (default: from the environment); its engine lives as long as the app runs."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # Few threads for the sync routes: each request is short, and dozens of threads only fight for the GIL.
        anyio.to_thread.current_default_thread_limiter().total_tokens = API_THREADS
        engine = make_engine(settings.database_url, pool_size=API_THREADS)
        app.state.queue = Queue(engine, settings.compress_min_bytes)
        app.state.job_watcher = JobWatcher(engine)
        app.state.settings = settings
        app.state.keys = KeyStore(engine)
        app.state.key_cache = KeyCache(app.state.keys, settings.key_cache_seconds)
        try:
            yield
        finally:
            engine.dispose()

    app = FastAPI(title="Muscle redundancy service", version="0.1.0", description=DESCRIPTION, lifespan=lifespan,
                  generate_unique_id_function=operation_id, docs_url=None, redoc_url=None)
    errors.install(app)
    docs.install(app)
    app.include_router(jobs.router)
    app.include_router(batch_imports.router)  # before /batches/{id}, which would take /batches/import
    app.include_router(batches.router)
    app.include_router(figures.router)
    app.include_router(calibrations.router)
    app.include_router(opensim.router)
    app.include_router(service.router)
    app.include_router(pages.router)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(HeaderLimit, max_bytes=settings.max_header_bytes, max_count=settings.max_headers)
    return app
