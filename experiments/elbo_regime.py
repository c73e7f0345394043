"""The auto-tuner's regime: L = -beta-ELBO at a profile against the paper profile's, at the same stage.

For each env, one autotune run at the paper's own xi (seed 0): L after the VAE's pretraining and after
every epoch, the counts it gave and whether N_e sat at a clip. At the paper profile a run is hours on a
CPU (an epoch is 3,000 SAC updates of batch 1024), so a run is kept in parts: its whole state is saved
after every epoch (rig.checkpoint) and a rerun with more --epochs goes on from there, bit for bit.

    python -m experiments.elbo_regime --profile paper --epochs 3    # hours, in the background; resumable
    python -m experiments.elbo_regime --profile quick               # minutes
    python -m experiments.elbo_regime --table                       # the comparison, from what is stored

Each run's folder (OUT/<profile>/<env>/) holds run.json (config, L after pretraining, CPU seconds,
peak memory) and epochs.csv; its checkpoint.pt is git-ignored. `--table` writes OUT/REGIME.md: quick's
L beside the paper's after pretraining and at matching fractions of the run (quick's L interpolated in
the fraction of its epochs done), and the share of epochs whose N_e sat at a clip.
"""

from __future__ import annotations

import csv
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

from harness.args import OneLineParser, fail, positive
from harness.definition import load
from rig.config import PROFILES, TrainConfig, make_config

ENVS = ("nowall", "multiwall", "push", "multipush")
"""the envs of E2, whose paper results name an xi"""
DEFAULT_OUT = Path("results/elbo-regime")


def run(profile: str, env: str, epochs: int, out: Path) -> Path:
    """The autotune run of `env` at the paper's xi and `profile`, `epochs` long, resumed from its checkpoint."""
    from rig.checkpoint import load as load_state
    from rig.trainer import epochs_of, train

    config = make_config(profile, env=env, mode="autotune", xi=load(env).paper.xi, seed=0, epochs=epochs, threads=1)
    folder = out / profile / env
    folder.mkdir(parents=True, exist_ok=True)
    checkpoint = folder / "checkpoint.pt"
    state = load_state(checkpoint) if checkpoint.exists() else None
    rows = [stats.row() for stats in epochs_of(state)] if state is not None else []
    if len(rows) >= epochs:
        return folder
    meta_path = folder / "run.json"
    meta = json.loads(meta_path.read_text()) if meta_path.exists() and state is not None else {"cpu_s": 0.0}
    started = time.process_time()

    def record(stats) -> None:
        rows.append(stats.row())
        _write_csv(folder / "epochs.csv", rows)
        print(f"{profile} {env} epoch {stats.epoch}: L {stats.neg_elbo:,.0f}, N_e {stats.n_e}, "
              f"image distance {stats.image_distance:.2f}, {stats.wall_s:.0f} s", file=sys.stderr, flush=True)

    result = train(config, record, checkpoint=checkpoint, resume=state)
    meta.update(config=json.loads(config.to_json()), pretrain_neg_elbo=result.pretrain.neg_elbo,
                pretrain_kl=result.pretrain.kl, pretrain_sse=result.pretrain.sse,
                cpu_s=meta["cpu_s"] + time.process_time() - started,
                peak_rss_mb=max(meta.get("peak_rss_mb", 0), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
                cpu=_cpu_name())
    meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    return folder


def _write_csv(path: Path, rows: list[dict]) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(path)


def _cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown"


def trajectory(folder: Path) -> tuple[float, list[dict]]:
    """L after pretraining and the epochs' rows of a stored run."""
    meta = json.loads((folder / "run.json").read_text())
    with (folder / "epochs.csv").open() as f:
        rows = list(csv.DictReader(f))
    return meta["pretrain_neg_elbo"], rows


def l_at_fraction(pretrain_l: float, rows: list[dict], planned_epochs: int, fraction: float) -> float | None:
    """L at `fraction` of a run of `planned_epochs` (0: after pretraining; (i + 1) / epochs: after epoch i),
    interpolated linearly between the stored points; None past the epochs stored."""
    xs = [0.0] + [(int(r["epoch"]) + 1) / planned_epochs for r in rows]
    ys = [pretrain_l] + [float(r["neg_elbo"]) for r in rows]
    if fraction > xs[-1] + 1e-9:
        return None
    return float(np.interp(fraction, xs, ys))


def clipped_share(rows: list[dict], config: TrainConfig) -> float:
    """The share of epochs after the first (whose counts are the defaults) where N_e sat at a clip."""
    tuned = [int(r["n_e"]) for r in rows[1:]]
    return sum(n in (config.n_min, config.n_max) for n in tuned) / len(tuned) if tuned else float("nan")


def table(out: Path, profile: str = "quick") -> str:
    """REGIME.md: `profile`'s L beside the paper profile's, per env, at the paper run's stages."""
    lines = [f"# L = -beta-ELBO at the {profile} profile against the paper profile's", "",
             "Autotune at the paper's xi, seed 0, reference units. A paper epoch i is the fraction (i + 1) / 50 of "
             f"its run; {profile}'s L there is interpolated between its own epochs (the fraction (j + 1) / "
             f"{make_config(profile).epochs} after its epoch j, 0 after pretraining). Ratio: {profile} / paper. "
             "Clipped: the share of epochs after the first whose N_e sat at n_min or n_max.", "",
             "| env | stage | paper L | " + profile + " L | ratio |", "| --- | --- | --- | --- | --- |"]
    summary = ["", "| env | profile | epochs stored | N_e at a clip | CPU-s | peak memory (MB) |",
               "| --- | --- | --- | --- | --- | --- |"]
    for env in ENVS:
        runs = {p: out / p / env for p in ("paper", profile) if (out / p / env / "run.json").exists()}
        if "paper" not in runs or profile not in runs:
            continue
        (paper_l, paper_rows), (own_l, own_rows) = trajectory(runs["paper"]), trajectory(runs[profile])
        own_epochs, paper_epochs = make_config(profile).epochs, make_config("paper").epochs
        stages = [("after pretraining", 0.0, paper_l)] + [
            (f"paper epoch {r['epoch']} ({(int(r['epoch']) + 1) / paper_epochs:.0%})",
             (int(r["epoch"]) + 1) / paper_epochs, float(r["neg_elbo"])) for r in paper_rows]
        for name, fraction, reference in stages:
            own = l_at_fraction(own_l, own_rows, own_epochs, fraction)
            if own is not None:
                lines.append(f"| {env} | {name} | {reference:,.0f} | {own:,.0f} | {own / reference:.2f} |")
        for p, folder in runs.items():
            meta = json.loads((folder / "run.json").read_text())
            rows = trajectory(folder)[1]
            share = clipped_share(rows, TrainConfig.from_dict(meta["config"]))
            summary.append(f"| {env} | {p} | {len(rows)} | {share:.0%} | {meta['cpu_s']:,.0f} | "
                           f"{meta['peak_rss_mb']:,.0f} |")
    text = "\n".join(lines + summary) + "\n"
    (out / "REGIME.md").write_text(text)
    return text


def main(argv: list[str] | None = None) -> None:
    parser = OneLineParser(prog="python -m experiments.elbo_regime", description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", choices=tuple(PROFILES), default="quick", help="the profile to run (default: quick)")
    parser.add_argument("--envs", nargs="+", choices=ENVS, default=list(ENVS), help="envs to run (default: all four)")
    parser.add_argument("--epochs", type=positive, help="epochs to have stored per run (default: the profile's)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"results folder (default: {DEFAULT_OUT})")
    parser.add_argument("--table", action="store_true", help="only write OUT/REGIME.md from the stored runs")
    args = parser.parse_args(argv)
    if not args.table:
        epochs = args.epochs or make_config(args.profile).epochs
        if epochs > make_config(args.profile).epochs:
            fail(f"--epochs {epochs}: the {args.profile} profile's runs have {make_config(args.profile).epochs}")
        for env in args.envs:
            run(args.profile, env, epochs, args.out)
    print(table(args.out))


if __name__ == "__main__":
    main()
