"""The real OpenSim inputs beside the checkout (``../shared/data``), built in one place.

Tests that read them carry ``needs_shared_data`` (the ``shared_data`` marker plus a skip with a
reason when the folder is absent, as on a user's machine), so ``-m "not shared_data"`` leaves them out.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

#: Apply to a test, a class, or a module (``pytestmark = needs_shared_data``).
needs_shared_data = [
    pytest.mark.shared_data,
    pytest.mark.skipif(not SHARED_DATA.is_dir(),
                       reason=f"the shared OpenSim data is not at {SHARED_DATA} (it sits beside the checkout)"),
]


def shared_path(name: str) -> Path:
    """The path of one shared file (``gait2392_walk_r.json``, ...)."""
    return SHARED_DATA / name


def load_shared(name: str) -> dict[str, Any]:
    """One shared problem file as parsed JSON; skips the calling test when it is missing."""
    path = shared_path(name)
    if not path.exists():
        pytest.skip(f"shared data file {path} not found")
    return json.loads(path.read_text())
