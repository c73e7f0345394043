"""The one place where a curve's key (a method, an E1 setting or condition) gets its label and colour."""

from __future__ import annotations

from harness.definition import (COMMON_XI, DEFAULT_COUNTS, GIVEN, LIMITED_BASELINES, OPTUNA_BEST, PAPER_COUNTS,
                                PBT_BEST, PBT_METHOD, REEVALUATED_BEST, TPE_METHODS)

LABELS: dict[str, str] = {
    OPTUNA_BEST["autotune"]: "Optuna + auto-tuning (best ξ)",
    OPTUNA_BEST["fixed"]: "Optuna, fixed counts (best N_e, N_b, N_θ)",
    PBT_METHOD: "PBT over N_e, N_b, N_θ (final population)",
    PBT_BEST: "PBT's best schedule of N_e, N_b, N_θ (replayed)",
    GIVEN["autotune"]: "auto-tuning (given ξ)",
    GIVEN["fixed"]: "fixed counts (given N_e, N_b, N_θ)",
    COMMON_XI: "auto-tuning (one ξ for every env, C7)",
    REEVALUATED_BEST["autotune"]: "Optuna + auto-tuning (re-evaluated best ξ)",
    REEVALUATED_BEST["fixed"]: "Optuna, fixed counts (re-evaluated best N_e, N_b, N_θ)",
    TPE_METHODS["autotune"]: "TPE trials over ξ",
    TPE_METHODS["fixed"]: "TPE trials over N_e, N_b, N_θ",
    PAPER_COUNTS: "the paper's selected counts",
    DEFAULT_COUNTS: "the paper's default counts",
    **{b.name: b.name.replace("-", " ") for b in LIMITED_BASELINES},  # REPORT.md gives their counts
}

COLORS: dict[str, str] = {
    OPTUNA_BEST["autotune"]: "tab:green",
    OPTUNA_BEST["fixed"]: "tab:blue",
    PBT_METHOD: "tab:brown",
    PBT_BEST: "tab:brown",
    GIVEN["autotune"]: "tab:green",
    GIVEN["fixed"]: "tab:blue",
    COMMON_XI: "tab:olive",
    REEVALUATED_BEST["autotune"]: "tab:cyan",
    REEVALUATED_BEST["fixed"]: "tab:gray",
    TPE_METHODS["autotune"]: "tab:green",
    TPE_METHODS["fixed"]: "tab:blue",
    "limited-exploration": "tab:orange",
    "limited-buffer": "tab:red",
    "limited-updates": "tab:purple",
    # the paper's colours for E1's settings
    "β=5, z=4": "forestgreen",
    "β=1, z=4": "blue",
    "β=1, z=2": "red",
}


LINESTYLES: dict[str, dict] = {
    # The limited baselines share counts with each other, with the best fixed values and with auto-tuning's
    # clips: dashes, and markers on alternating epochs (offset per baseline), keep a curve visible under another.
    "limited-exploration": dict(ls=(0, (5, 2)), marker="o", markevery=(0, 3)),
    "limited-buffer": dict(ls=(0, (1, 1.5)), marker="s", markevery=(1, 3)),
    "limited-updates": dict(ls=(0, (5, 1.5, 1, 1.5)), marker="^", markevery=(2, 3)),
    PBT_BEST: dict(ls=(0, (3, 1.5))),  # in the colour of PBT's population, whose best schedule it replays
}


def label(key: str) -> str:
    """The legend text of a key (the key itself where it is already readable)."""
    return LABELS.get(key, key)


def color(key: str) -> str | None:
    """The key's colour, or None for matplotlib's next one."""
    return COLORS.get(key)


def linestyle(key: str) -> dict:
    """The key's line style, markers included, as keyword arguments of Axes.plot."""
    return {"ms": 4, **LINESTYLES[key]} if key in LINESTYLES else {"ls": "-"}
