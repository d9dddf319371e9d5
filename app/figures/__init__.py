"""Static figures of a result for papers (``mrs plot``, ``GET /jobs/{id}/figure.svg``): what to draw in
:mod:`.series` (numpy only), how in :mod:`.draw` (matplotlib, the optional ``figures`` extra, loaded on first use)."""

from __future__ import annotations

import importlib.util

from solver import api

from .series import KINDS, FigureSpec, NoFigureData, figure_spec

__all__ = ["FORMATS", "KINDS", "UNAVAILABLE", "FigureSpec", "NoFigureData", "available", "figure_spec", "render"]

FORMATS = ("svg", "pdf", "png")
#: Why there are no figures, for the CLI's error and the service's 501.
UNAVAILABLE = ("figures need matplotlib, the optional figures extra, which is not installed "
               "(pip install 'muscle-redundancy-service[figures]')")


def available() -> bool:
    """Whether matplotlib is installed (without importing it)."""
    return importlib.util.find_spec("matplotlib") is not None


def render(result: api.Result, data: api.GaitData | None, kind: str = "activations", fmt: str = "svg") -> bytes:
    """The figure of ``kind`` as ``fmt`` bytes; NoFigureData when there is nothing to draw, RuntimeError
    (:data:`UNAVAILABLE`) without matplotlib."""
    spec = figure_spec(result, data, kind)
    if not available():
        raise RuntimeError(UNAVAILABLE)
    from .draw import render as draw

    return draw(spec, fmt)
