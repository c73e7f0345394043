"""Population-based training (Jaderberg et al. 2017) over (N_e, N_b, N_theta): a third method beside TPE
over fixed counts and TPE over xi, on Ray Tune's PopulationBasedTraining (the optional extra
`pip install '.[pbt]'`), with the trainer as the members' checkpointable trainable.

Budget: `population` members, each trained for a TPE trial's epochs, so P x epochs member-epochs; the
default P is the TPE study's trial budget (40 x 50 epochs at quick), the same number of epochs trained
as one TPE study, and each member's final model has had as many epochs as any trial's. (Exploit copies a
model, not training: a member's lineage is always `epochs` long.) Every member starts from the same
pretrained VAE (the plan's vae_seed, through the storage's pretrain cache), as a TPE search's trials do.

Every `interval` epochs a member in the bottom quantile takes a top-quantile member's checkpoint (exploit)
and its counts times 0.8 or 1.2, or (with probability 1/4) counts drawn afresh, within the TPE study's
ranges (explore); it trains on from that state with the new counts. At most `concurrent` members train
at once: Ray pauses the others at each perturbation point, so the population advances in step.

Results: study `<env>-pbt-<profile>` in the same storage gets one COMPLETE trial per member (method
`pbt`) with the user attributes the other trials have: its final lineage's series (from epoch 0: exploit
copies a history too; its n_e, n_b, n_theta are the member's schedule of counts), cost, config (of its
last epochs), seed (of the lineage's first member), and the objective as a TPE trial's. Ray's schedule of
perturbations depends on which member finishes first, so a rerun with the same seed may differ.
"""

from __future__ import annotations

import dataclasses
import math
import os
import random
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import optuna

from harness.definition import PBT_METHOD, Counts, StudyDefinition, scaled_counts
from harness.launch import clock
from harness.objective import Recorder, objective
from harness.plan import PLAN_ATTR, StudyPlan, Tally, study_name
from harness.storage import StorageTarget, load_study
from rig.checkpoint import TrainerState, load
from rig.config import make_config
from rig.device import cpu_name
from rig.pretrain_cache import PretrainCache
from rig.trainer import epochs_of, train

SETTINGS_ATTR = "pbt"
"""the study user attribute holding its PbtSettings (those that shape the search)"""
STATE = "state.pt"
"""the trainer's checkpoint file in each of Ray's checkpoint folders"""
PARAMS = ("N_e", "N_b", "N_theta")
KEEP = 3
"""checkpoints Ray keeps per member: a paused member's exploit may still need a donor's older one (Ray
warns below 3); checkpoints are taken only at perturbations and at the end"""
OBJECT_STORE_BYTES = 200 * 2**20
"""Ray's shared-memory object store (its default is 30% of the memory)"""


@dataclass(frozen=True)
class PbtSettings:
    """How the population is run; stored with the study (user attribute `pbt`)."""

    population: int
    """members, each trained for the plan's epochs"""
    interval: int
    """epochs between perturbations (exploit and explore)"""
    quantile: float
    """fraction of the population at the bottom that exploits the same fraction at the top"""
    resample: float
    """probability that an explored count is drawn afresh rather than scaled by 0.8 or 1.2"""
    concurrent: int
    """members training at once (one CPU each)"""
    threads: int
    """torch threads per member"""


def run_pbt(target: StorageTarget, definition: StudyDefinition, profile: str, settings: PbtSettings) -> int:
    """Runs the population into `<env>-pbt-<profile>` and records every member once all have finished (a
    study that holds them is left as it is; an interrupted or partly failed population is resumed from
    its members' checkpoints by a rerun); the exit code: 0 when recorded, 1 when some member failed."""
    # No worker claims its trials, so the plan's heartbeat is never used.
    plan = StudyPlan.create(definition, "pbt", "fixed", profile, settings.population, heartbeat_s=30)
    name = study_name(definition.env, PBT_METHOD, profile)
    study = _prepare(target, name, plan, settings)
    if Tally.of(study.get_trials(deepcopy=False)).complete >= settings.population:
        print(f"{name} already holds its population", flush=True)
        return 0
    import ray
    from ray import tune
    from ray.tune.schedulers import PopulationBasedTraining
    from ray.tune.search.basic_variant import BasicVariantGenerator

    random.seed(plan.seed)  # Ray's explore step draws from Python's generator
    ranges = {"N_e": plan.n_e, "N_b": plan.n_b, "N_theta": plan.n_theta}
    domains = {key: tune.lograndint(low, high + 1) for key, (low, high) in ranges.items()}

    def clipped(config: dict) -> dict:
        return {**config, **{key: int(min(max(config[key], low), high)) for key, (low, high) in ranges.items()}}

    scheduler = PopulationBasedTraining(time_attr="epochs_done", perturbation_interval=settings.interval,
                                        hyperparam_mutations=domains, quantile_fraction=settings.quantile,
                                        resample_probability=settings.resample, custom_explore_fn=clipped)
    folder = target.artifacts / "pbt" / name
    trainable = tune.with_resources(tune.with_parameters(_member, plan=plan, settings=settings,
                                                         cache=target.pretrain_cache()), {"cpu": 1})
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # Ray reports usage to its makers unless told not to
    os.environ["RAY_CHDIR_TO_TRIAL_DIR"] = "1"  # each member in a working folder of its own (_member)
    # A small object store: only configs and metrics travel through it (checkpoints go through files).
    ray.init(num_cpus=settings.concurrent, object_store_memory=OBJECT_STORE_BYTES, include_dashboard=False,
             configure_logging=False, log_to_driver=False)
    try:
        if tune.Tuner.can_restore(str(folder)):  # an interrupted run goes on from its members' checkpoints
            tuner = tune.Tuner.restore(str(folder), trainable, resume_unfinished=True, resume_errored=True)
        else:
            tuner = tune.Tuner(
                trainable, param_space={**domains, "member": tune.grid_search(list(range(settings.population)))},
                # At most `concurrent` members at once: Ray has that many CPUs and each member takes one.
                # reuse_actors: an exploit resets a member's actor (its cwd too) instead of starting a process
                tune_config=tune.TuneConfig(scheduler=scheduler, metric="objective", mode="min", reuse_actors=True,
                                            search_alg=BasicVariantGenerator(random_state=plan.seed)),
                run_config=tune.RunConfig(name=name, storage_path=str(folder.parent), verbose=0,
                                          callbacks=[_progress(name, settings.population, plan.epochs)],
                                          checkpoint_config=tune.CheckpointConfig(num_to_keep=KEEP)))
        results = tuner.fit()
    finally:
        ray.shutdown()
    failed = [r for r in results if r.error is not None or r.checkpoint is None]
    for result in failed:
        print(f"{name} {Path(result.path).name}: {result.error or 'no checkpoint'}", flush=True)
    if failed:  # nothing recorded: a rerun resumes the population, these members too
        print(f"{name}: {len(failed)} of {settings.population} members failed; rerun to resume", flush=True)
        return 1
    # In Ray's order of the trials (their folders' names): exploit copies a config, its "member" too.
    for member, result in enumerate(sorted(results, key=lambda r: Path(r.path).name)):
        with result.checkpoint.as_directory() as checkpoint:
            _record(study, target, plan, load(Path(checkpoint) / STATE), result.config, member)
    shutil.rmtree(folder, ignore_errors=True)  # the members' checkpoints; their lineages are in the study now
    print(f"{name}: {settings.population} members recorded", flush=True)
    return 0


def _progress(name: str, population: int, epochs: int) -> "ray.tune.Callback":
    """Ray Tune's callback of the run's progress: a line on stderr each time the population has trained another
    epoch per member on average (15 lines at quick), with the epochs done of all, the best objective among the
    members' latest and an ETA, as a study's lines give (Ray's own are off: verbose 0)."""
    from ray import tune

    total = population * epochs

    class Progress(tune.Callback):
        def setup(self, **info) -> None:
            self.start, self.first, self.shown = time.monotonic(), None, None

        def on_trial_result(self, iteration, trials, trial, result, **info) -> None:
            # Ray updates a trial's last_result after its callbacks; a restored run's trials keep theirs.
            latest = [result if t is trial else t.last_result for t in trials]
            done = sum(r.get("epochs_done", 0) for r in latest)
            self.first = done - 1 if self.first is None else self.first
            if done // population == self.shown and done < total:
                return
            self.shown = done // population
            best = min(r["objective"] for r in latest if "objective" in r)
            eta = (time.monotonic() - self.start) / (done - self.first) * (total - done)
            print(f"{name}: {done}/{total} member-epochs, best now {best:.4g}, ETA {clock(eta)}", file=sys.stderr,
                  flush=True)

    return Progress()


def _prepare(target: StorageTarget, name: str, plan: StudyPlan, settings: PbtSettings) -> optuna.Study:
    """The PBT study, created once with its plan and settings; a rerun may change only how it runs
    (concurrent, threads)."""
    searched = {k: v for k, v in dataclasses.asdict(settings).items() if k not in ("concurrent", "threads")}
    storage = target.open()
    with target.lock().held():
        if name not in optuna.get_all_study_names(storage):
            study = optuna.create_study(study_name=name, storage=storage, direction="minimize")
            study.set_user_attr(PLAN_ATTR, plan.to_attr())
            study.set_user_attr(SETTINGS_ATTR, searched)
        study = load_study(storage, name)
        differences = StudyPlan.from_study(study).differences(plan)
        if study.user_attrs.get(SETTINGS_ATTR) != searched:
            differences.append(f"PBT settings: stored {study.user_attrs.get(SETTINGS_ATTR)}, now {searched}")
        if differences:
            raise ValueError(f"study {name} was created with other settings ({'; '.join(differences)}); "
                             f"restore them or use another --db")
        target.record_artifacts(study)
    return study


def _member(params: dict, plan: StudyPlan, settings: PbtSettings, cache: PretrainCache) -> None:
    """One member in a Ray worker: from the checkpoint Ray hands it (its own after a pause, a better
    member's after exploit) or from the start, with its current counts, reporting after every epoch; `cache`
    holds the one VAE the plan's vae_seed pretrains."""
    from ray import tune

    resume: TrainerState | None = None
    given = tune.get_checkpoint()
    if given is not None:
        with given.as_directory() as folder:
            resume = load(Path(folder) / STATE)
    # A lineage keeps the seed of its first member: the seed only seeds the start; the state has the streams.
    seed = resume.config["seed"] if resume is not None else plan.seed + params["member"]
    config = make_config(plan.profile, env=plan.env, mode="fixed", seed=seed, epochs=plan.epochs,
                         threads=settings.threads, vae_seed=plan.vae_seed,
                         **scaled_counts(Counts(params["N_e"], params["N_b"], params["N_theta"]), plan.profile))
    # Ray's working folder of this trial (the process's cwd): the trainer rewrites its state there every
    # epoch, so it must not be the trial folder, which Ray copies to its storage now and then.
    work = Path.cwd()
    distances = [stats.image_distance for stats in epochs_of(resume)] if resume is not None else []

    def report(stats) -> None:
        distances.append(stats.image_distance)
        metrics = {"objective": objective(distances, plan.objective_epochs), "epochs_done": stats.epoch + 1}
        if (stats.epoch + 1) % settings.interval and stats.epoch + 1 < plan.epochs:
            tune.report(metrics)  # Ray needs a checkpoint only where it may pause or exploit
            return
        with tempfile.TemporaryDirectory(dir=work) as folder:
            shutil.copy2(work / STATE, Path(folder) / STATE)
            tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(folder))

    train(config, report, cache, checkpoint=work / STATE, resume=resume)


def _record(study: optuna.Study, target: StorageTarget, plan: StudyPlan, state: TrainerState, params: dict,
            member: int) -> None:
    """A member's final lineage as a COMPLETE trial, recorded as a TPE trial's run is."""
    counts = {key: int(params[key]) for key in PARAMS}
    seed = state.config["seed"]
    study.enqueue_trial(counts, user_attrs={"method": PBT_METHOD, "mode": "fixed", "seed": seed})
    trial = study.ask()
    for key, (low, high) in zip(PARAMS, (plan.n_e, plan.n_b, plan.n_theta)):
        trial.suggest_int(key, low, high, log=True)
    trial.set_user_attr("config", state.config)
    trial.set_user_attr("elbo_convention", state.config["elbo_convention"])
    trial.set_user_attr("member", member)
    trial.set_user_attr("cpu", cpu_name())  # Ray's members ran on this machine
    # its lineage's curves in TensorBoard beside the TPE trials' (no video: a checkpoint keeps no frames)
    recorder = Recorder(trial, intermediate=True, tensorboard=target.trial_tensorboard(study.study_name, trial.number))
    epochs = epochs_of(state)
    for stats in epochs:
        recorder(stats)
    # The lineage's epochs' wall times stand for both: its members' processes came and went, and Ray
    # measures no CPU time per trial (pretraining is not counted; single-threaded members).
    seconds = math.fsum(stats.wall_s for stats in epochs)
    recorder.save(target.artifact_store(), wall_s=seconds, cpu_s=seconds)
    study.tell(trial, objective([stats.image_distance for stats in epochs], plan.objective_epochs))
