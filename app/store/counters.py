"""The service's monotonic counts in the ``counters`` table: claims, retries, lease expiries and the buckets of the
solve-seconds and iteration histograms per method. The queue adds to them in the transaction of the change they
count, so a count is never lost nor doubled; ``GET /metrics`` reads them (app/http/metrics.py).

A row is (name, labels, value) with ``labels`` the canonical JSON of its Prometheus labels; a histogram is stored
as ``<name>_in_bucket`` rows with an ``le`` label that count the observations of that bucket alone (so one
observation writes one bucket row, not one per bucket above it), ``<name>_sum`` and ``<name>_count``;
:func:`cumulative_buckets` turns them into the cumulative buckets Prometheus exposes. Cumulative ``<name>_bucket``
rows (as a database of migration 0008 may hold) are added to them."""

from __future__ import annotations

import functools
import json
import math
from typing import Any, Iterable, Mapping

from sqlalchemy import Connection, Engine, select
from sqlalchemy.dialects import postgresql, sqlite

from .models import Counter

CLAIMS = "mrs_claims"
RETRIES = "mrs_retries"
LEASE_EXPIRIES = "mrs_lease_expiries"
SOLVE_SECONDS = "mrs_solve_seconds"
ITERATIONS = "mrs_solve_iterations"
#: Upper bounds of each histogram's buckets (then +Inf).
BUCKETS: dict[str, tuple[float, ...]] = {
    SOLVE_SECONDS: (0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0, 3600.0),
    ITERATIONS: (5, 10, 20, 50, 100, 200, 500, 1000, 3000, 10000),
}


def labels_key(labels: Mapping[str, str] | None = None) -> str:
    """The canonical JSON of a label set (sorted keys), the table's second key."""
    return _canonical(tuple(sorted((labels or {}).items())))


@functools.lru_cache(maxsize=1024)
def _canonical(items: tuple[tuple[str, str], ...]) -> str:
    return json.dumps(dict(items), separators=(",", ":"))


def _le(bound: float) -> str:
    return "+Inf" if math.isinf(bound) else repr(float(bound))


def observation(name: str, value: float, labels: Mapping[str, str]) -> dict[tuple[str, str], float]:
    """The increments that one histogram observation makes: its own bucket (the lowest bound at or above it), sum,
    count."""
    bound = next(b for b in (*BUCKETS[name], math.inf) if value <= b)
    return {(f"{name}_sum", labels_key(labels)): float(value), (f"{name}_count", labels_key(labels)): 1.0,
            (f"{name}_in_bucket", labels_key({**labels, "le": _le(bound)})): 1.0}


def cumulative_buckets(name: str, stored: Mapping[str, Mapping[str, float]]) -> dict[str, list[tuple[str, float]]]:
    """Per method, the histogram's cumulative (le, count) buckets in bound order, from the stored rows."""
    bounds = [_le(b) for b in (*BUCKETS[name], math.inf)]
    own: dict[str, dict[str, float]] = {}
    cumulative: dict[str, dict[str, float]] = {}
    for suffix, into in (("_in_bucket", own), ("_bucket", cumulative)):
        for key, value in stored.get(f"{name}{suffix}", {}).items():
            labels = json.loads(key)
            into.setdefault(labels["method"], {})[labels["le"]] = value
    out: dict[str, list[tuple[str, float]]] = {}
    for method in sorted({*own, *cumulative}):
        running, buckets = 0.0, []
        for le in bounds:
            running += own.get(method, {}).get(le, 0.0)
            buckets.append((le, running + cumulative.get(method, {}).get(le, 0.0)))
        out[method] = buckets
    return out


def solve_observations(method: str, result: Mapping[str, Any] | None) -> dict[tuple[str, str], float]:
    """A finished job's solve seconds and IPOPT iterations (from its result's ``stats``), when it has them."""
    stats = (result or {}).get("stats") or {}
    out: dict[tuple[str, str], float] = {}
    for name, key in ((SOLVE_SECONDS, "total_seconds"), (ITERATIONS, "iterations")):
        value = stats.get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0:
            out.update(observation(name, float(value), {"method": method}))
    return out


def add(conn: Connection, increments: Mapping[tuple[str, str], float] | Iterable[tuple[str, str]]) -> None:
    """Add to counters in the caller's transaction (a bare iterable of keys adds 1 to each)."""
    items = dict(increments) if isinstance(increments, Mapping) else {key: 1.0 for key in increments}
    if not items:
        return
    rows = [{"name": n, "labels": lab, "value": v} for (n, lab), v in items.items()]
    conn.execute(_upsert(conn.dialect.name), rows)


@functools.lru_cache(maxsize=None)
def _upsert(dialect_name: str) -> Any:
    """The dialect's INSERT ... ON CONFLICT that adds to a counter (built once: it runs in every claim and finish)."""
    dialect = postgresql if dialect_name == "postgresql" else sqlite
    stmt = dialect.insert(Counter)
    return stmt.on_conflict_do_update(index_elements=["name", "labels"],
                                      set_={"value": Counter.value + stmt.excluded.value})


def read(engine: Engine) -> dict[str, dict[str, float]]:
    """Every counter: name -> {labels JSON: value}."""
    with engine.connect() as conn:
        rows = conn.execute(select(Counter.name, Counter.labels, Counter.value)).all()
    out: dict[str, dict[str, float]] = {}
    for name, labels, value in rows:
        out.setdefault(name, {})[labels] = float(value)
    return out
