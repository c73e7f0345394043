"""`rig-autotune`: train one run, or run the studies of the harness.

Bad input exits with code 2 and one line on stderr; a loss that turns NaN exits with code 1.
A subcommand is an `_add_<name>(subparsers)` that sets `run=` to its handler, listed in SUBCOMMANDS;
handlers check their arguments, then import what they drive (torch, Optuna), so that `--help` and a bad
argument are answered at once.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from importlib.metadata import version
from pathlib import Path

import studies
from harness.args import STORAGE_VAR, OneLineParser, comma_names, fail, port, positive
from harness.choices import OBJECTIVES, PRUNERS
from harness.definition import DEFAULT_FIXED, StudyDefinition
from harness.helptext import add_profile, field_doc, field_help
from rig.config import TrainConfig, describe, make_config
from rig.envs import CURRICULA, ENV_IDS

PLAN = "harness.plan:StudyPlan"
"""read for the help of the options that set its fields, without importing Optuna"""


def _add_train(subparsers) -> None:
    p = subparsers.add_parser(
        "train", help="train one RIG-SAC run and write its folder",
        description="Train RIG-SAC once. Writes OUT/config.json, OUT/epochs.csv (a row per epoch), "
                    "OUT/trajectories.npz (evaluation positions per epoch, episode and step), TensorBoard's event "
                    "files (`tensorboard --logdir OUT`), at each video epoch OUT/video-epoch-N.webp and "
                    "OUT/goals-epoch-N.png, OUT/checkpoint.pt (the whole state after the last epoch, until the run "
                    "ends) and at the end OUT/weights.pt (policy, Q-networks and VAE). A folder that holds a run is "
                    "refused unless --resume or --overwrite.")
    _add_env_arg(p)
    p.add_argument("--mode", choices=("autotune", "fixed"), default="autotune", help=field_help(TrainConfig, "mode"))
    p.add_argument("--xi", type=float, help=field_help(TrainConfig, "xi"))
    for name in ("n_e", "n_b", "n_theta"):
        p.add_argument(f"--{name.replace('_', '-')}", type=int, help=field_help(TrainConfig, name, "the profile's"))
    add_profile(p)
    p.add_argument("--epochs", type=int, help=field_help(TrainConfig, "epochs", "the profile's"))
    p.add_argument("--seed", type=int, default=0, help=field_help(TrainConfig, "seed"))
    p.add_argument("--threads", type=int, default=1, help=field_help(TrainConfig, "threads", 1))
    p.add_argument("--bf16", action="store_true",
                   help=f"{field_doc(TrainConfig, 'sac_bf16')}; and {field_doc(TrainConfig, 'vae_bf16')}: where the "
                        f"device computes it natively (AMX or AVX-512 BF16 CPUs, GPUs), float32 with a note elsewhere")
    _add_elbo_args(p)
    _add_device_arg(p)
    p.add_argument("--video-epochs", type=int, nargs="*", metavar="EPOCH",
                   help=f"{field_doc(TrainConfig, 'video_epochs')} (default: -1; none given: no video)")
    p.add_argument("--video-episodes", type=positive, help=field_help(TrainConfig, "video_episodes", 1))
    p.add_argument("--out", type=Path, help="run folder (default: runs/ENV-MODE-PROFILE-sSEED)")
    p.add_argument("--resume", action="store_true",
                   help="continue the stopped run in OUT from its checkpoint, as if it had not stopped (give the "
                        "arguments it was started with; --epochs may grow)")
    p.add_argument("--overwrite", action="store_true", help="replace the run that OUT holds")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_train)


def _add_env_arg(p) -> None:
    """--env of the commands that train: rig.envs' envs and curricula, or any registered id."""
    p.add_argument("--env", default="nowall",
                   help=f"{field_doc(TrainConfig, 'env')}: {', '.join([*ENV_IDS, *CURRICULA])} (default: nowall)")


def _add_elbo_args(p) -> None:
    p.add_argument("--elbo-convention", choices=("reference", "per-image"),
                   help=field_help(TrainConfig, "elbo_convention"))
    p.add_argument("--beta", type=float, help=field_help(TrainConfig, "beta"))


def _add_device_arg(p) -> None:
    p.add_argument("--device", default="auto",
                   help="auto (the default: the first CUDA GPU when torch sees one, else the CPU), cpu, cuda or "
                        "cuda:N; workers of a study each take their own GPU while there are enough, else share")


def _train(args) -> None:
    from rig.envs import env_schedule, file_stem

    fixed_counts = {"n_e": args.n_e, "n_b": args.n_b, "n_theta": args.n_theta}
    if args.mode == "autotune" and any(v is not None for v in fixed_counts.values()):
        fail("--n-e, --n-b and --n-theta apply to --mode fixed; autotune sets them from --xi")
    if args.mode == "fixed" and args.xi is not None:
        fail("--xi applies to --mode autotune")
    values = dict(env=args.env, mode=args.mode, xi=args.xi, seed=args.seed, epochs=args.epochs, threads=args.threads,
                  elbo_convention=args.elbo_convention, beta=args.beta, video_episodes=args.video_episodes,
                  video_epochs=None if args.video_epochs is None else tuple(args.video_epochs), **fixed_counts)
    try:
        env_schedule(args.env)
        make_config(args.profile, **values)  # checked before torch loads
    except ValueError as error:
        fail(str(error))
    from rig import precision
    from rig.device import resolve
    from rig.run_dir import open_run
    from rig.trainer import NonFiniteLossError, train

    try:
        device = resolve(args.device)
        bf16 = args.bf16 and precision.native(device)
        if args.bf16 and not bf16:
            print(f"--bf16: {device} does not compute bfloat16 natively (on a CPU: no AMX or AVX-512 BF16), "
                  f"where it is slower than float32; running float32", file=sys.stderr)
        config = make_config(args.profile, **values, device=device, sac_bf16=bf16 or None, vae_bf16=bf16 or None)
        out = args.out or Path("runs") / f"{file_stem(args.env)}-{args.mode}-{args.profile}-s{args.seed}"
        writer, resumed = open_run(out, config, args.resume, args.overwrite)
    except ValueError as error:
        fail(str(error))
    _print_start(config)
    progress = _Progress(config.epochs, disable=args.quiet, done=resumed.epochs_done if resumed else 0)

    def callback(stats):
        writer(stats)
        progress(stats)

    try:
        train(config, callback, checkpoint=writer.checkpoint, resume=resumed, weights=writer.weights)
    except NonFiniteLossError as error:
        progress.close()
        fail(f"{error}; epochs done are in {writer.out}", code=1)
    except KeyboardInterrupt:
        progress.close()
        fail(f"interrupted; epochs done are in {writer.out}; --resume continues the run", code=130)
    writer.finished()
    progress.close()
    print(f"wrote {writer.out}", file=sys.stderr)


class _Progress:
    """A bar over epochs showing the latest metrics."""

    def __init__(self, epochs: int, disable: bool, done: int = 0):
        from tqdm import tqdm

        # disable=None: no bar where stderr is not a terminal (a log file gets no cursor moves)
        self.bar = tqdm(total=epochs, initial=done, unit="epoch", disable=disable or None, dynamic_ncols=True)

    def __call__(self, stats) -> None:
        self.bar.set_postfix(img_dist=f"{stats.image_distance:.2f}", goal_dist=f"{stats.goal_distance:.2f}",
                             neg_elbo=f"{stats.neg_elbo:.1f}", n_e=stats.n_e, n_b=stats.n_b, refresh=False)
        self.bar.update()

    def close(self) -> None:
        self.bar.close()


def _print_start(config) -> None:
    """The profile's values and the device the run took, before it starts."""
    from rig import device

    print(describe(config), file=sys.stderr)
    print(device.describe(config), file=sys.stderr)


def _add_study_env_arg(p, default: str | None = "nowall", help: str = "(default: nowall)") -> None:
    """--env, one of the envs with a definition in studies/, the list that --help and the refusals show, or a
    user's env (the handlers check it with rig.envs.env_schedule)."""
    p.add_argument("--env", default=default, metavar="ENV",
                   help=f"an env with a study definition in studies/: {', '.join(studies.ENVS)}, or a gymnasium id "
                        f"(module:Id imports module first) with the goal interface, which takes the paper's search "
                        f"spaces {help}")


def _add_storage_args(p, default: str) -> None:
    p.add_argument("--db", help=f"SQLite database file (default: {default}, in the current folder)")
    p.add_argument("--storage", default=os.environ.get(STORAGE_VAR) or None,
                   help="a SQLAlchemy URL instead of --db: postgresql://user:pw@host/db (workers on many machines) or "
                        f"sqlite:///path (default: the environment variable {STORAGE_VAR}, which keeps a password "
                        "off the command line)")
    p.add_argument("--artifacts", help="folder of the trials' trajectories (default: DB-artifacts next to the "
                                       "SQLite file, else artifacts in the current folder)")


def _add_worker_args(p) -> None:
    p.epilog = ("Ctrl-C, SIGTERM or SIGHUP stops the workers now, their trials requeued; SIGUSR1 lets them finish "
                "their running trials first and start no other. Either way a rerun of the same command goes on.")
    p.add_argument("--workers", type=positive, default=4,
                   help="worker processes (default 4; no more than trials are left)")
    p.add_argument("--threads", type=positive,
                   help="threads per worker (default: cores // workers, at least 1)")
    p.add_argument("--keep-checkpoints", action="store_true",
                   help="keep each trial's checkpoint (its whole state after its last epoch, in "
                        "ARTIFACTS/checkpoints/) when the trial ends; by default it is deleted then")
    p.add_argument("--keep-weights", choices=("best", "all"), default="best",
                   help="whose final policy, Q-networks and VAE stay in ARTIFACTS/weights/STUDY/trial-N.pt: the "
                        "study's best trials' (the default; a Pareto front in a multi-objective study) or every "
                        "COMPLETE trial's (about 2 MB each at quick)")
    _add_device_arg(p)


def _add_bf16_arg(p) -> None:
    p.add_argument("--bf16", action="store_true",
                   help=f"for new studies: {field_doc(PLAN, 'bf16')} (AMX or AVX-512 BF16 CPUs, GPUs; refused "
                        f"where a worker's device lacks it). A study keeps the precision it was created with; a rerun "
                        f"names it again")


def _add_study(subparsers) -> None:
    p = subparsers.add_parser(
        "study", help="Optuna TPE over the fixed counts and/or xi (experiment E2)",
        description="Create the env's TPE studies (<env>-fixed-<profile>, <env>-autotune-<profile>) once and run "
                    "worker processes on them until each has its budget of COMPLETE trials. Rerunning resumes.")
    _add_study_env_arg(p)
    p.add_argument("--mode", choices=("both", "fixed", "autotune"), default="both",
                   help="which studies: fixed (N_e, N_b, N_theta), autotune (xi), or both (default)")
    add_profile(p)
    p.add_argument("--trials", type=positive,
                   help=field_help(StudyDefinition, "trials", f"the definition's, {StudyDefinition.trials}"))
    _add_objectives_arg(p)
    _add_bf16_arg(p)
    p.add_argument("--force", action="store_true",
                   help="run a search over xi even where the clips decide most of its range at L after "
                        "pretraining (refused by default: such a search compares the bounds, not the method)")
    p.add_argument("--pruner", choices=PRUNERS, default="none",
                   help=f"for new studies: {field_doc(PLAN, 'pruner')}. Default none, so that methods compare at "
                        f"equal budgets; a study keeps the pruner it was created with")
    p.add_argument("--reevaluate", type=positive, metavar="K",
                   help=f"after the search, rerun its K best trials at the definition's reevaluate_seeds (default "
                        f"{', '.join(map(str, StudyDefinition.reevaluate_seeds))}: none of the search's or the "
                        f"confirmation's), in the companion study <study>-reevaluate; the pick is the trial of the "
                        f"best mean over its reruns, which `confirm --reevaluated` confirms")
    _add_heartbeat_arg(p)
    _add_worker_args(p)
    _add_storage_args(p, "ENV.db")
    p.set_defaults(run=_study)


def _add_heartbeat_arg(p) -> None:
    p.add_argument("--heartbeat", type=positive, default=30,
                   help=f"for new studies: {field_help(PLAN, 'heartbeat_s', 30)}")


def _add_objectives_arg(p) -> None:
    p.add_argument("--objectives", default="distance",
                   help=f"{field_doc(PLAN, 'objectives')}, in studies of their own, "
                        f"<env>-<mode>-mo-<cost>-<profile>. One of distance, distance,cost or distance,cpu "
                        f"({'; '.join(f'{k}: {v}' for k, v in OBJECTIVES.items())}) (default: distance)")


def _add_worker(subparsers) -> None:
    p = subparsers.add_parser(
        "worker", help="join existing studies, e.g. from another machine",
        description="Run worker processes on studies that `study` or `confirm` created; with --storage "
                    "postgresql://... workers on many machines share them.")
    p.add_argument("--study", action="append", required=True, help="study name (repeatable)")
    _add_worker_args(p)
    _add_storage_args(p, "none")
    p.set_defaults(run=_worker)


def _add_confirm(subparsers) -> None:
    p = subparsers.add_parser(
        "confirm", help="the confirmation runs: best fixed, best xi and the limited baselines, per seed",
        description="After both TPE studies of ENV and PROFILE reached their budgets: create <env>-confirm-<profile> "
                    "in the same storage with a run per seed of the Optuna-best fixed counts, the Optuna-best "
                    "xi and each limited baseline, and run workers on it. A definition with given values (the "
                    "curricula of E4: nav-curriculum, robot-curriculum) runs those instead, with no TPE study.")
    _add_planned_args(p, _confirm)
    p.add_argument("--methods", type=comma_names, default=(), metavar="NAMES",
                   help="only these methods, comma-separated (e.g. optuna-best-fixed,optuna-best-xi: a second study's "
                        "best values, where the baselines ran in another DB); a rerun without it adds the rest")
    p.add_argument("--common-xi-from", nargs="+", metavar="DB",
                   help="also run the one xi that claim C7's rule picks for every env of E2 (method common-xi) from "
                        "the TPE studies over xi of nowall, multiwall, push and multipush in these SQLite files or "
                        "storage URLs (docs/beyond-the-paper.md)")
    p.add_argument("--reevaluated", action="store_true",
                   help="also run each TPE study's re-evaluated pick (methods reevaluated-best-fixed and "
                        "reevaluated-best-xi), after `study --reevaluate K`")
    _add_objectives_arg(p)


def _add_planned_args(p, run) -> None:
    """The options of a planned study's command (confirm, sensitivity): env, profile, seeds, precision, workers and
    storage; `run` its handler."""
    _add_study_env_arg(p)
    add_profile(p)
    p.add_argument("--seeds", type=positive, help="runs per method (default: the definition's, 10)")
    _add_bf16_arg(p)
    _add_heartbeat_arg(p)
    _add_worker_args(p)
    _add_storage_args(p, "ENV.db")
    p.set_defaults(run=run)


def _add_sensitivity(subparsers) -> None:
    p = subparsers.add_parser(
        "sensitivity", help="E5: the paper's counts against the three limited baselines, per seed",
        description="Whether ENV's objective at PROFILE responds to N_e, N_b and N_theta at all, before a search: "
                    "create <env>-sensitivity-<profile> with a run per seed (the confirmation seeds, paired across "
                    "methods) of the paper's Optuna-selected fixed counts for ENV (for an env the paper selected none "
                    f"for, a user's or a curriculum: its default fixed counts, N_e {DEFAULT_FIXED.n_e:,}, N_b "
                    f"{DEFAULT_FIXED.n_b:,}, N_theta {DEFAULT_FIXED.n_theta:,}) and "
                    "of each limited baseline, scaled to the profile as the confirmation runs are, and run workers "
                    "on it. Needs no other study. `make report` tabulates each baseline's paired effect on the final "
                    "image distance; C3's equivalence counts only where its margin is below the smallest effect.")
    _add_planned_args(p, _sensitivity)


def _add_pbt(subparsers) -> None:
    p = subparsers.add_parser(
        "pbt", help="population-based training over the fixed counts (a third method; needs .[pbt])",
        description="Ray Tune's population-based training over N_e, N_b, N_theta within ENV's TPE ranges: POPULATION "
                    "members of a TPE trial's epochs each (default: the TPE study's trial budget, so as many "
                    "epochs as one TPE study), perturbed every INTERVAL epochs. Each member's final lineage is "
                    "recorded as a trial of <env>-pbt-<profile> in the same storage, for the reports. Needs Ray "
                    "Tune: pip install '.[pbt]'.")
    _add_study_env_arg(p)
    add_profile(p)
    p.add_argument("--population", type=positive, help="members (default: the definition's TPE trials, 40)")
    p.add_argument("--interval", type=positive, help="epochs between perturbations (default: a fifth of a run)")
    p.add_argument("--concurrent", type=positive, default=2, help="members training at once (default 2)")
    p.add_argument("--threads", type=positive, default=1, help="torch threads per member (default 1)")
    _add_storage_args(p, "ENV.db")
    p.set_defaults(run=_pbt)


def _pbt(args) -> None:
    from harness.definition import scaled_epochs
    from rig.envs import env_schedule

    try:
        env_schedule(args.env)
        definition = studies.load(args.env)
        population = args.population or definition.trials
        if population < 2:
            raise ValueError("--population must be >= 2: a member exploits another")
    except ValueError as error:
        fail(str(error))
    from harness.pbt import PbtSettings, run_pbt  # torch and Optuna: once the arguments are good
    from harness.storage import resolve

    try:
        epochs = scaled_epochs(definition, args.profile)
        settings = PbtSettings(population=population, interval=args.interval or max(1, epochs // 5), quantile=0.25,
                               resample=0.25, concurrent=args.concurrent, threads=args.threads)
        target = resolve(args.env, args.db, args.storage, args.artifacts, must_exist=False)
        target.check_artifacts()
        try:
            import ray.tune  # noqa: F401
        except ImportError:
            raise ValueError("pbt needs Ray Tune: pip install '.[pbt]' (or make pbt)") from None
        code = run_pbt(target, definition, args.profile, settings)
    except ValueError as error:
        fail(str(error))
    sys.exit(code)


def _add_dashboard(subparsers) -> None:
    p = subparsers.add_parser("dashboard", help="optuna-dashboard on a storage, bound to 127.0.0.1",
                              description="Serve optuna-dashboard on the storage at http://127.0.0.1:PORT.")
    _add_study_env_arg(p, default=None, help="whose default database, ENV.db, to show (default: the *.db in the "
                                             "current folder written last, i.e. the latest study's)")
    p.add_argument("--port", type=port, default=8080, help="(default 8080)")
    _add_storage_args(p, "see --env")
    p.set_defaults(run=_dashboard)


def _study(args) -> None:
    from harness.choices import check_pruner, parse_objectives
    from rig.envs import env_schedule

    modes = ["fixed", "autotune"] if args.mode == "both" else [args.mode]
    try:
        objectives = parse_objectives(args.objectives)
        check_pruner(args.pruner, objectives)
        env_schedule(args.env)
        definition = studies.load(args.env)
        if args.reevaluate is not None:
            if len(objectives) > 1:
                raise ValueError(f"--reevaluate: a multi-objective study (--objectives {args.objectives}) has a Pareto "
                                 f"front, no one best to re-evaluate")
            definition.check_reevaluate(args.reevaluate, args.trials or definition.trials)
    except ValueError as error:
        fail(str(error))
    from harness.launch import default_threads  # Optuna: once the arguments are good
    from harness.plan import StudyPlan
    from harness.prepare import check_xi_range, prepare_reevaluate, prepare_tpe

    try:
        devices, target = _devices_and_storage(args, must_exist=False)
        if "autotune" in modes and not args.force:  # before any study is created: a refusal stores nothing
            plan = StudyPlan.create(definition, "tpe", "autotune", args.profile, 1, args.heartbeat, objectives, args.bf16)
            print(f"{args.env} at {args.profile}: pretraining the VAE that the search over xi shares, to check its xi "
                  f"range (minutes, unless cached; its trials then find it in the cache)", file=sys.stderr, flush=True)
            print(check_xi_range(target, plan, args.threads or default_threads(args.workers), devices[0].device),
                  file=sys.stderr)
        names = prepare_tpe(target, definition, modes, args.profile, args.trials or definition.trials, args.heartbeat,
                            objectives, args.bf16, args.pruner)
    except ValueError as error:
        fail(str(error))
    code = _run_workers(target, names, args, devices)
    if code or args.reevaluate is None:
        sys.exit(code)
    from harness.reevaluate import summary

    try:
        companions = prepare_reevaluate(target, definition, names, args.reevaluate, args.heartbeat)
    except ValueError as error:
        fail(str(error))
    code = _run_workers(target, companions, args, devices)
    for name in names:
        print(summary(target.open(), name), file=sys.stderr)
    sys.exit(code)


def _worker(args) -> None:
    from harness.devices import for_workers, require_bf16
    from harness.plan import StudyPlan
    from harness.storage import load_study, resolve

    try:
        devices = for_workers(args.device, args.workers)
        target = resolve(None, args.db, args.storage, args.artifacts, must_exist=True)
        target.check_artifacts()
        storage = target.open()
        plans = [StudyPlan.from_study(load_study(storage, name)) for name in args.study]
        if any(plan.bf16 for plan in plans):
            require_bf16(devices)
    except ValueError as error:
        fail(str(error))
    sys.exit(_run_workers(target, args.study, args, devices))


def _confirm(args) -> None:
    from harness.choices import parse_objectives

    try:
        if len(parse_objectives(args.objectives)) > 1:
            # A front has no one best trial to confirm; choosing a point of it is the user's call.
            raise ValueError(f"--objectives {args.objectives}: confirm runs the best trials of the single-objective "
                             "studies; a multi-objective study has a Pareto front instead (make report draws it): "
                             "train a point of it with `rig-autotune train`")
        definition, seeds = _planned_env(args)
        if args.reevaluated and definition.given is not None:
            raise ValueError(f"--reevaluated: {args.env} confirms the values its definition gives, not a search's "
                             f"picks")
    except ValueError as error:
        fail(str(error))
    from harness.common_xi import stored_common_xi  # Optuna: once the arguments are good
    from harness.prepare import prepare_confirm

    try:
        common = stored_common_xi(args.common_xi_from, args.profile) if args.common_xi_from else None
        if common is not None:
            print(f"the common xi of E2's TPE studies over xi at {args.profile} (claim C7's rule): {common:.4g}",
                  file=sys.stderr)
        # With given values (the curricula) nothing needs to exist before; otherwise the TPE studies do.
        devices, target = _devices_and_storage(args, must_exist=definition.given is None)
        name = prepare_confirm(target, definition, args.profile, seeds, args.heartbeat, args.bf16, args.methods,
                               common, args.reevaluated)
    except ValueError as error:
        fail(str(error))
    sys.exit(_run_workers(target, [name], args, devices))


def _planned_env(args) -> tuple[StudyDefinition, int]:
    """The definition of a planned study's env (confirm, sensitivity) and its seeds, checked; ValueError with one
    line."""
    from rig.envs import env_schedule

    env_schedule(args.env)
    definition = studies.load(args.env)
    seeds = args.seeds or len(definition.confirm_seeds)
    if seeds > len(definition.confirm_seeds):
        raise ValueError(f"--seeds {seeds}: the study definition of {args.env} defines {len(definition.confirm_seeds)} "
                         f"seeds")
    return definition, seeds


def _sensitivity(args) -> None:
    try:
        definition, seeds = _planned_env(args)
    except ValueError as error:
        fail(str(error))
    from harness.prepare import prepare_sensitivity  # Optuna: once the arguments are good

    try:
        devices, target = _devices_and_storage(args, must_exist=False)
        name = prepare_sensitivity(target, definition, args.profile, seeds, args.heartbeat, args.bf16)
    except ValueError as error:
        fail(str(error))
    sys.exit(_run_workers(target, [name], args, devices))


def _devices_and_storage(args, must_exist: bool):
    """The workers' devices (native bfloat16 checked under --bf16) and the storage of study and confirm,
    validated; ValueError with one line. Imports torch and Optuna."""
    from harness.devices import for_workers, require_bf16
    from harness.storage import resolve

    devices = for_workers(args.device, args.workers)
    if args.bf16:
        require_bf16(devices)
    target = resolve(args.env, args.db, args.storage, args.artifacts, must_exist=must_exist)
    target.check_artifacts()
    return devices, target


def _run_workers(target, names: list[str], args, devices) -> int:
    """The workers' exit code (harness.launch.run_workers)."""
    from harness.launch import default_threads, run_workers
    from harness.storage import Keep

    return run_workers(target, names, args.workers, args.threads or default_threads(args.workers), devices,
                       Keep(args.keep_checkpoints, args.keep_weights == "all"))


def _dashboard(args) -> None:
    from harness.launch import serve_dashboard
    from harness.storage import latest_db, resolve

    try:
        db = args.db or (None if args.env or args.storage else str(latest_db()))
        target = resolve(args.env, db, args.storage, args.artifacts, must_exist=True)
        target.check_artifacts()
        serve_dashboard(target, args.port)
    except ValueError as error:
        fail(str(error))
    except KeyboardInterrupt:
        sys.exit(130)


def _add_enjoy(subparsers) -> None:
    p = subparsers.add_parser(
        "enjoy", help="replay a finished run's or a study trial's policy: its distances and a video",
        description="Load the final networks of a run folder that `train` finished (RUN/weights.pt) or of a study's "
                    "trial (default: its best, whose weights the study keeps), roll out EPISODES episodes of its "
                    "deterministic policy towards env-sampled goals on its env (or --env: transfer), print each "
                    "one's distances and write them as a video: observation, goal image and VAE reconstruction side "
                    "by side, the episodes one after another.")
    p.add_argument("source", nargs="?", type=Path, metavar="RUN", help="a run folder (or give --study)")
    p.add_argument("--study", help="instead of RUN: the study, in --db or --storage, whose trial to replay")
    p.add_argument("--trial", type=int, help="the trial's number (default: the study's best)")
    p.add_argument("--env", help="the env to roll out in, with the run's actions (default: the run's own, a "
                                 "curriculum's last stage)")
    p.add_argument("--episodes", type=positive, default=5, help="episodes (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seeds the env's starts and goals (default 0)")
    p.add_argument("--out", type=Path, help="the video, an animated WebP (default: enjoy-NAME-ENV.webp in the "
                                            "current folder, NAME the run folder's or STUDY-trial-N)")
    _add_storage_args(p, "none")
    p.set_defaults(run=_enjoy)


def _enjoy(args) -> None:
    from rig.envs import env_schedule, file_stem

    try:
        if (args.source is None) == (args.study is None):
            raise ValueError("give a run folder (RUN) or --study, one of them")
        if args.trial is not None and (args.study is None or args.trial < 0):
            raise ValueError("--trial N (N >= 0) names a trial of --study")
        if args.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {args.seed}")
        if args.env is not None and len(env_schedule(args.env)) > 1:
            raise ValueError(f"--env {args.env} is a curriculum; give one of its envs")
        if args.out is not None and not args.out.parent.is_dir():
            raise ValueError(f"--out {str(args.out)!r}: folder {str(args.out.parent)!r} does not exist")
    except ValueError as error:
        fail(str(error))
    from rig.checkpoint import load_weights
    from rig.replay import replay, run_env
    from rig.run_dir import WEIGHTS

    try:
        if args.source is not None:
            path, name = args.source / WEIGHTS, args.source.resolve().name
            if not path.exists():
                raise ValueError(f"{str(args.source)!r} holds no {WEIGHTS}: not a run folder, or its run has not "
                                 "finished (`train --resume` finishes it)")
        else:
            from harness.storage import kept_weights, resolve

            target = resolve(None, args.db, args.storage, args.artifacts, must_exist=True)
            number, path = kept_weights(target, args.study, args.trial)
            name = f"{args.study}-trial-{number}"
        weights = load_weights(path)
        env = args.env or run_env(weights)
        out = args.out or Path(f"enjoy-{name}-{file_stem(env)}.webp")
        evaluation = replay(weights, env, args.episodes, args.seed)
    except ValueError as error:
        fail(str(error))
    print(f"{path}: {weights.epochs_done} epochs of {weights.config['env']}; {args.episodes} episodes on {env}, "
          f"seed {args.seed}")
    for episode in range(args.episodes):
        print(f"episode {episode}: image distance {evaluation.image_distance[episode]:.4g}, goal distance "
              f"{evaluation.goal_distance[episode]:.4g}, {'success' if evaluation.success[episode] else 'no success'}")
    print(f"mean: image distance {evaluation.image_distance.mean():.4g}, goal distance "
          f"{evaluation.goal_distance.mean():.4g}, success {evaluation.success.mean():.0%}")
    try:
        out.write_bytes(evaluation.rollouts.video)
    except OSError as error:
        fail(f"cannot write --out {str(out)!r}: {error.strerror or error}")
    print(f"wrote {out}", file=sys.stderr)


def _add_calibrate(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate", help="L after pretraining and the counts that xi values give, before a long run",
        description="Pretrain the VAE exactly as `train` would (same env, profile and seed), then show its held-out "
                    "-beta-ELBO L and the counts N_e, N_theta, N_b that the auto-tune rule gives from it for xi = the "
                    "search range's ends and the paper's value for ENV. Warns when N_e sits at a bound for more than "
                    "half of the xi search range (log scale, as TPE samples it): a study over xi would then mostly "
                    "search the bounds.")
    _add_env_arg(p)
    add_profile(p)
    p.add_argument("--seed", type=int, default=0, help=field_help(TrainConfig, "seed"))
    p.add_argument("--xi", type=float, action="append", help="an xi to show (repeatable; default: the range's ends "
                                                             "and the paper's xi for ENV)")
    p.add_argument("--threads", type=int, default=1, help=field_help(TrainConfig, "threads", 1))
    _add_elbo_args(p)
    _add_device_arg(p)
    p.set_defaults(run=_calibrate)


def _calibrate(args) -> None:
    from rig.envs import env_schedule

    values = dict(env=args.env, mode="autotune", seed=args.seed, threads=args.threads,
                  elbo_convention=args.elbo_convention, beta=args.beta)
    try:
        env_schedule(args.env)
        make_config(args.profile, **values)  # checked before torch loads
        try:
            definition = studies.load(args.env)
        except ValueError:  # an env without a study definition: the paper's range, no paper value
            definition = None
        xi_range = definition.xi if definition else (0.1, 2.0)
        paper = definition and (definition.paper or definition.given)
        xis = tuple(args.xi or sorted({xi_range[0], xi_range[1], *([paper.xi] if paper else [])}))
        if not all(math.isfinite(xi) and xi > 0 for xi in xis):
            raise ValueError(f"--xi must be finite and > 0, got {', '.join(map(str, xis))}")
    except ValueError as error:
        fail(str(error))
    from rig.calibrate import calibrate
    from rig.device import resolve

    try:
        config = make_config(args.profile, **values, device=resolve(args.device))
    except ValueError as error:
        fail(str(error))
    _print_start(config)
    result = calibrate(config, xis, xi_range)
    terms = result.pretrain
    print(f"{args.env}, profile {args.profile}, seed {args.seed}: L = {terms.neg_elbo:.0f} after pretraining "
          f"({config.elbo_convention} units, beta {config.beta:g}; KL {terms.kl:.1f} nats, SSE {terms.sse:.1f})")
    print(f"{'xi':>8} {'N_e':>7} {'N_theta':>7} {'N_b':>8}   bounds N_e, N_theta [{config.n_min}, {config.n_max}], "
          f"N_b [{config.n_b_min}, {config.n_b_max}]")
    for row in result.rows:
        note = "  at a bound" if row.clipped else ""
        note += "  (the paper's xi)" if paper and row.xi == paper.xi else ""
        print(f"{row.xi:>8.3g} {row.counts.n_e:>7} {row.counts.n_theta:>7} {row.counts.n_b:>8}{note}")
    print(f"N_e sits at a bound for {result.clipped_share:.0%} of xi in [{xi_range[0]:g}, {xi_range[1]:g}] (log scale)")
    if result.mostly_clipped:
        print("rig-autotune: warning: the clips decide most of the xi range; check the -ELBO convention "
              "(--elbo-convention) and the profile's bounds before a study", file=sys.stderr)


def _add_report(subparsers) -> None:
    p = subparsers.add_parser(
        "report", help="the figures and REPORT.md from the study DBs (rig-autotune report --help)", add_help=False,
        description="python -m reports, run as a subcommand: the current folder cannot hide its packages (python -m "
                    "puts it first on the import path, where a folder named studies/ would be taken for the package)")
    p.set_defaults(run=_report, passes_on=True)  # its arguments are python -m reports's (main hands them on)


def _report(args) -> None:
    import runpy

    sys.argv = ["rig-autotune report", *args.passed_on]
    runpy.run_module("reports", run_name="__main__")


SUBCOMMANDS = (_add_train, _add_enjoy, _add_calibrate, _add_study, _add_worker, _add_confirm, _add_sensitivity,
               _add_pbt, _add_dashboard, _add_report)
"""each adds one subcommand, in the order `--help` lists them"""


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="rig-autotune", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"rig-autotune {version('rig-autotune')}")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for add in SUBCOMMANDS:
        add(subparsers)
    return parser


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if rest and not getattr(args, "passes_on", False):
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    args.passed_on = rest
    args.run(args)


if __name__ == "__main__":
    main()
