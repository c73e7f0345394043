"""A worker process: claims trials of its studies one at a time until every one of them is done.

Started by `rig-autotune study|confirm|worker` as `python -m harness.worker`, one process per worker,
with the thread limits already in its environment (OpenMP and BLAS read them when torch loads).

Budget: a worker starts a trial only under the storage's claim lock, and only while COMPLETE + RUNNING
< budget (TPE) or while a planned run is WAITING (confirm). A worker that dies (kill -9) leaves a RUNNING
trial whose heartbeat stops; after the grace period any worker fails it and Optuna's retry callback
requeues it (same parameters and seed) as WAITING, which the next claim takes first. So the study ends
with exactly its budget of COMPLETE trials, and rerunning the same command adds none.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
import warnings
from dataclasses import dataclass

import optuna
from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback
from optuna.trial import TrialState

from harness.objective import run_trial
from harness.plan import StudyPlan, Tally
from harness.storage import MAX_RETRIES, ClaimLock, StorageTarget, load_study, resolve

POLL_S = 2.0
"""how often a worker with nothing to claim looks again (for a dead worker's trial, or for the end)"""
_SIGNALS = {signal.SIGINT, signal.SIGTERM}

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
    # constant_liar: a worker's sampler treats the others' running trials as bad, so that parallel
    # workers do not all try the same point.
    sampler = optuna.samplers.TPESampler(seed=plan.seed + index, constant_liar=True)
    print(f"joined {name} with sampler seed {plan.seed + index}", flush=True)
    return _Joined(name=name, plan=plan, storage=storage, study=load_study(storage, name, sampler),
                   study_id=storage.get_study_id_from_name(name))


_WAIT, _DONE = "wait", "done"


def _claim(joined: list[_Joined]) -> tuple[_Joined, optuna.Trial] | str:
    """Under the claim lock: a started trial; else _WAIT while some study may still get work, else _DONE."""
    pending = False
    for j in joined:
        optuna.storages.fail_stale_trials(j.study)  # a dead worker's trial: FAIL, and requeued as WAITING
        tally = Tally.of(j.study.get_trials(deepcopy=False))
        if tally.has_room(j.plan):
            trial = j.study.ask()  # takes a WAITING trial first
            j.storage.record_heartbeat(_trial_id(j, trial))  # a trial without a heartbeat never goes stale
            return j, trial
        pending = pending or not tally.finished(j.plan)
    return _WAIT if pending else _DONE


def _trial_id(j: _Joined, trial: optuna.Trial) -> int:
    return j.storage.get_trial_id_from_study_id_trial_number(j.study_id, trial.number)


class _Heartbeat:
    """Records the trial's heartbeat every interval while the trial runs."""

    def __init__(self, storage: RDBStorage, trial_id: int, interval_s: int):
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, args=(storage, trial_id, interval_s), daemon=True)

    def _beat(self, storage: RDBStorage, trial_id: int, interval_s: int) -> None:
        while not self._stop.wait(interval_s):
            storage.record_heartbeat(trial_id)

    def __enter__(self):
        self._thread.start()

    def __exit__(self, *_):
        self._stop.set()
        self._thread.join()


def _run(j: _Joined, trial: optuna.Trial, target: StorageTarget, threads: int, device: str) -> None:
    """Runs the claimed trial and tells its state; after an interrupt, requeues it and re-raises."""
    trial_id = _trial_id(j, trial)
    start = time.perf_counter()
    value, state, interrupted = None, TrialState.COMPLETE, False
    with _Heartbeat(j.storage, trial_id, j.plan.heartbeat_s):
        try:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)  # a pending interrupt lands in this try
            value = run_trial(trial, j.plan, target.artifact_store(), threads, device)
            line = f"{trial.params}: {value:.4f} in {time.perf_counter() - start:.1f} s"
        except optuna.TrialPruned as pruned:
            state, line = TrialState.PRUNED, str(pruned)
        except KeyboardInterrupt:
            state, line, interrupted = TrialState.FAIL, "interrupted; requeued", True
        except Exception as error:  # the objective recorded it; the worker goes on with the next trial
            state, line = TrialState.FAIL, f"failed: {type(error).__name__}: {error}"
        finally:
            signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)  # the tell below is not interrupted
    try:
        j.study.tell(trial, value, state=state)
        if interrupted:
            RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRIES)(j.study, j.storage.get_trial(trial_id))
    except optuna.exceptions.UpdateFinishedTrialError:
        line = "was failed meanwhile by another worker (its heartbeat came late); its retry runs it again"
    print(f"{j.name} trial {trial.number} {line}", flush=True)
    if interrupted:
        raise KeyboardInterrupt


def work(target: StorageTarget, names: list[str], threads: int, device: str = "cpu") -> None:
    lock = target.lock()
    joined = [join(target, lock, name) for name in names]
    while True:
        # Blocked while claiming: an interrupt between ask() and the heartbeat would leave a trial
        # that is RUNNING for ever; it arrives once unblocked, inside _run's handler.
        signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
        with lock.held():
            claim = _claim(joined)
        if isinstance(claim, tuple):
            _run(*claim, target, threads, device)
            continue
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)
        if claim == _DONE:
            return
        time.sleep(POLL_S)


def _raise_interrupt(*_):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m harness.worker", description=__doc__.splitlines()[0])
    parser.add_argument("--storage", required=True, help="SQLAlchemy URL")
    parser.add_argument("--artifacts", required=True, help="artifact folder")
    parser.add_argument("--threads", type=int, required=True, help="torch threads")
    parser.add_argument("--device", default="cpu", help="torch device: cpu or cuda:N")
    parser.add_argument("--study", action="append", required=True, help="study name (repeatable)")
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        target = resolve(None, None, args.storage, args.artifacts, must_exist=True)
        work(target, args.study, args.threads, args.device)
    except KeyboardInterrupt:
        sys.exit(130)
    except ValueError as error:
        print(f"worker: error: {error}", flush=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
