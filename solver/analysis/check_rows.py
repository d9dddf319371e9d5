"""One row of a trust report (a named check with its value, threshold, verdict and sentence) as plain data, shared
by the report's own checks and the energy and joint-load checks."""

from __future__ import annotations

from typing import Any


def check_row(name: str, value: Any, threshold: Any, verdict: str, sentence: str, subject: str | None = None,
              **details: Any) -> dict[str, Any]:
    """One check as plain data (``details`` only when given)."""
    out = {"name": name, "subject": subject, "value": value, "threshold": threshold, "verdict": verdict,
           "sentence": sentence}
    if details:
        out["details"] = details
    return out
