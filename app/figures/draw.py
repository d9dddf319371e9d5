"""Draw a :class:`FigureSpec` with matplotlib (the optional ``figures`` extra) as SVG, PDF or PNG bytes.

Vector output keeps its text as text (SVG ``<text>``, PDF TrueType), so a journal's editor can restyle it; each
curve's SVG group carries the spec's ``gid``. Only this module imports matplotlib, and only when called."""

from __future__ import annotations

import io
import math
import threading

from .series import FigureSpec

#: Small multiples per row; a group of more panels wraps onto further rows.
COLUMNS = 6
PANEL_INCHES = (1.9, 1.35)
STYLE = {"model": dict(color="#1f4e9c", lw=1.2), "excitation": dict(color="#7a9cd6", lw=0.9, ls="--"),
         "passive": dict(color="#c07000", lw=0.9, ls="--"), "emg": dict(color="#2b2b2b", lw=0.9, ls=":"),
         "ultrasound": dict(color="#b2182b", lw=1.0, ls="-.", marker="o", ms=1.5, markevery=0.05),
         "id": dict(color="#2b2b2b", lw=0.9, ls="--"), "second": dict(color="#1b7837", lw=1.0, ls="--"),
         "third": dict(color="#762a83", lw=1.0, ls=":")}
RC = {"svg.fonttype": "none", "pdf.fonttype": 42, "ps.fonttype": 42, "font.size": 7, "axes.titlesize": 7,
      "axes.labelsize": 7, "xtick.labelsize": 6, "ytick.labelsize": 6, "legend.fontsize": 6,
      "axes.spines.top": False, "axes.spines.right": False, "svg.hashsalt": "mrs"}
FORMATS = ("svg", "pdf", "png")

# rcParams are process-wide: one figure at a time (the API may render from several threads).
_lock = threading.Lock()


def render(spec: FigureSpec, fmt: str = "svg") -> bytes:
    """The figure as bytes of ``fmt`` (svg, pdf or png at 300 dpi)."""
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    import matplotlib
    from matplotlib.figure import Figure

    with _lock, matplotlib.rc_context(RC):
        rows = [max(1, math.ceil(len(g.panels) / COLUMNS)) for g in spec.groups]
        ncols = min(COLUMNS, max(len(g.panels) for g in spec.groups))
        fig = Figure(figsize=(PANEL_INCHES[0] * ncols + 0.6, PANEL_INCHES[1] * sum(rows) + 0.35 * len(rows) + 0.6),
                     layout="constrained")
        fig.suptitle(spec.title, fontsize=9)
        subfigs = fig.subfigures(len(spec.groups), 1, height_ratios=rows, squeeze=False)[:, 0]
        for subfig, group, nrows in zip(subfigs, spec.groups, rows):
            _draw_group(subfig, spec, group, nrows, ncols)
        handles, labels = _legend_entries(fig)
        if handles:
            fig.legend(handles, labels, loc="outside lower center", ncols=len(handles), frameon=False)
        out = io.BytesIO()
        metadata = {"Date": None} if fmt in ("svg", "pdf") else None
        fig.savefig(out, format=fmt, dpi=300, metadata=metadata)
    return out.getvalue()


def _draw_group(subfig, spec: FigureSpec, group, nrows: int, ncols: int) -> None:  # noqa: ANN001 - matplotlib types
    if group.heading:
        subfig.suptitle(group.heading, fontsize=8, x=0.01, ha="left", fontweight="bold")
    axes = subfig.subplots(nrows, ncols, sharex=True, squeeze=False)
    t = spec.time
    for k, ax in enumerate(axes.flat):
        if k >= len(group.panels):
            ax.set_visible(False)
            continue
        panel = group.panels[k]
        for line in panel.lines:
            ax.plot(t, line.y, label=line.label, gid=line.gid, **STYLE.get(line.role, STYLE["model"]))
        if spec.bounds is not None:
            for b in spec.bounds:
                ax.axhline(b, color="#999999", lw=0.6, ls=(0, (2, 2)), gid=None)
        for n, (name, when) in enumerate(spec.events):
            ax.axvline(when, color="#4d9221", lw=0.7, ls="-", label=name, gid=f"event-{panel.title}-{n}")
            if k == 0:
                ax.annotate(name, (when, 1.0), xycoords=("data", "axes fraction"), fontsize=5, rotation=90,
                            va="top", ha="right", color="#4d9221")
        if spec.ylim is not None:
            low, high = spec.ylim
            peak = _peak(panel)
            top = max(high, peak * 1.05) if high is not None else (peak * 1.05 if peak > low else low + 1.0)
            ax.set_ylim(low, top)
        ax.set_title(panel.title, loc="left")
        ax.set_xlim(t[0], t[-1])
        row, col = divmod(k, ncols)
        if col == 0:
            ax.set_ylabel(spec.ylabel)
        if row == nrows - 1 or k + ncols >= len(group.panels):
            ax.set_xlabel(spec.xlabel)
            ax.tick_params(labelbottom=True)


def _peak(panel) -> float:  # noqa: ANN001
    import numpy as np

    values = [np.nanmax(line.y) for line in panel.lines if np.isfinite(line.y).any()]
    return float(max(values)) if values else 0.0


def _legend_entries(fig) -> tuple[list, list]:  # noqa: ANN001
    """One legend entry per curve label across the figure (model, excitation, s·EMG, events, ...)."""
    seen: dict[str, object] = {}
    for ax in fig.get_axes():
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    return list(seen.values()), list(seen)
