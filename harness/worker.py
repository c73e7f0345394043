"""A worker process: claims trials of its studies one at a time until every one of them is done.

Started by `rig-autotune study|confirm|sensitivity|worker` as `python -m harness.worker`, one process per worker,
with the thread limits and the storage URL in its environment: OpenMP and BLAS read the limits when torch loads,
and a command line would show the URL's password to every user. A trial is claimed only under the storage's claim
lock, within the plan's budget (harness.plan.Tally), so that a study ends with exactly its budget however its
workers die; a trial that runs all its epochs saves its networks, and the study keeps its best trials' (unless
--keep-all-weights). What happens when a worker dies, how a retried trial resumes from its checkpoint, and where
the weights go: docs/faults.md.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
import warnings
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path

import optuna
from optuna.exceptions import UpdateFinishedTrialError
from optuna.storages import RDBStorage, RetryFailedTrialCallback
from optuna.trial import TrialState

from harness.args import STORAGE_VAR
from harness.launch import shown_params
from harness.objective import run_trial
from harness.plan import StudyPlan, Tally
from harness.storage import ClaimLock, Keep, StorageTarget, load_study, resolve, trials_with_heartbeat
from rig.checkpoint import CheckpointError, TrainerState, delete, load

POLL_S = 2.0
"""how often a worker with nothing to claim looks again (for a dead worker's trial, or for the end)"""
PARENT_POLL_S = 1.0
"""how often a worker checks that its parent still lives"""
_SIGNALS = {signal.SIGINT, signal.SIGTERM}
_stopping = threading.Event()
"""set by the first stop signal: whatever the trial raises after it is the stop's, not the trial's"""
_DRAIN = signal.SIGUSR1
_draining = threading.Event()
"""set by _DRAIN: the worker takes no new trial"""
_INTERRUPTED = (TrialState.FAIL, "interrupted; requeued", True)
"""(state, line, interrupted) of a trial that a stop signal cut short: FAIL, then requeued"""
_MEANWHILE = "was failed meanwhile by another worker (its heartbeat came late); its retry runs it again"

# ask/tell rather than optimize, so that the claim lock covers ask(); _Heartbeat does optimize's part.
warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used with Study.optimize")


@dataclass(frozen=True)
class _Joined:
    """A study as one worker sees it."""

    name: str
    """study name"""
    plan: StudyPlan
    """the plan stored with the study"""
    storage: RDBStorage
    """a storage with this plan's heartbeat"""
    study: optuna.Study
    """the study with this worker's sampler"""
    study_id: int
    """the storage's id of the study"""


def join(target: StorageTarget, lock: ClaimLock, name: str) -> _Joined:
    plan = StudyPlan.from_study(load_study(target.open(), name))
    storage = target.open(plan.heartbeat_s, plan.grace_period_s)
    study = load_study(storage, name)
    with lock.held():  # the j-th worker ever to join gets sampler seed seed + j, on any machine
        index = study.user_attrs.get("workers_joined", 0)
        study.set_user_attr("workers_joined", index + 1)
    sampler = _sampler(plan.seed + index)
    print(f"joined {name} with sampler seed {plan.seed + index}", flush=True)
    return _Joined(name=name, plan=plan, storage=storage,
                   study=load_study(storage, name, sampler, plan.optuna_pruner()),
                   study_id=storage.get_study_id_from_name(name))


def _sampler(seed: int) -> optuna.samplers.TPESampler:
    """TPE for single- and multi-objective studies alike (MOTPE with several directions; why not NSGA-II:
    docs/beyond-the-paper.md). constant_liar: parallel workers do not all try the same point."""
    return optuna.samplers.TPESampler(seed=seed, constant_liar=True)


_WAIT, _DONE = "wait", "done"


def _claim(joined: list[_Joined]) -> tuple[_Joined, optuna.Trial] | str:
    """Under the claim lock: a started trial; else _WAIT while some study may still get work, else _DONE."""
    pending = False
    for j in joined:
        optuna.storages.fail_stale_trials(j.study)  # a dead worker's trial: FAIL, and requeued as WAITING
        _fail_silent(j)
        plan = StudyPlan.from_study(j.study)  # read at every claim: a rerun's --trials may have changed the budget
        tally = Tally.of(j.study.get_trials(deepcopy=False))
        if tally.has_room(plan):
            trial = j.study.ask()  # takes a WAITING trial first
            j.storage.record_heartbeat(_trial_id(j, trial))  # a trial without a heartbeat never goes stale
            return j, trial
        pending = pending or not tally.finished(plan)
    return _WAIT if pending else _DONE


def _fail_silent(j: _Joined) -> None:
    """Fails and requeues the RUNNING trials older than the grace that have no heartbeat: their worker
    died between ask() and the first heartbeat (both under the claim lock, so no live worker is there)."""
    cutoff = datetime.now() - timedelta(seconds=j.plan.grace_period_s)
    old = [t for t in j.study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)) if t.datetime_start < cutoff]
    ids = [_trial_id(j, t) for t in old]
    beating = trials_with_heartbeat(j.storage, ids)
    for trial_id in ids:
        if trial_id not in beating:
            _fail_and_retry(j, trial_id)


def _fail_and_retry(j: _Joined, trial_id: int) -> None:
    """FAIL, and requeued as WAITING by the storage's retry callback (as Optuna does for a stale heartbeat)."""
    try:
        j.storage.set_trial_state_values(trial_id, TrialState.FAIL)
    except UpdateFinishedTrialError:  # another worker got there first
        return
    _retry(j, trial_id)


def _trial_id(j: _Joined, trial: optuna.Trial | optuna.trial.FrozenTrial) -> int:
    return j.storage.get_trial_id_from_study_id_trial_number(j.study_id, trial.number)


class _Heartbeat:
    """Records the trial's heartbeat every interval while the trial runs."""

    def __init__(self, storage: RDBStorage, trial_id: int, interval_s: int):
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, args=(storage, trial_id, interval_s), daemon=True)

    def _beat(self, storage: RDBStorage, trial_id: int, interval_s: int) -> None:
        while not self._stop.wait(interval_s):
            try:
                storage.record_heartbeat(trial_id)
            except Exception as error:  # one lost beat; a storage down for longer than the grace fails the trial
                _say(f"heartbeat of trial id {trial_id} failed: {type(error).__name__}: {error}")

    def __enter__(self):
        self._thread.start()

    def __exit__(self, *_):
        self._stop.set()
        self._thread.join()


def _run(j: _Joined, trial: optuna.Trial, target: StorageTarget, threads: int, device: str, keep: Keep) -> None:
    """Runs the claimed trial and tells its state; after an interrupt, requeues it and re-raises. The
    trial resumes from its earlier attempt's checkpoint, if any; the checkpoint is deleted once the trial
    has ended for good (COMPLETE, PRUNED, or FAIL by an exception), unless `keep.checkpoints`; then, unless
    `keep.all_weights`, only the study's best trials keep their weights."""
    trial_id = _trial_id(j, trial)
    checkpoint = _checkpoint_path(j, target, trial_id)
    start = time.perf_counter()
    values, state, error, interrupted = None, TrialState.COMPLETE, None, False
    with _Heartbeat(j.storage, trial_id, j.plan.heartbeat_s):
        try:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)  # a pending interrupt lands in this try
            resume = _resume_state(j, trial, checkpoint)
            values = run_trial(trial, j.plan, target.artifact_store(), threads, device, target.pretrain_cache(),
                               checkpoint, resume, target.trial_weights(j.name, trial.number),
                               target.trial_tensorboard(j.name, trial.number))
            if not all(map(math.isfinite, values)):
                raise ValueError(f"the objective is {values}")
            line = (f"{shown_params(trial.params)}: {', '.join(f'{v:.4g}' for v in values)} "
                    f"in {time.perf_counter() - start:.1f} s")
        except optuna.TrialPruned as pruned:
            state, line = TrialState.PRUNED, str(pruned)
        except KeyboardInterrupt:
            state, line, interrupted = _INTERRUPTED
        except UpdateFinishedTrialError:  # it reported to a trial that another worker failed meanwhile
            state, line = None, _MEANWHILE
        except Exception as raised:  # training, the artifact folder or the storage: the worker goes on
            if _stopping.is_set():  # raised as a stop unwound (a storage call cut short): the stop's doing
                state, line, interrupted = _INTERRUPTED
            else:
                values, state, error = None, TrialState.FAIL, f"{type(raised).__name__}: {raised}"
                line = f"failed: {error}"
        finally:
            signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)  # the tell below is not interrupted
    try:
        if state is not None:
            if error is not None:  # the stop rule counts trials with an error, whatever raised it
                trial.set_user_attr("error", error)
            if j.study.tell(trial, values, state=state, skip_if_finished=True).state != state:
                line = _MEANWHILE
            elif interrupted:
                _requeue(j, trial_id)
    except UpdateFinishedTrialError:  # failed by another worker between our read and our write
        line = _MEANWHILE
    if line != _MEANWHILE and not interrupted and not keep.checkpoints:  # no attempt of this trial will follow
        delete(checkpoint)
    if not keep.all_weights and not interrupted:
        _keep_best_weights(j, target)
    _say(f"{j.name} trial {trial.number} {line}")
    if interrupted:
        raise KeyboardInterrupt


def _keep_best_weights(j: _Joined, target: StorageTarget) -> None:
    """Removes the weights of the study's ended trials that no other COMPLETE trial is worse than in every value:
    the best (ties too), or a multi-objective study's Pareto front, stay. From one read of the trials, after this
    worker's tell: a trial still running there (its file saved before its tell) is its own worker's to judge, so
    two workers that tell at once never remove the better one's."""
    trials = j.study.get_trials(deepcopy=False)
    signs = [1 if d == optuna.study.StudyDirection.MINIMIZE else -1 for d in j.study.directions]
    done = [(t.number, [s * v for s, v in zip(signs, t.values)]) for t in trials if t.state == TrialState.COMPLETE]
    best = {n for n, v in done if not any(w != v and all(a <= b for a, b in zip(w, v)) for _, w in done)}
    for t in trials:
        if t.state.is_finished() and t.number not in best:
            target.trial_weights(j.name, t.number).unlink(missing_ok=True)


def _checkpoint_path(j: _Joined, target: StorageTarget, trial_id: int) -> Path:
    """The checkpoint of a trial and of its retries: named by the number of the trial first tried."""
    frozen = j.storage.get_trial(trial_id)
    first = RetryFailedTrialCallback.retried_trial_number(frozen)
    return target.checkpoints / j.name / f"trial-{frozen.number if first is None else first}.pt"


def _resume_state(j: _Joined, trial: optuna.Trial, checkpoint: Path) -> TrainerState | None:
    """The state the trial's earlier attempt saved; None if there is none, or (said in one line, and the
    file removed) if it cannot be read."""
    if not checkpoint.exists():
        return None
    try:
        return load(checkpoint)
    except CheckpointError as error:
        _say(f"{j.name} trial {trial.number}: {error}; it starts from the beginning")
        delete(checkpoint)
        return None


def _retry(j: _Joined, trial_id: int) -> None:
    """A dead worker's trial, WAITING again; counted among its retries (storage.MAX_RETRIES)."""
    j.storage.get_heartbeat_stale_trial_callback()(j.study, j.storage.get_trial(trial_id))


def _requeue(j: _Joined, trial_id: int) -> None:
    """An interrupted trial, WAITING again as _retry makes it, but not counted among its retries: a stop
    is not the trial's fault, and a long trial stopped and resumed more than MAX_RETRIES times (a study
    run in parts, over sessions) must not be given up."""
    frozen = j.storage.get_trial(trial_id)
    j.study.add_trial(optuna.create_trial(state=TrialState.WAITING, params=frozen.params,
                                          distributions=frozen.distributions, user_attrs=frozen.user_attrs,
                                          system_attrs={"failed_trial": frozen.number, **frozen.system_attrs}))


def work(target: StorageTarget, names: list[str], threads: int, device: str = "cpu", keep: Keep = Keep()) -> None:
    lock = target.lock()
    joined = [join(target, lock, name) for name in names]
    while True:
        target.check_artifacts()  # before a claim: a trial it could not save would train for nothing
        # Blocked while claiming: an interrupt between ask() and the heartbeat would leave a trial
        # that is RUNNING for ever; it arrives once unblocked, inside _run's handler.
        signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
        with lock.held():
            # A worker told to stop takes no new trial: it would be failed and requeued at once. One drained exits.
            claim = _WAIT if _SIGNALS & signal.sigpending() else _DONE if _draining.is_set() else _claim(joined)
        if isinstance(claim, tuple):
            _run(*claim, target, threads, device, keep)
            continue
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)
        if claim == _DONE:
            return
        time.sleep(POLL_S)


def _say(line: str) -> None:
    try:
        print(line, flush=True)
    except OSError:  # the parent that relayed the lines is gone; the storage holds what matters
        pass


def _watch_parent(parent: int) -> None:
    """Interrupts the main thread once the parent is gone (a parent killed by kill -9 runs no handler)."""
    main_thread = threading.main_thread().ident
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    signal.pthread_kill(main_thread, signal.SIGTERM)  # directed at the main thread: it waits while signals are blocked


def _raise_interrupt(*_):
    _stopping.set()
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m harness.worker", description=__doc__.splitlines()[0])
    parser.add_argument("--artifacts", required=True, help="artifact folder")
    parser.add_argument("--threads", type=int, required=True, help="torch threads")
    parser.add_argument("--device", default="cpu", help="torch device: cpu or cuda:N")
    parser.add_argument("--study", action="append", required=True, help="study name (repeatable)")
    parser.add_argument("--keep-checkpoints", action="store_true", help="keep a trial's checkpoint when it ends")
    parser.add_argument("--keep-all-weights", action="store_true", help="keep every trial's weights, not the best's")
    parser.add_argument("--parent", type=int, help="stop when the process with this pid is no longer the parent")
    args = parser.parse_args(argv)
    # SIGINT too, explicitly: a parent started by `cmd &` in a script ignores SIGINT, its workers inherit
    # that, and Python then installs no KeyboardInterrupt; the parent stops its workers with a SIGINT.
    for stop in _SIGNALS:
        signal.signal(stop, _raise_interrupt)
    signal.signal(_DRAIN, lambda *_: _draining.set())
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {_DRAIN})  # the parent starts workers with it blocked
    if args.parent is not None:
        # Started with the signals blocked, which it inherits: the kernel hands a signal that the main
        # thread blocks to a thread that does not, and Python would then run the handler at once.
        signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
        threading.Thread(target=_watch_parent, args=(args.parent,), daemon=True).start()
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)
    try:
        if not os.environ.get(STORAGE_VAR):
            raise ValueError(f"the storage URL must be in the environment variable {STORAGE_VAR}")
        target = resolve(None, None, os.environ[STORAGE_VAR], args.artifacts, must_exist=True)
        work(target, args.study, args.threads, args.device, Keep(args.keep_checkpoints, args.keep_all_weights))
    except KeyboardInterrupt:
        sys.exit(130)
    except ValueError as error:
        _say(f"worker: error: {error}")
        sys.exit(2)


if __name__ == "__main__":
    main()
