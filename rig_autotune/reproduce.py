"""`make reproduce [PROFILE=quick]`: SPEC section 5's experiments into results/PROFILE/, then the report.

The experiments run in order at one profile; a rerun resumes where the last one stopped. Each step is one of
the project's own commands, which also works on its own and itself resumes: E1 (`python -m
experiments.elbo_diversity`), the regime at this profile (`python -m experiments.elbo_regime`: L through
one autotune run per env, for the report's comparison with the paper profile's), then per env of E2 the two TPE
studies (`rig-autotune study`) and E5, the paper's counts against the limited baselines (`rig-autotune
sensitivity`), then per env the confirmation runs (`rig-autotune confirm`, whose push runs also give E3's
coverage), with the common xi of claim C7, which needs all four searches over xi, then the curricula of E4
(`rig-autotune confirm` on their given values and the common xi), then `python -m reports`. A step whose trials are
all stored is skipped. Before each step a line gives the plan's progress in trials and an ETA: each step's trials left
times the CPU seconds of one, measured on its stored trials or, before any is stored, the profile's measured
cost (TRIAL_COSTS), over the cores that its workers use.
"""

from __future__ import annotations

import os
import signal
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import optuna
from optuna.trial import TrialState

import studies
from experiments import elbo_diversity
from harness.args import OneLineParser, fail, positive
from harness.definition import scaled_epochs, sensitivity_methods
from harness.helptext import add_profile
from harness.launch import DRAIN_SIGNAL, clock, drain_signal
from harness.plan import StudyPlan, Tally, study_name
from harness.storage import resolve
from rig.config import make_config
from rig.device import cpu_name

E2_ENVS = ("nowall", "multiwall", "push", "multipush")
"""the static envs of E2 (push also gives E3's coverage)"""
E4_CURRICULA = ("nav-curriculum", "robot-curriculum")
RESULTS_DIR = Path("results")
UNRECORDED = "unrecorded"
"""the CPU of a trial stored before trials recorded theirs"""


@dataclass(frozen=True)
class TrialCost:
    """What one trial of a profile costs, in CPU seconds, for an ETA before the plan has stored any."""

    epoch_s: float
    """one epoch of a RIG trial (E2, E4), counted in its cost user attribute's cpu_s"""
    e1_s: float
    """one run of E1 (its wall_s user attribute: one thread in a process of its own)"""


TRIAL_COSTS = {"smoke": TrialCost(epoch_s=1.0, e1_s=5.0),
               "quick": TrialCost(epoch_s=4.5, e1_s=70.0),
               "quick-v2": TrialCost(epoch_s=17.0, e1_s=70.0)}
"""Means measured on the project's 2-core machines (2026-12). quick-v2: the quick-v2 plan's first three whole
runs (its regime step, autotune at the paper's xi on nowall, multiwall, push: 225-292 CPU-s for 15 epochs,
each pretraining its own VAE; a TPE search's trials share one, so theirs comes out high until they are
stored), and 39 E1 runs of results/quick-v1 (E1 does not depend on the trainer's profile). quick: `make bench`'s
trial (150 CPU-s for 50 epochs from the pretrained-VAE cache, under load) and its pretraining, spread over the
epochs. smoke: a smoke plan's 15 trials and 10 E1 runs. Workers' start-up (seconds a step) is not counted. The
paper profile has none measured: its ETA waits for its first stored trial. Remeasure when a profile's sizes or
counts change."""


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
    trial_cpu_s: float | None = None
    """the CPU seconds of one of its trials before any is stored (TRIAL_COSTS), None where not measured"""
    drains: bool = False
    """its command runs workers, which a drain (SIGUSR1) lets finish their trials; other steps finish whole"""


def plan(profile: str, out: Path, workers: int, envs: tuple[str, ...] = E2_ENVS,
         curricula: tuple[str, ...] = E4_CURRICULA, e1: bool = True, trials: int | None = None,
         seeds: int | None = None, before: tuple[str, ...] = ()) -> tuple[Step, ...]:
    """The steps at `profile` into folder `out`; `trials` and `seeds` shrink the studies (tests); `before`: an
    earlier reproduction's DBs, whose claims the report sets beside these."""
    steps, cost = [], TRIAL_COSTS.get(profile)
    if e1:
        e1_profile = elbo_diversity.PROFILES[profile]
        count = len(elbo_diversity.SETTINGS) * len(e1_profile.seeds) + \
            sum(len(values) for values in elbo_diversity.ROBOT_VARIABLES.values()) * len(e1_profile.robot_seeds)
        db = out / "elbo-diversity.db"
        steps.append(Step("E1: -ELBO against image diversity (MNIST classes, reach camera and workspace)",
                          ("experiments.elbo_diversity", "--profile", profile, "--db", str(db)), db, (), count,
                          cost and cost.e1_s))
    db = out / "elbo-regime.db"  # the paper profile's runs there are hours each: python -m experiments.elbo_regime
    steps.append(Step("the regime: L through an autotune run at the paper's xi, on every env of E2",
                      ("experiments.elbo_regime", "--profile", profile, "--db", str(db), "--runs",
                       str(out / "elbo-regime-runs"), "--envs", *envs), db, (), len(envs),
                      cost and cost.epoch_s * make_config(profile).epochs))
    run_args = ("--profile", profile, "--workers", str(workers))
    # C7's common xi needs every E2 env's search over xi: the searches first, then the confirmations, which gain its
    # runs (common-xi) only in a plan of all four envs (a plan run in parts adds them when it is whole)
    common = set(envs) == set(E2_ENVS)
    common_args = ("--common-xi-from", *(str(out / f"{env}.db") for env in E2_ENVS)) if common else ()
    confirms = []
    for env in envs:
        definition, db = studies.load(env), out / f"{env}.db"
        budget = trials or definition.trials
        runs = (seeds or len(definition.confirm_seeds)) * (2 + common + len(definition.baselines))
        shrink = (*(("--trials", str(trials)) if trials else ()),)
        trial_cpu_s = cost and cost.epoch_s * scaled_epochs(definition, profile)
        steps.append(Step(f"E2 {env}: TPE over (N_e, N_b, N_theta) and over xi",
                          ("rig_autotune", "study", "--env", env, *run_args, "--db", str(db), *shrink), db,
                          (study_name(env, "fixed", profile), study_name(env, "autotune", profile)), 2 * budget,
                          trial_cpu_s, drains=True))
        steps.append(_planned(f"E5 {env}: the paper's counts against the limited baselines per seed", "sensitivity",
                              env, db, run_args, seeds,
                              (seeds or len(definition.confirm_seeds)) * len(sensitivity_methods(definition)),
                              profile, trial_cpu_s))
        confirms.append(_planned(f"E2 {env}: best fixed, best xi{', the common xi' if common else ''} and the limited "
                                 f"baselines per seed", "confirm", env, db, (*run_args, *common_args), seeds, runs,
                                 profile, trial_cpu_s))
    steps += confirms
    for curriculum in curricula:
        definition, db = studies.load(curriculum), out / f"{curriculum}.db"
        runs = (seeds or len(definition.confirm_seeds)) * (2 + common + len(definition.baselines))
        steps.append(_planned(f"E4 {curriculum}: the paper's xi{', the common xi' if common else ''} against fixed "
                              f"counts", "confirm", curriculum, db, (*run_args, *common_args), seeds, runs, profile,
                              cost and cost.epoch_s * scaled_epochs(definition, profile)))
    # Every DB in `out` too: a plan run in parts (--envs push) reports on what the earlier parts stored.
    dbs = sorted({str(step.db) for step in steps} | {str(db) for db in out.glob("*.db")})
    steps.append(Step("the report", ("reports", "--profile", profile, "--out", str(out), "--db", *dbs,
                                     *(("--before", *before) if before else ())),
                      out / "REPORT.md", (), 0))
    return tuple(steps)


def _planned(name: str, kind: str, env: str, db: Path, run_args: tuple[str, ...], seeds: int | None, runs: int,
             profile: str, trial_cpu_s: float | None) -> Step:
    """The step of a planned study: `rig-autotune confirm` or `rig-autotune sensitivity` (its kind)."""
    command = ("rig_autotune", kind, "--env", env, *run_args, "--db", str(db),
               *(("--seeds", str(seeds)) if seeds else ()))
    return Step(name, command, db, (study_name(env, kind, profile),), runs, trial_cpu_s, drains=True)


@dataclass(frozen=True)
class Progress:
    """What a step's DB holds of it."""

    done: int
    """done trials (COMPLETE; in a confirmation also those that failed with an error, which are not rerun)"""
    cpu_s: tuple[float, ...]
    """CPU seconds of each of its COMPLETE trials (a RIG trial's cost, an E1 run's wall_s)"""
    cpus: frozenset[str] = frozenset()
    """the CPUs those were measured on (their cpu user attribute; UNRECORDED where a trial lacks it)"""


def progress(step: Step, profile: str) -> Progress:
    if step.trials == 0 or not step.db.exists():
        return Progress(0, ())
    storage = resolve(None, str(step.db), None, None, must_exist=True).open()
    names = step.studies or tuple(s.study_name for s in optuna.get_all_study_summaries(storage, include_best_trial=False)
                                  if s.study_name.endswith(f"-{profile}"))
    done, cpu_s, cpus = 0, [], set()
    for name in names:
        if name not in optuna.get_all_study_names(storage):
            continue
        study = optuna.load_study(study_name=name, storage=storage)
        trials = study.get_trials(deepcopy=False)
        tally = Tally.of(trials)
        done += tally.done(StudyPlan.from_study(study)) if step.studies else tally.complete
        costed = [t for t in trials if t.state == TrialState.COMPLETE and _cpu_s(t) is not None]
        cpu_s += [_cpu_s(t) for t in costed]
        cpus |= {t.user_attrs.get("cpu", UNRECORDED) for t in costed}
    return Progress(min(done, step.trials), tuple(cpu_s), frozenset(cpus))


def _cpu_s(trial: optuna.trial.FrozenTrial) -> float | None:
    """A RIG trial's CPU seconds (its cost), or an E1 run's wall_s (one thread in a process of its own)."""
    return trial.user_attrs["cost"]["cpu_s"] if "cost" in trial.user_attrs else trial.user_attrs.get("wall_s")


def status_line(index: int, steps: tuple[Step, ...], states: list[Progress], profile: str, workers: int) -> str:
    """`[reproduce i/n] <step>: its trials; the plan's trials and ETA`, from each step's progress (`states`:
    read once for all the lines it serves, as reading a step's DB takes a second). The ETA: each step's
    trials left times the CPU seconds of one (the mean of its stored trials, else the profile's measured
    cost), over the cores that the workers use; it says so where those were measured on other CPUs, whose
    speeds differ (rig.device.cpu_name)."""
    total, done = sum(s.trials for s in steps), sum(p.done for p in states)
    left = [(s.trials - p.done, statistics.mean(p.cpu_s) if p.cpu_s else s.trial_cpu_s) for s, p in zip(steps, states)]
    cores = min(workers, len(os.sched_getaffinity(0)))
    if any(trials and cpu_s is None for trials, cpu_s in left):
        eta = f"unknown (no measured cost of a {profile} trial)"
    else:
        eta = clock(sum(trials * cpu_s for trials, cpu_s in left if trials) / cores)
        used = set().union(*(p.cpus for s, p in zip(steps, states) if s.trials > p.done and p.cpu_s))
        if used - {here := cpu_name()}:  # only the costs this ETA multiplies: a finished step's are not
            eta += f", from costs measured on other or unrecorded CPUs (this one: {here})"
    step, state = steps[index], states[index]
    own = f"{state.done}/{step.trials} trials stored" if step.trials else "always rerun"
    return f"[reproduce {index + 1}/{len(steps)}] {step.name} ({own}); plan {done}/{total} trials, ETA {eta}"


def run(steps: tuple[Step, ...], profile: str, workers: int) -> int:
    """Runs each unfinished step in order; the first failing step's exit code, else 0. After a drain (SIGUSR1),
    no step starts: 128 + the signal."""
    with drain_signal() as drained:
        for index, step in enumerate(steps):
            states = [progress(s, profile) for s in steps]  # again before each step: the last one stored trials
            print(status_line(index, steps, states, profile, workers), file=sys.stderr, flush=True)
            if step.trials and states[index].done >= step.trials:
                continue
            if drained:
                print(f"reproduce: drained by {DRAIN_SIGNAL.name} before {step.name}; rerun the same command to go "
                      "on", file=sys.stderr)
                return 128 + DRAIN_SIGNAL
            step.db.parent.mkdir(parents=True, exist_ok=True)
            started = time.perf_counter()
            code = _run_step(step, drained)
            if code:
                print(f"reproduce: {step.name} stopped with exit code {code}; rerun the same command to resume "
                      f"(the step alone: python -m {' '.join(step.command)})", file=sys.stderr)
                return code
            print(f"[reproduce] {step.name}: done in {clock(time.perf_counter() - started)}", file=sys.stderr)
    print(f"reproduce: every step is done; the report is {steps[-1].db}", file=sys.stderr)
    return 0


def _run_step(step: Step, drained: list[signal.Signals]) -> int:
    """The step's command, to its end. SIGTERM and SIGHUP sent to this process alone (`timeout`, `kill`) are passed
    on, so that the step stops as it would have, its trials requeued; Ctrl-C's SIGINT reaches the step from the
    terminal itself, so this process only waits for it (a SIGINT of its own would be the step's second). SIGUSR1
    is recorded in `drained`, and passed on to a step that drains."""
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {DRAIN_SIGNAL})  # until the step's handler is in place
    try:
        proc = subprocess.Popen([sys.executable, "-P", "-m", *step.command])  # -P: see harness.launch
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)

    def drain(signum, _frame):
        drained.append(signal.Signals(signum))
        if step.drains:
            proc.send_signal(signum)

    previous = {sig: signal.signal(sig, lambda signum, _frame: proc.send_signal(signum))
                for sig in (signal.SIGTERM, signal.SIGHUP)}
    previous[DRAIN_SIGNAL] = signal.signal(DRAIN_SIGNAL, drain)
    previous[signal.SIGINT] = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        return proc.wait()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def main(argv: list[str] | None = None) -> None:
    parser = OneLineParser(prog="python -m rig_autotune.reproduce", description=__doc__.splitlines()[0],
                           epilog="SIGTERM stops the running step, its trials requeued; SIGUSR1 lets the running step "
                                  "finish its trials and starts no other step. A rerun goes on either way.")
    add_profile(parser)
    parser.add_argument("--out", type=Path, help="results folder (default: results/PROFILE)")
    parser.add_argument("--workers", type=positive, default=4, help="worker processes of each study (default 4)")
    parser.add_argument("--envs", nargs="*", choices=E2_ENVS, default=E2_ENVS, help="E2's envs (default: all four)")
    parser.add_argument("--curricula", nargs="*", choices=E4_CURRICULA, default=E4_CURRICULA,
                        help="E4's curricula (default: both)")
    parser.add_argument("--no-e1", action="store_true", help="leave out E1")
    parser.add_argument("--trials", type=positive, help="TPE trials per study (default: the definitions', 40)")
    parser.add_argument("--seeds", type=positive, help="confirmation seeds per method (default: the definitions', 10)")
    parser.add_argument("--before", nargs="*", default=[],
                        help="an earlier reproduction's DBs at this profile's name (e.g. results/quick-v1/*.db): the "
                             "report sets their claims beside these")
    parser.add_argument("--dry-run", action="store_true", help="print the plan and its progress, run nothing")
    args = parser.parse_args(argv)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    out = args.out or RESULTS_DIR / args.profile
    steps = plan(args.profile, out, args.workers, tuple(args.envs), tuple(args.curricula), not args.no_e1,
                 args.trials, args.seeds, tuple(args.before))
    try:
        if args.dry_run:
            states = [progress(step, args.profile) for step in steps]
            for index in range(len(steps)):
                print(status_line(index, steps, states, args.profile, args.workers))
                print(f"    python -m {' '.join(steps[index].command)}")
            return
        code = run(steps, args.profile, args.workers)
    except ValueError as error:  # a DB of the plan that is not an Optuna storage, or unreadable
        fail(str(error), prog=parser.prog)
    sys.exit(code)


if __name__ == "__main__":
    main()
