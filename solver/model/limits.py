"""The problem schema's name and the size limits of an accepted request (no numerics: the CLI reads them too)."""

from __future__ import annotations

SCHEMA = "muscle-redundancy/gait-data@1"

#: Size limits on accepted problems (the service enforces them before queueing).
MIN_FRAMES = 4
MAX_FRAMES = 20_000
MAX_MUSCLES = 300
MAX_DOFS = 60
#: Size limits on the options that set a solve's resolution.
MAX_MESH_INTERVALS = 5000
MAX_NODES = 2000
