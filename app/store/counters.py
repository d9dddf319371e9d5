"""The service's monotonic counts in the ``counters`` table: claims, retries, lease expiries and the buckets of the
solve-seconds and iteration histograms per method. The queue adds to them in the transaction of the change they
count, so a count is never lost nor doubled; ``GET /metrics`` reads them (app/http/metrics.py).

A row is (name, labels, value) with ``labels`` the canonical JSON of its Prometheus labels; a histogram is stored
as Prometheus exposes it: cumulative ``<name>_bucket`` rows with an ``le`` label, ``<name>_sum`` and
``<name>_count``."""

from __future__ import annotations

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
    return json.dumps(dict(sorted((labels or {}).items())), separators=(",", ":"))


def _le(bound: float) -> str:
    return "+Inf" if math.isinf(bound) else repr(float(bound))


def observation(name: str, value: float, labels: Mapping[str, str]) -> dict[tuple[str, str], float]:
    """The increments that one histogram observation makes: every bucket whose bound it is within, sum, count."""
    out = {(f"{name}_sum", labels_key(labels)): float(value), (f"{name}_count", labels_key(labels)): 1.0}
    for bound in (*BUCKETS[name], math.inf):
        if value <= bound:
            out[(f"{name}_bucket", labels_key({**labels, "le": _le(bound)}))] = 1.0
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
    dialect = postgresql if conn.dialect.name == "postgresql" else sqlite
    stmt = dialect.insert(Counter)
    stmt = stmt.on_conflict_do_update(index_elements=["name", "labels"],
                                      set_={"value": Counter.value + stmt.excluded.value})
    conn.execute(stmt, rows)


def read(engine: Engine) -> dict[str, dict[str, float]]:
    """Every counter: name -> {labels JSON: value}."""
    with engine.connect() as conn:
        rows = conn.execute(select(Counter.name, Counter.labels, Counter.value)).all()
    out: dict[str, dict[str, float]] = {}
    for name, labels, value in rows:
        out.setdefault(name, {})[labels] = float(value)
    return out
