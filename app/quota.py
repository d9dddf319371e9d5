"""Per-key quotas, checked at submission: queued plus running jobs, and stored bytes (429 when over)."""

from __future__ import annotations

from .config import Settings
from .store.queue import Queue

#: Seconds a client over its active-job quota is asked to wait (``Retry-After``): about what a small job takes,
#: so a client retrying then finds a slot as soon as its jobs finish, without polling every few milliseconds.
ACTIVE_RETRY_SECONDS = 30


class QuotaExceeded(Exception):
    """A submission over its key's quota (answered 429 with this message, and ``Retry-After`` when waiting helps)."""

    def __init__(self, message: str, retry_after: int | None = None) -> None:
        super().__init__(message)
        self.retry_after = retry_after


def check(queue: Queue, settings: Settings, owner: str, new_bytes: int, jobs: int = 1) -> None:
    """Raise :class:`QuotaExceeded` if ``owner`` may not queue ``jobs`` jobs of ``new_bytes`` more in all.

    The active cap counts jobs, and is checked before the submission: a batch submitted under the cap is queued
    whole even when it takes the key past the cap (fair claiming keeps it from delaying the other keys)."""
    active, stored = queue.usage(owner)
    if active >= settings.max_active_jobs_per_key:
        before = "" if jobs == 1 else f" before submitting a batch of {jobs}"
        raise QuotaExceeded(f"this key has {active} queued or running jobs; the limit is "
                            f"{settings.max_active_jobs_per_key} (MRS_MAX_ACTIVE_JOBS_PER_KEY): wait for some to "
                            f"finish{before}", retry_after=ACTIVE_RETRY_SECONDS)
    limit = int(settings.max_stored_bytes_per_key)
    if stored + new_bytes > limit:
        what = "job" if jobs == 1 else f"batch of {jobs} jobs"
        raise QuotaExceeded(f"this key stores {stored:,} bytes and the {what} adds {new_bytes:,}; the limit is "
                            f"{limit:,} (MRS_MAX_STORED_BYTES_PER_KEY): delete finished jobs first")  # no Retry-After
