"""Checks of rendered matplotlib figures: the texts a draw puts on the canvas, whether any
two of them overlap or one leaves the figure, and the axis labels' unit pattern.

The texts are those the Agg renderer is asked to draw (its ``draw_text`` is wrapped for
one draw), each with its window extent at that moment, so tick labels a 3-D axis places
while drawing and texts a layout engine moves are measured where they end up.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.transforms import Bbox

# a label with a unit ends with it in square brackets: "x [mm]", "NLL [nats/point, m]"
UNIT_LABEL = re.compile(r"^[^\[\]]*\S \[[^\[\]]+\]$")
# lengths and NLL written with another bracket style or another length unit
OTHER_UNIT_STYLE = re.compile(r"\((?:m|mm|nats[^)]*|metres)\)|\[m\]|metres")


@dataclass(frozen=True)
class DrawnText:
    text: str
    box: Bbox


def drawn_texts(fig: Any) -> list[DrawnText]:
    """Every non-blank text the figure draws, once each, with its extent in pixels."""
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    renderer = canvas.get_renderer()
    seen: dict[int, DrawnText] = {}
    draw_text = renderer.draw_text

    def record(gc, x, y, s, prop, angle, ismath=False, mtext=None):
        if mtext is not None and mtext.get_text().strip() and id(mtext) not in seen:
            seen[id(mtext)] = DrawnText(mtext.get_text(), mtext.get_window_extent(renderer))
        return draw_text(gc, x, y, s, prop, angle, ismath, mtext)

    renderer.draw_text = record
    try:
        fig.draw(renderer)
    finally:
        del renderer.draw_text
    return list(seen.values())


def overlapping_texts(fig: Any, tolerance: float = 0.5) -> list[tuple[str, str]]:
    """Pairs of drawn texts whose boxes overlap by more than ``tolerance`` pixels both ways."""
    texts = drawn_texts(fig)
    pairs = []
    for i, a in enumerate(texts):
        for b in texts[i + 1 :]:
            dx = min(a.box.x1, b.box.x1) - max(a.box.x0, b.box.x0)
            dy = min(a.box.y1, b.box.y1) - max(a.box.y0, b.box.y0)
            if dx > tolerance and dy > tolerance:
                pairs.append((a.text, b.text))
    return pairs


def clipped_texts(fig: Any, tolerance: float = 0.5) -> list[str]:
    """Drawn texts that reach outside the figure."""
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    width, height = canvas.get_width_height()
    return [
        t.text
        for t in drawn_texts(fig)
        if t.box.x0 < -tolerance
        or t.box.y0 < -tolerance
        or t.box.x1 > width + tolerance
        or t.box.y1 > height + tolerance
    ]


def axis_labels(fig: Any) -> list[str]:
    """The non-blank x, y (and z) labels and colour-bar labels of every axes of ``fig``."""
    labels = []
    for ax in fig.axes:
        getters = [ax.get_xlabel, ax.get_ylabel, getattr(ax, "get_zlabel", None)]
        labels += [g() for g in getters if g is not None and g().strip()]
    return labels


def bad_unit_labels(fig: Any, quantities: tuple[str, ...] = ("x", "y", "z")) -> list[str]:
    """Axis labels written in another unit style, or a coordinate axis without ``[mm]``."""
    bad = []
    for label in axis_labels(fig):
        if OTHER_UNIT_STYLE.search(label) or ("[" in label and not UNIT_LABEL.match(label)):
            bad.append(label)
        elif label.split(" ")[0] in quantities and label.split(" ")[-1] != "[mm]":
            bad.append(label)
    return bad
