"""What a reader needs of a figure, checked on matplotlib's artists and the renderer's
bounding boxes: every text inside the figure (nothing clipped), every kind of line in a
legend, the data (`rig.figures.mark_data`) filling most of its axes' height, and the
one label style ("symbol, name (unit)")."""

from __future__ import annotations

import re

import numpy as np
from matplotlib.collections import Collection, LineCollection, PolyCollection
from matplotlib.container import ErrorbarContainer
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.text import Text

from rig.figures import DATA_GID

LABEL_STYLE = re.compile(r"^[^,()]+, [^()]+( \([^()]+\))?$")
"""symbol, name (unit): e.g. 'θ, angle from hanging (rad)'."""


def _kind(artist) -> tuple:
    if isinstance(artist, Line2D):
        return ("line", str(artist.get_color()), artist.get_linestyle(), str(artist.get_marker()))
    return ("other", type(artist).__name__)


def _legend_kinds(legend) -> set[tuple]:
    return {_kind(h) for h in legend.legend_handles if h is not None} if legend else set()


def texts_inside(fig) -> list[str]:
    """The visible texts whose box leaves the figure (empty: nothing clipped). Tick labels
    count only where a tick is drawn: each axis's own drawn extent is checked instead."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box = fig.bbox

    def outside(extent) -> bool:
        return extent.x0 < box.x0 - 1 or extent.y0 < box.y0 - 1 or extent.x1 > box.x1 + 1 or extent.y1 > box.y1 + 1

    ticks = set()
    out = []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            ticks.update(id(t) for t in axis.get_ticklabels(which="both"))
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                ticks.update((id(tick.label1), id(tick.label2)))
            extent = axis.get_tightbbox(renderer) if ax.get_visible() else None
            if extent is not None and outside(extent):
                out.append(f"{axis.axis_name} axis of {ax.get_title() or ax.get_ylabel()!r}")
    for text in fig.findobj(Text):
        if id(text) in ticks or not text.get_visible() or not text.get_text().strip():
            continue
        if outside(text.get_window_extent(renderer)):
            out.append(text.get_text())
    return out


def data_fill(ax) -> float | None:
    """The share of ``ax``'s height that its marked data spans (None: no marked data)."""
    lows, highs = [], []
    x0, x1 = sorted(ax.get_xlim())
    for artist in ax.get_children():
        if artist.get_gid() != DATA_GID:
            continue
        if isinstance(artist, Line2D):
            x, y = (np.asarray(v, dtype=float) for v in artist.get_data())
            if x.dtype.kind not in "f" or x.shape != y.shape:
                x = np.arange(y.shape[0], dtype=float)
            keep = np.isfinite(y)
            y = y[keep]
        elif isinstance(artist, Rectangle):
            y = np.array([artist.get_y(), artist.get_y() + artist.get_height()])
        elif isinstance(artist, LineCollection):
            segments = artist.get_segments()
            y = np.concatenate([np.asarray(seg)[:, 1] for seg in segments]) if segments else np.zeros(0)
            y = y[np.isfinite(y)]
        elif isinstance(artist, Collection):
            offsets = np.asarray(artist.get_offsets(), dtype=float)
            if isinstance(artist, PolyCollection):
                offsets = np.concatenate([p.vertices for p in artist.get_paths()]) if artist.get_paths() else offsets
            y = offsets[:, 1][np.isfinite(offsets[:, 1])] if offsets.size else np.zeros(0)
        else:
            continue
        if y.size:
            lows.append(float(y.min()))
            highs.append(float(y.max()))
    if not lows:
        return None
    y0, y1 = sorted(ax.get_ylim())
    return (min(max(highs), y1) - max(min(lows), y0)) / (y1 - y0) if y1 > y0 else 0.0


def check_figure(fig, *, fill: float = 0.5, single_line_ok: bool = True) -> None:
    """AssertionError saying what a reader would miss; see the module docstring."""
    clipped = texts_inside(fig)
    assert clipped == [], f"texts cut off by the figure's edge: {clipped}"
    # a kind of line named in one panel's legend (an event drawn across shared-x panels) is
    # named everywhere
    named = set().union(*(_legend_kinds(ax.get_legend()) for ax in fig.axes)) if fig.axes else set()
    for ax in fig.axes:
        if not ax.get_visible() or not ax.has_data():
            continue
        for text in (ax.get_xlabel(), ax.get_ylabel()):
            if text:
                assert LABEL_STYLE.match(text.replace("\n", " ")), f"label {text!r} is not 'symbol, name (unit)'"
        caps = {id(c) for container in ax.containers if isinstance(container, ErrorbarContainer) for c in container.lines[1]}
        lines = [a for a in ax.get_lines() if a.get_visible() and len(np.atleast_1d(a.get_xdata())) > 0 and id(a) not in caps]
        legend = ax.get_legend()
        own = _legend_kinds(legend)
        if legend is not None:
            shown = {t.get_text() for t in legend.get_texts()}
            covered = {id(c.lines[0]) for c in ax.containers if isinstance(c, ErrorbarContainer) and c.get_label() in shown}
        else:
            covered = set()
        unnamed = [line for line in lines if id(line) not in covered and _kind(line) not in own
                   and not (line.get_label().startswith("_") and _kind(line) in named)]
        if legend is None:
            kinds = {_kind(line) for line in unnamed}
            assert single_line_ok and len(kinds) <= 1, f"{ax.get_title() or ax.get_ylabel()!r}: {len(kinds)} kinds of line and no legend"
        else:
            assert unnamed == [], f"{ax.get_title() or ax.get_ylabel()!r}: lines not in the legend: {[x.get_label() for x in unnamed]}"
        share = data_fill(ax)
        if share is not None:
            assert share >= fill, f"{ax.get_title() or ax.get_ylabel()!r}: the data fills {share:.0%} of the height (want {fill:.0%})"


def has_marked_data(fig) -> bool:
    return any(a.get_gid() == DATA_GID for ax in fig.axes for a in ax.get_children())
