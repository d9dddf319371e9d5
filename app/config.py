"""Service settings (pydantic-settings): every value can be set by an ``MRS_``-prefixed environment variable.

The CLI flags (``--database-url``, ``--host``, ...) override the environment for one run.
"""

from __future__ import annotations

from functools import lru_cache

from pydantic import ByteSize, Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Configuration of the API and the workers (defaults suit one machine with SQLite)."""

    model_config = SettingsConfigDict(env_prefix="MRS_", extra="ignore")

    database_url: str = Field("sqlite:///./mrs.db", description="SQLAlchemy URL of the job store")
    host: str = Field("127.0.0.1", description="address `mrs serve` listens on")
    port: int = Field(8000, description="port `mrs serve` listens on")
    workers: int = Field(1, ge=0, description="worker processes started by `mrs serve`")
    api_processes: int | None = Field(None, ge=1, le=64, description="processes `mrs serve` serves the API with, "
                                      "on one listening socket; none: the machine's cores, at most 4")
    allow_open: bool = Field(False, description="let `mrs serve` listen on a non-loopback address with no API key")
    max_body_bytes: int = Field(20 * 1024 * 1024, ge=1024, description="largest accepted request body")
    max_header_bytes: int = Field(64 * 1024, ge=1024, description="largest accepted request line plus header fields")
    max_headers: int = Field(100, ge=10, description="most header fields a request may have")
    max_attempts: int = Field(3, ge=1, le=100, description="claims of a job before a lost worker fails it")
    lease_seconds: float = Field(30.0, gt=0, description="a running job's lease; renewed by heartbeat")
    heartbeat_seconds: float = Field(5.0, gt=0, description="interval of the worker's lease renewal")
    poll_seconds: float = Field(0.025, gt=0, description="idle worker's wait between looks at the queue on PostgreSQL "
                                "(a cheap read); on a SQLite file it looks after each commit, at least every second")
    sweep_seconds: float = Field(2.0, gt=0, description="interval of the expired-lease sweep")
    progress_seconds: float = Field(0.25, gt=0, description="least interval of progress writes/cancel checks")
    max_time_limit: float | None = Field(None, gt=0, description="cap on a job's max_wall_time (s); none: no cap")
    bunch_size: int = Field(8, ge=1, le=64, description="after quick jobs, a worker claims up to this many queued "
                            "jobs at once and solves them one after the other (1: one job at a time)")
    shutdown_grace_seconds: float = Field(
        5.0, ge=0, description="on SIGTERM a worker lets its job run this long, then hands it back")
    worker_seen_seconds: float = Field(60.0, gt=0, description="/health lists workers seen within this window")
    compress_min_bytes: int = Field(4096, ge=0, description="JSON blobs at least this large are zlib-compressed")
    max_job_memory: ByteSize | None = Field(ByteSize(8 * 1024**3), description="address-space limit of one solve "
                                            "process (bytes or e.g. 4GiB); none: no limit")
    solve_nice: int = Field(10, ge=0, le=19, description="niceness a solve process adds to its worker's, so that "
                            "solving leaves the CPU to the API first (0: same priority)")
    group_processes: int | None = Field(None, ge=1, le=64, description="independent groups of a job (both legs) "
                                        "solved at once in forked processes; none: the machine's cores when it "
                                        "runs a single worker (`mrs serve --workers 1`, `mrs worker`), else 1")
    max_job_variables: int = Field(2_000_000, ge=1, description="largest accepted problem, in NLP variables plus "
                                                               "constraint rows (estimated at submission)")
    key_cache_seconds: float = Field(2.0, ge=0, description="how long an API process trusts its last look-up of "
                                     "an API key, and of whether any key exists: a key created or revoked takes "
                                     "effect within this time (0: look up on every request)")
    max_wait_seconds: float = Field(30.0, ge=0, le=30.0, description="longest a long poll (GET /jobs/{id}?wait=) "
                                    "is held, whatever it asks for (e.g. below a proxy's idle timeout; 0: never)")
    max_active_jobs_per_key: int = Field(100, ge=1, description="queued plus running jobs one API key may have")
    max_batch_jobs: int = Field(1000, ge=1, description="most jobs one batch may hold (POST /batches)")
    max_stored_bytes_per_key: ByteSize = Field(ByteSize(1024**3), description="problem and result bytes one API "
                                               "key may keep stored")
    retention_days: float | None = Field(30.0, gt=0, description="finished jobs are deleted this long after they "
                                                                "finished; none: kept")


@lru_cache
def get_settings() -> Settings:
    """The settings from the environment (cached; tests build their own ``Settings``)."""
    return Settings()
