"""The one error of bad input: a problem or option that cannot be solved, with the field it concerns and why."""

from __future__ import annotations


class ProblemError(ValueError):
    """A problem or option that cannot be solved, with the field it concerns and why."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason
