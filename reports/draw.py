"""The drawers: a gatherer's dataclass in, a matplotlib Figure out; nothing is read here."""

from __future__ import annotations

import math
import textwrap
import warnings

import matplotlib

matplotlib.use("Agg")  # files only; no display is needed or wanted

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import optuna  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from optuna.visualization import matplotlib as optuna_plots  # noqa: E402

from harness.definition import PBT_METHOD  # noqa: E402
from reports.gather import DISTANCE_UNITS, BandFigure, CoverageFigure, ParetoFigure, ScheduleFigure  # noqa: E402
from reports.style import color, label, linestyle  # noqa: E402

PANEL_SIZE = (4.6, 3.4)
"""inches per panel"""
MIN_WIDTH = 9.0
"""inches: room for the title and a legend under a figure of one or two panels"""


def _grid(n: int, ncols: int, panel_size=PANEL_SIZE) -> tuple[Figure, np.ndarray]:
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, squeeze=False,
                             figsize=(max(MIN_WIDTH, panel_size[0] * ncols), panel_size[1] * nrows + 1.4))
    for ax in axes.flat[n:]:
        ax.remove()
    return fig, axes.flat[:n]


def _entry(band) -> str:
    """A curve's legend text: its label and the runs behind it."""
    return f"{label(band.key)} (n={band.runs})"


def _plot_band(ax, band, log: bool) -> Line2D:
    """The curve and its band (mean ± std, or geometric on a log axis so the band stays on it)."""
    centre, low, high = band.spread(log)
    (line,) = ax.plot(band.x, centre, color=color(band.key), lw=1.6, label=_entry(band), **linestyle(band.key))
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
            entries.setdefault(band.key, set()).add(_entry(band))
            if band.key in order:
                at = order.index(band.key)
            else:
                at += 1
                order.insert(at, band.key)
    alike = all(len(e) == 1 and color(k) is not None for k, e in entries.items())
    return order if alike else None


def draw_bands(data: BandFigure) -> Figure:
    fig, axes = _grid(len(data.panels), data.ncols)
    shared = _shared_keys([p for p in data.panels if p.legend])
    handles: dict[str, Line2D] = {}
    for ax, panel in zip(axes, data.panels):
        for band in panel.bands:
            if panel.legend:
                handles.setdefault(band.key, _plot_band(ax, band, panel.log))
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
    _finish(fig, data.title, shown, [h.get_label() for h in shown])
    return fig


def draw_schedules(data: ScheduleFigure) -> Figure:
    """Each PBT member's counts as a thin step line (a count holds for a whole epoch), auto-tuning's as a band."""
    fig, axes = _grid(len(data.panels), 3)
    handles: dict[str, Line2D] = {}
    for ax, panel in zip(axes, data.panels):
        for x, counts in panel.members:
            (line,) = ax.step(x, counts, where="mid", color=color(PBT_METHOD), lw=0.9, alpha=0.6)
            handles.setdefault(f"{label(PBT_METHOD)} (n={len(panel.members)} members)", line)
        if panel.autotune is not None:
            handles.setdefault(_entry(panel.autotune), _plot_band(ax, panel.autotune, log=True))
        ax.set_yscale("log")
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel("epoch")
        ax.set_ylabel(panel.ylabel, fontsize=9)
        ax.grid(alpha=0.3)
        ax.xaxis.get_major_locator().set_params(integer=True)
    _finish(fig, data.title, list(handles.values()), list(handles))
    return fig


def _finish(fig: Figure, title: str, handles, labels) -> None:
    """The title (wrapped to the figure's width), one legend under the panels, and room for both."""
    width = fig.get_figwidth()
    fig.suptitle(textwrap.fill(title, int(width * 11)), fontsize=11)
    ncol = max(1, min(len(labels), int(width // 3.2)))
    rows = math.ceil(len(labels) / ncol)
    if labels:
        fig.legend(handles, labels, loc="lower center", ncol=ncol, frameon=False, fontsize=9)
    fig.tight_layout(rect=(0, (0.28 * rows + 0.1) / fig.get_figheight() if labels else 0, 1, 1))


def draw_coverage(data: CoverageFigure) -> Figure:
    """Rows: epochs; columns: methods. Each eval episode in its own colour, its goal a cross of that colour."""
    fig, axes = _grid(len(data.cells), len(data.methods), panel_size=(3.4, 3.6))
    everything = np.concatenate([np.concatenate([c.positions.reshape(-1, 2), c.goals]) for c in data.cells])
    low, high = everything.min(axis=0), everything.max(axis=0)
    margin = 0.05 * max(high - low) + 1e-9
    colors = plt.get_cmap("tab10")
    unit = " (m)" if data.robot else ""
    for ax, cell in zip(axes, data.cells):
        for i, (path, goal) in enumerate(zip(cell.positions, cell.goals)):
            c = colors(i % 10)
            ax.plot(path[:, 0], path[:, 1], color=c, lw=1.2)
            ax.plot(*path[0], "o", color=c, ms=4)
            ax.plot(*goal, "x", color=c, ms=8, mew=2)
        ax.set_xlim(low[0] - margin, high[0] + margin)
        ax.set_ylim(low[1] - margin, high[1] + margin)
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"{label(cell.method)}\nepoch {cell.epoch} (seed {cell.seed})", fontsize=9)
        ax.set_xlabel(f"x{unit}")
        ax.set_ylabel(f"y{unit}")
    what = "end-effector" if data.robot else "point"
    proxies = [Line2D([], [], color="0.3", lw=1.2), Line2D([], [], color="0.3", marker="o", ls="", ms=4),
               Line2D([], [], color="0.3", marker="x", ls="", ms=8, mew=2)]
    _finish(fig, f"{data.env}: {what} xy of the evaluation episodes at epochs {' and '.join(map(str, data.epochs))} "
                 f"(one colour per episode)", proxies, ["trajectory", "start", "goal of the same colour's episode"])
    return fig


def draw_pareto(data: ParetoFigure) -> Figure:
    """A panel per env: each study's trials faint, its Pareto front as markers joined by a step line (the
    best distance reachable at each cost), the confirmation methods as points with std bars both ways."""
    fig, axes = _grid(len(data.panels), min(2, len(data.panels)), panel_size=(6.4, 4.8))
    handles: dict[str, object] = {}
    markers: dict[str, tuple[object, set[int]]] = {}  # a method's errorbar, and its runs in each panel
    for ax, panel in zip(axes, data.panels):
        for front in panel.fronts:
            c = color(front.key)
            ax.scatter([p.cost for p in front.trials], [p.distance for p in front.trials], s=18, color=c, alpha=0.25,
                       lw=0)
            (line,) = ax.step([p.cost for p in front.front], [p.distance for p in front.front], where="post", color=c,
                              lw=1.6, marker="o", ms=5)
            handles.setdefault(f"{label(front.key)}: Pareto front", line)
        for marker in panel.markers:
            bars = ax.errorbar(marker.cost.mean, marker.distance.mean, xerr=marker.cost.std, yerr=marker.distance.std,
                               fmt="D", ms=6, color=color(marker.key), mec="black", mew=0.6, capsize=3, lw=1)
            markers.setdefault(marker.key, (bars, set()))[1].add(marker.runs)
        ax.set_xscale("log")  # fixed counts span 100 to 6000 per epoch, each
        trials = "\n".join(f"{label(f.key)}: {len(f.trials)}/{f.budget} trials, {len(f.front)} on the front"
                            for f in panel.fronts)
        ax.set_title(f"{panel.env}\n{trials}", fontsize=9)
        ax.set_xlabel(panel.xlabel)
        ax.set_ylabel(panel.ylabel)
        ax.grid(alpha=0.3, which="both")
    for key, (bars, runs) in markers.items():
        n = f"{min(runs)}" if len(runs) == 1 else f"{min(runs)}–{max(runs)}"
        handles[f"{label(key)} (confirmation runs, n={n})"] = bars
    handles["every trial (faint)"] = Line2D([], [], color="0.5", alpha=0.4, marker="o", ls="", ms=5)
    _finish(fig, data.title, list(handles.values()), list(handles))
    return fig


def _optuna_figure(plot, study: optuna.Study, title: str, size: tuple[float, float]):
    # Optuna marks its matplotlib plots experimental, and sets the ggplot style for the whole process: the
    # rc context takes it back, or every figure drawn after this one would be in it.
    with warnings.catch_warnings(), plt.rc_context():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        ax = plot(study)
    for loc in ("left", "center"):  # Optuna's own title sits on the left; one title only
        ax.set_title("", loc=loc)
    ax.set_title(f"{study.study_name}: {title}")
    ax.figure.set_size_inches(*size)
    ax.figure.tight_layout()
    return ax


def draw_history(study: optuna.Study) -> Figure:
    ax = _optuna_figure(optuna_plots.plot_optimization_history, study, "optimization history", (7, 4.2))
    ax.set_ylabel(f"objective: eval image distance, lower is better\n({DISTANCE_UNITS})", fontsize=9)
    ax.xaxis.get_major_locator().set_params(integer=True)
    return ax.figure


def draw_importances(study: optuna.Study) -> Figure:
    return _optuna_figure(optuna_plots.plot_param_importances, study, "hyperparameter importances (fANOVA)",
                          (7, 3.2)).figure
