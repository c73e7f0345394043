"""The shared band drawer (a BandFigure in, a matplotlib Figure out) and the grid, legend and title every figure's
drawer uses; nothing is read here."""

from __future__ import annotations

import math
import textwrap

import matplotlib

matplotlib.use("Agg")  # files only; no display is needed or wanted

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from reports.common import BandFigure  # noqa: E402
from reports.style import color, label, linestyle  # noqa: E402

PANEL_SIZE = (4.6, 3.4)
"""inches per panel"""
MIN_WIDTH = 9.0
"""inches: room for the title and a legend under a figure of one or two panels"""
TITLE_GAP = 0.12
"""inches at the least between the figure's title and its top panels' titles"""


def grid(n: int, ncols: int, panel_size=PANEL_SIZE) -> tuple[Figure, np.ndarray]:
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, squeeze=False,
                             figsize=(max(MIN_WIDTH, panel_size[0] * ncols), panel_size[1] * nrows + 1.4))
    for ax in axes.flat[n:]:
        ax.remove()
    return fig, axes.flat[:n]


def entry(band) -> str:
    """A curve's legend text: its label and the runs behind it."""
    return f"{label(band.key)} (n={band.runs})"


def plot_band(ax, band, log: bool) -> Line2D:
    """The curve and its band (mean ± std, or geometric on a log axis so the band stays on it)."""
    centre, low, high = band.spread(log)
    (line,) = ax.plot(band.x, centre, color=color(band.key), lw=1.6, label=entry(band), **linestyle(band.key))
    ax.fill_between(band.x, low, high, color=line.get_color(), alpha=0.2, lw=0)
    return line


def _shared_keys(panels) -> list[str] | None:
    """The keys of one legend for all panels, each after the key it follows in its panel (PBT's, in one env's
    panel only, after the best fixed counts); None where a key is not drawn alike in every panel (no fixed
    colour, or other run counts), which then needs a legend in each panel."""
    order: list[str] = []
    entries: dict[str, set[str]] = {}
    for panel in panels:
        at = -1
        for band in panel.bands:
            entries.setdefault(band.key, set()).add(entry(band))
            if band.key in order:
                at = order.index(band.key)
            else:
                at += 1
                order.insert(at, band.key)
    alike = all(len(e) == 1 and color(k) is not None for k, e in entries.items())
    return order if alike else None


def draw_bands(data: BandFigure) -> Figure:
    fig, axes = grid(len(data.panels), data.ncols)
    shared = _shared_keys([p for p in data.panels if p.legend])
    handles: dict[str, Line2D] = {}
    for ax, panel in zip(axes, data.panels):
        for band in panel.bands:
            if panel.legend:
                handles.setdefault(band.key, plot_band(ax, band, panel.log))
            else:
                ax.step(band.x, band.mean, where="mid", color="0.3", lw=1.6)
        for epoch, name in data.switches:
            ax.axvline(epoch, color="0.4", ls="--", lw=1)
            ax.annotate(name, (epoch, 1), xycoords=("data", "axes fraction"), xytext=(3, -3),
                        textcoords="offset points", va="top", fontsize=8, color="0.3", rotation=90,
                        bbox=dict(boxstyle="square,pad=0.1", fc="white", ec="none", alpha=0.8))
        if panel.log:
            ax.set_yscale("log")
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel(data.xlabel)
        ax.set_ylabel(panel.ylabel, fontsize=9)
        ax.grid(alpha=0.3)
        ax.xaxis.get_major_locator().set_params(integer=True)
        if panel.legend and shared is None:
            ax.legend(fontsize=7)
    shown = [handles[k] for k in shared] if shared else []
    finish(fig, data.title, shown, [h.get_label() for h in shown])
    return fig


def finish(fig: Figure, title: str, handles, labels) -> None:
    """The title (wrapped to the figure's width), one legend under the panels, and room for both."""
    width = fig.get_figwidth()
    suptitle = fig.suptitle(textwrap.fill(title, int(width * 11)), fontsize=11)
    ncol = max(1, min(len(labels), int(width // 3.2)))
    rows = math.ceil(len(labels) / ncol)
    if labels:
        fig.legend(handles, labels, loc="lower center", ncol=ncol, frameon=False, fontsize=9)
    fig.tight_layout(rect=(0, (0.28 * rows + 0.1) / fig.get_figheight() if labels else 0, 1, 1))
    # tight_layout can leave a tall grid's top panels touching the title (counts.png's rows did)
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        ax.apply_aspect()  # an equal-aspect panel's box is where it is drawn only after this
    tops = [ax.title.get_window_extent(renderer).y1 for ax in fig.axes if ax.get_title()]
    short = max(tops, default=0) + TITLE_GAP * fig.dpi - suptitle.get_window_extent(renderer).y0
    if tops and short > 0:
        fig.subplots_adjust(top=fig.subplotpars.top - short / (fig.get_figheight() * fig.dpi))
