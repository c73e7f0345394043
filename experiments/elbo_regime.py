"""The auto-tuner's regime: L = -beta-ELBO at a profile against the paper profile's, at the same stage.

For each env of E2, one autotune run at the paper's own xi (seed 0): L after the VAE's pretraining and
after every epoch, and the counts the rule gave from it. At the paper profile such a run is hours on a
CPU (an epoch is 3,000 SAC updates of batch 1024), so it is kept in parts: its whole state is saved after
every epoch (rig.checkpoint) in RUNS/<profile>/<env>/checkpoint.pt, and a rerun with more --epochs goes
on from there, bit for bit.

    python -m experiments.elbo_regime --profile paper --epochs 3    # hours, in the background; resumable
    python -m experiments.elbo_regime --profile quick               # a few CPU-minutes

Results go to an Optuna storage (default results/quick/elbo-regime.db), read by `reports` like every other
experiment: study elbo-regime-<profile>, one COMPLETE trial per env and part (value: L after pretraining;
user attributes env, xi, seed, config, pretrain, series, planned_epochs, cost, cpu). The report takes each
env's longest run and sets the profiles side by side at matching fractions of their runs.
"""

from __future__ import annotations

import dataclasses
import json
import resource
import sys
import time
from pathlib import Path

import optuna
from optuna.trial import TrialState

import studies
from harness.args import OneLineParser, fail, positive
from harness.helptext import add_profile
from harness.records import ELBO_REGIME_ATTR as STUDY_ATTR
from harness.storage import resolve
from rig.config import make_config
from rig.device import cpu_name

ENVS = ("nowall", "multiwall", "push", "multipush")
"""the envs of E2, whose paper results name an xi"""
DEFAULT_DB = Path("results/quick/elbo-regime.db")
DEFAULT_RUNS = Path("results/elbo-regime")


def study_name(profile: str) -> str:
    return f"elbo-regime-{profile}"


def run(profile: str, env: str, epochs: int, runs: Path, url: str) -> None:
    """The autotune run of `env` at the paper's xi and `profile`, `epochs` long (resumed from its checkpoint),
    stored as a trial unless a trial of that length is stored already."""
    from rig.checkpoint import load as load_state
    from rig.trainer import epochs_of, train

    study = optuna.create_study(study_name=study_name(profile), storage=url, direction="minimize", load_if_exists=True)
    study.set_user_attr(STUDY_ATTR, {"profile": profile})
    stored = {(t.user_attrs["env"], len(t.user_attrs["series"]["epoch"]))
              for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))}
    if (env, epochs) in stored:
        return
    config = make_config(profile, env=env, mode="autotune", xi=studies.load(env).paper.xi, seed=0, epochs=epochs,
                         threads=1)
    folder = runs / profile / env
    folder.mkdir(parents=True, exist_ok=True)
    checkpoint, cost_path = folder / "checkpoint.pt", folder / "cost.json"
    state = load_state(checkpoint) if checkpoint.exists() else None
    # CPU seconds and peak memory over every part of the run (a part is one process)
    cost = json.loads(cost_path.read_text()) if state is not None and cost_path.exists() else {"cpu_s": 0.0}
    if state is None or state.epochs_done < epochs:
        started = time.process_time()

        def progress(stats) -> None:
            print(f"{profile} {env} epoch {stats.epoch}: L {stats.neg_elbo:,.0f}, N_e {stats.n_e}, "
                  f"image distance {stats.image_distance:.2f}, {stats.wall_s:.0f} s", file=sys.stderr, flush=True)

        train(config, progress, checkpoint=checkpoint, resume=state)
        cost = {"cpu_s": cost["cpu_s"] + time.process_time() - started,
                "peak_rss_mb": max(cost.get("peak_rss_mb", 0.0),
                                   resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)}
        cost_path.write_text(json.dumps(cost) + "\n")
        state = load_state(checkpoint)
    rows = [stats.row() for stats in epochs_of(state)][:epochs]
    series = {name: [row[name] for row in rows] for name in rows[0]}
    study.add_trial(optuna.trial.create_trial(
        value=state.pretrain["neg_elbo"], state=TrialState.COMPLETE,
        user_attrs={"env": env, "xi": config.xi, "seed": config.seed, "config": dataclasses.asdict(config),
                    "pretrain": state.pretrain, "series": series, "planned_epochs": make_config(profile).epochs,
                    "cost": cost, "cpu": cpu_name()}))


def main(argv: list[str] | None = None) -> None:
    parser = OneLineParser(prog="python -m experiments.elbo_regime", description=__doc__.split("\n\n")[0])
    add_profile(parser, "the profile to run")
    parser.add_argument("--envs", nargs="+", choices=ENVS, default=list(ENVS), help="envs to run (default: all four)")
    parser.add_argument("--epochs", type=positive, help="epochs to have stored per run (default: the profile's)")
    parser.add_argument("--db", default=str(DEFAULT_DB), help=f"SQLite database of the results (default: {DEFAULT_DB})")
    parser.add_argument("--runs", type=Path, default=DEFAULT_RUNS,
                        help=f"folder of the runs' checkpoints, which a rerun resumes (default: {DEFAULT_RUNS})")
    args = parser.parse_args(argv)
    planned = make_config(args.profile).epochs
    epochs = args.epochs or planned
    try:
        if epochs > planned:
            raise ValueError(f"--epochs {epochs}: the {args.profile} profile's runs have {planned}")
        Path(args.db).parent.mkdir(parents=True, exist_ok=True)
        target = resolve(None, args.db, None, None, must_exist=False)
    except ValueError as error:
        fail(str(error))
    for env in args.envs:
        run(args.profile, env, epochs, args.runs, target.url)
        print(f"{args.profile} {env}: {epochs} epochs stored in {args.db}", file=sys.stderr)


if __name__ == "__main__":
    main()
