"""REPORT.md's parts: a section and the figure files it links, the provenance lines under each figure, the note
that stands where data is missing, and how numbers are written in its tables."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import matplotlib.pyplot as plt

from harness.records import Stat
from reports.common import BandFigure, MissingData, Source
from reports.draw import draw_bands
from reports.style import label

FORMATS = ("png", "pdf")


@dataclass(frozen=True)
class Section:
    """A part of REPORT.md and the files it links to (relative to the output folder)."""

    title: str
    text: str
    files: tuple[str, ...] = ()


def save(fig, out: Path, name: str) -> tuple[str, ...]:
    """`fig` as out/figures/NAME.png and .pdf, closed; the two paths, relative to `out`."""
    files = []
    for fmt in FORMATS:
        path = Path("figures") / f"{name}.{fmt}"
        # A PDF without its creation date: an unchanged figure is then an unchanged file.
        fig.savefig(out / path, dpi=130 if fmt == "png" else None,
                    metadata={"CreationDate": None} if fmt == "pdf" else None)
        files.append(path.as_posix())
    plt.close(fig)
    return tuple(files)


def image(files: tuple[str, ...], alt: str) -> str:
    return f"![{alt}]({files[0]})\n\n[PDF]({files[1]})"


def provenance(source: Source, runs: list[str]) -> str:
    by_db: dict[str, list[str]] = {}
    for db, study in source.studies:
        by_db.setdefault(db, []).append(f"`{study}`")
    lines = ["- Data: " + "; ".join(f"`{db}`: {', '.join(studies)}" for db, studies in by_db.items()),
             f"- Profile: `{source.profile}`"]
    lines += [f"- Runs: {line}" for line in runs]
    lines += [f"- Not drawn: {note}" for note in source.notes]
    return "\n".join(lines)


def band_runs(data: BandFigure) -> list[str]:
    """One line per distinct set of curves: the runs behind each."""
    lines: dict[str, list[str]] = {}
    for panel in data.panels:
        if panel.bands and panel.legend:
            lines.setdefault("; ".join(f"{label(b.key)} ({b.runs})" for b in panel.bands), []).append(panel.title)
    return [f"{', '.join(titles)} — {curves}" for curves, titles in lines.items()]


def missing(title: str, reproduces: str, error: MissingData) -> Section:
    return Section(title, f"Reproduces {reproduces}.\n\n**Not drawn:** {error}")


def band_section(title: str, reproduces: str, data: BandFigure, out: Path, name: str, extra: str = "") -> Section:
    files = save(draw_bands(data), out, name)
    text = f"Reproduces {reproduces}.{extra}\n\n{provenance(data.source, band_runs(data))}\n\n{image(files, title)}"
    return Section(title, text, files)


def or_missing(title: str, reproduces: str, write: Callable[[], list[Section]]) -> list[Section]:
    """The sections `write` gathers and writes, or the note of what their data lacks."""
    try:
        return write()
    except MissingData as error:
        return [missing(title, reproduces, error)]


def table_section(title: str, reproduces: str, table: Callable[[], str]) -> list[Section]:
    """A section that is its text alone (tables, no figure), or the note of what its data lacks."""
    return or_missing(title, reproduces, lambda: [Section(title, table())])


def mean_std(stat: Stat, digits: int = 0) -> str:
    """`mean ± std` of a table's cell."""
    return f"{stat.mean:,.{digits}f} ± {stat.std:,.{digits}f}"


def loss(value: float | None) -> str:
    """An L (−β-ELBO) in a table's cell, – where not measured."""
    return "–" if value is None else f"{value:,.0f}"


def percent(share: float | None) -> str:
    return "–" if share is None else f"{share:.0%}"


def share(count: int, epochs: int) -> str:
    return percent(count / epochs if epochs else None)


def p_text(p: float) -> str:
    """A p-value as the claims' evidence and the tables write it."""
    return "< 0.001" if p < 0.001 else f"{p:.3f}" if p < 0.1 else f"{p:.2f}"
