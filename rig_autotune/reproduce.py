"""`make reproduce [PROFILE=quick]`: SPEC section 5's experiments into results/PROFILE/, then the report.

The experiments run in order at one profile; a rerun resumes where the last one stopped. Each step is one of
the project's own commands, which also works on its own and itself resumes: E1 (`python -m
experiments.elbo_diversity`), the regime at this profile (`python -m experiments.elbo_regime`: L through
one autotune run per env, for the report's comparison with the paper profile's), then per env of E2 the two TPE studies (`rig-autotune study`) and the
confirmation runs (`rig-autotune confirm`, whose push runs also give E3's coverage), then the curricula of E4
(`rig-autotune confirm` on their given values), then `python -m reports`. A step whose trials are all stored
is skipped. Before each step a line gives the plan's progress in trials and an ETA from the mean duration of
the trials stored so far.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import optuna
from optuna.trial import TrialState

from experiments import elbo_diversity
from harness.definition import load
from harness.launch import clock
from harness.plan import StudyPlan, Tally, study_name
from harness.storage import resolve
from rig.config import PROFILES

E2_ENVS = ("nowall", "multiwall", "push", "multipush")
"""the static envs of E2 (push also gives E3's coverage)"""
E4_CURRICULA = ("nav-curriculum", "robot-curriculum")
RESULTS_DIR = Path("results")


@dataclass(frozen=True)
class Step:
    """One command of the plan and the trials that complete it."""

    name: str
    """what it reproduces, for the progress lines"""
    command: tuple[str, ...]
    """its arguments after `python -m`"""
    db: Path
    """the SQLite file its trials go to"""
    studies: tuple[str, ...]
    """the studies whose done trials count (empty: every study of the profile in db)"""
    trials: int
    """done trials that complete it (0: always runs, e.g. the report)"""


def plan(profile: str, out: Path, workers: int, envs: tuple[str, ...] = E2_ENVS,
         curricula: tuple[str, ...] = E4_CURRICULA, e1: bool = True, trials: int | None = None,
         seeds: int | None = None) -> tuple[Step, ...]:
    """The steps at `profile` into folder `out`; `trials` and `seeds` shrink the studies (tests)."""
    steps = []
    if e1:
        e1_profile = elbo_diversity.PROFILES[profile]
        count = len(elbo_diversity.SETTINGS) * len(e1_profile.seeds) + \
            sum(len(values) for values in elbo_diversity.ROBOT_VARIABLES.values()) * len(e1_profile.robot_seeds)
        db = out / "elbo-diversity.db"
        steps.append(Step("E1: -ELBO against image diversity (MNIST classes, reach camera and workspace)",
                          ("experiments.elbo_diversity", "--profile", profile, "--db", str(db)), db, (), count))
    db = out / "elbo-regime.db"  # the paper profile's runs there are hours each: python -m experiments.elbo_regime
    steps.append(Step("the regime: L through an autotune run at the paper's xi, on every env of E2",
                      ("experiments.elbo_regime", "--profile", profile, "--db", str(db), "--runs",
                       str(out / "elbo-regime-runs"), "--envs", *envs), db, (), len(envs)))
    run_args = ("--profile", profile, "--workers", str(workers))
    for env in envs:
        definition, db = load(env), out / f"{env}.db"
        budget = trials or definition.trials
        runs = (seeds or len(definition.confirm_seeds)) * (2 + len(definition.baselines))
        shrink = (*(("--trials", str(trials)) if trials else ()),)
        steps.append(Step(f"E2 {env}: TPE over (N_e, N_b, N_theta) and over xi",
                          ("rig_autotune", "study", "--env", env, *run_args, "--db", str(db), *shrink), db,
                          (study_name(env, "fixed", profile), study_name(env, "autotune", profile)), 2 * budget))
        steps.append(_confirm(f"E2 {env}: best fixed, best xi and the limited baselines per seed", env, db,
                              run_args, seeds, runs, profile))
    for curriculum in curricula:
        definition, db = load(curriculum), out / f"{curriculum}.db"
        runs = (seeds or len(definition.confirm_seeds)) * (2 + len(definition.baselines))
        steps.append(_confirm(f"E4 {curriculum}: the paper's xi against fixed counts", curriculum, db, run_args,
                              seeds, runs, profile))
    # Every DB in `out` too: a plan run in parts (--envs push) reports on what the earlier parts stored.
    dbs = sorted({str(step.db) for step in steps} | {str(db) for db in out.glob("*.db")})
    steps.append(Step("the report", ("reports", "--profile", profile, "--out", str(out), "--db", *dbs),
                      out / "REPORT.md", (), 0))
    return tuple(steps)


def _confirm(name: str, env: str, db: Path, run_args: tuple[str, ...], seeds: int | None, runs: int,
             profile: str) -> Step:
    command = ("rig_autotune", "confirm", "--env", env, *run_args, "--db", str(db),
               *(("--seeds", str(seeds)) if seeds else ()))
    return Step(name, command, db, (study_name(env, "confirm", profile),), runs)


@dataclass(frozen=True)
class Progress:
    """What a step's DB holds of it."""

    done: int
    """done trials (COMPLETE; in a confirmation also those that failed with an error, which are not rerun)"""
    seconds: tuple[float, ...]
    """durations of its finished trials"""


def progress(step: Step, profile: str) -> Progress:
    if step.trials == 0 or not step.db.exists():
        return Progress(0, ())
    storage = resolve(None, str(step.db), None, None, must_exist=True).open()
    names = step.studies or tuple(s.study_name for s in optuna.get_all_study_summaries(storage, include_best_trial=False)
                                  if s.study_name.endswith(f"-{profile}"))
    done, seconds = 0, []
    for name in names:
        if name not in optuna.get_all_study_names(storage):
            continue
        study = optuna.load_study(study_name=name, storage=storage)
        trials = study.get_trials(deepcopy=False)
        tally = Tally.of(trials)
        done += tally.done(StudyPlan.from_study(study)) if step.studies else tally.complete
        seconds += [(t.datetime_complete - t.datetime_start).total_seconds() for t in trials
                    if t.state == TrialState.COMPLETE and t.datetime_start and t.datetime_complete]
    return Progress(min(done, step.trials), tuple(seconds))


def status_line(index: int, steps: tuple[Step, ...], profile: str, workers: int) -> str:
    """`[reproduce i/n] <step>: its trials; the plan's trials and ETA`."""
    states = [progress(step, profile) for step in steps]
    total, done = sum(s.trials for s in steps), sum(p.done for p in states)
    durations = [d for p in states for d in p.seconds]
    remaining = total - done
    eta = clock(sum(durations) / len(durations) * remaining / workers) if durations else "?"
    step, state = steps[index], states[index]
    own = f"{state.done}/{step.trials} trials stored" if step.trials else "always rerun"
    return f"[reproduce {index + 1}/{len(steps)}] {step.name} ({own}); plan {done}/{total} trials, ETA {eta}"


def run(steps: tuple[Step, ...], profile: str, workers: int) -> int:
    """Runs each unfinished step in order; the first failing step's exit code, else 0."""
    for index, step in enumerate(steps):
        print(status_line(index, steps, profile, workers), file=sys.stderr, flush=True)
        if step.trials and progress(step, profile).done >= step.trials:
            continue
        step.db.parent.mkdir(parents=True, exist_ok=True)
        started = time.perf_counter()
        code = subprocess.run([sys.executable, "-m", *step.command]).returncode
        if code:
            print(f"reproduce: {step.name} stopped with exit code {code}; rerun the same command to resume "
                  f"(the step alone: python -m {' '.join(step.command)})", file=sys.stderr)
            return code
        print(f"[reproduce] {step.name}: done in {clock(time.perf_counter() - started)}", file=sys.stderr)
    print(f"reproduce: every step is done; the report is {steps[-1].db}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m rig_autotune.reproduce", description=__doc__.splitlines()[0])
    parser.add_argument("--profile", choices=tuple(PROFILES), default="quick", help="(default: quick)")
    parser.add_argument("--out", type=Path, help="results folder (default: results/PROFILE)")
    parser.add_argument("--workers", type=int, default=4, help="worker processes of each study (default 4)")
    parser.add_argument("--envs", nargs="*", choices=E2_ENVS, default=E2_ENVS, help="E2's envs (default: all four)")
    parser.add_argument("--curricula", nargs="*", choices=E4_CURRICULA, default=E4_CURRICULA,
                        help="E4's curricula (default: both)")
    parser.add_argument("--no-e1", action="store_true", help="leave out E1")
    parser.add_argument("--trials", type=int, help="TPE trials per study (default: the definitions', 40)")
    parser.add_argument("--seeds", type=int, help="confirmation seeds per method (default: the definitions', 10)")
    parser.add_argument("--dry-run", action="store_true", help="print the plan and its progress, run nothing")
    args = parser.parse_args(argv)
    if args.workers < 1 or (args.trials or 1) < 1 or (args.seeds or 1) < 1:
        parser.error("--workers, --trials and --seeds must be >= 1")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    out = args.out or RESULTS_DIR / args.profile
    steps = plan(args.profile, out, args.workers, tuple(args.envs), tuple(args.curricula), not args.no_e1,
                 args.trials, args.seeds)
    try:
        if args.dry_run:
            for index in range(len(steps)):
                print(status_line(index, steps, args.profile, args.workers))
                print(f"    python -m {' '.join(steps[index].command)}")
            return
        code = run(steps, args.profile, args.workers)
    except ValueError as error:  # a DB of the plan that is not an Optuna storage, or unreadable
        print(f"reproduce: error: {error}", file=sys.stderr)
        sys.exit(2)
    sys.exit(code)


if __name__ == "__main__":
    main()
