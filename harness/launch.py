"""The parent of the workers: starts them, relays their lines, shows one live line per study, stops
them on Ctrl-C; and the dashboard.

Workers run in their own session, so a Ctrl-C reaches the parent only; it passes one SIGINT to each
worker, whose running trial is then failed and requeued, and a rerun resumes from there.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from datetime import datetime

import optuna
from tqdm import tqdm

from harness import devices as worker_devices
from harness.plan import StudyPlan, Tally
from harness.storage import StorageTarget, load_study
from rig.config import describe, make_config

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
"""read by OpenMP, MKL and OpenBLAS when torch loads, so they are set before the worker starts"""
POLL_S = 2.0
"""how often the progress lines are refreshed from the storage"""
STOP_WAIT_S = 60.0
"""how long a worker gets to requeue its trial after Ctrl-C before it is killed"""


def default_threads(workers: int) -> int:
    """Threads per worker so that workers x threads <= cores (at least 1): oversubscribed cores made a
    RIG-like epoch 13x slower here (4 workers x 2 threads on 2 cores)."""
    return max(1, len(os.sched_getaffinity(0)) // workers)


def run_workers(target: StorageTarget, names: list[str], workers: int, threads: int,
                devices: list[worker_devices.WorkerDevice] | None = None) -> int:
    """Runs `workers` worker processes on the studies until all are done, worker i on devices[i] (default:
    the CPU); the exit code: 0 when every study reached its budget, 1 when not, 130 after Ctrl-C."""
    devices = devices or worker_devices.assign("cpu", workers, [])
    storage = target.open()
    studies = {name: load_study(storage, name) for name in names}
    plans = {name: StudyPlan.from_study(study) for name, study in studies.items()}
    if all(_tally(studies[name]).finished(plan) for name, plan in plans.items()):
        _summary(studies, plans)
        return 0
    command = [sys.executable, "-m", "harness.worker", "--storage", target.url, "--artifacts", str(target.artifacts),
               "--threads", str(threads)] + [arg for name in names for arg in ("--study", name)]
    env = {**os.environ, **{var: str(threads) for var in THREAD_VARS}}
    for profile in sorted({plan.profile for plan in plans.values()}):
        print(describe(make_config(profile)), file=sys.stderr)
    print(f"{workers} workers x {threads} thread(s) {worker_devices.describe(devices)} on {target.shown}",
          file=sys.stderr)
    started = datetime.now()
    procs = [subprocess.Popen(command + ["--device", d.device], env={**env, **d.environ}, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, start_new_session=True) for d in devices]
    relays = [threading.Thread(target=_relay, args=(i, proc), daemon=True) for i, proc in enumerate(procs)]
    for relay in relays:
        relay.start()
    progress = _Progress(studies, plans, workers)
    try:
        while any(proc.poll() is None for proc in procs):
            progress.update()
            time.sleep(POLL_S)
    except KeyboardInterrupt:
        _stop(procs)
        progress.update()
        progress.close()
        print("interrupted: running trials were requeued; rerun the same command to resume", file=sys.stderr)
        return 130
    for relay in relays:
        relay.join()
    progress.update()
    progress.close()
    for i, proc in enumerate(procs):
        if proc.returncode:
            how = f"was killed by {signal.Signals(-proc.returncode).name}" if proc.returncode < 0 \
                else f"exited with code {proc.returncode}"
            print(f"worker {i} (pid {proc.pid}) {how}", file=sys.stderr)
    finished = _summary(studies, plans)
    _report_time(studies, started, workers)
    return 0 if finished else 1


def _relay(index: int, proc: subprocess.Popen) -> None:
    for line in proc.stdout:
        tqdm.write(f"[worker {index} pid {proc.pid}] {line.rstrip()}", file=sys.stderr)


def _stop(procs: list[subprocess.Popen]) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + STOP_WAIT_S
    for proc in procs:
        try:
            proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _tally(study: optuna.Study) -> Tally:
    return Tally.of(study.get_trials(deepcopy=False))


class _Progress:
    """One line per study: trials done / budget, running, failed, best value, ETA."""

    def __init__(self, studies: dict[str, optuna.Study], plans: dict[str, StudyPlan], workers: int):
        self.studies, self.plans, self.workers = studies, plans, workers
        self.bars = {name: tqdm(total=plan.budget, desc=name, position=i, unit="trial", dynamic_ncols=True,
                                bar_format="{desc}: {n}/{total} {bar:20} {postfix}", file=sys.stderr)
                     for i, (name, plan) in enumerate(plans.items())}

    def update(self) -> None:
        for name, bar in self.bars.items():
            trials = self.studies[name].get_trials(deepcopy=False)
            tally, plan = Tally.of(trials), self.plans[name]
            durations = [(t.datetime_complete - t.datetime_start).total_seconds() for t in trials
                         if t.datetime_complete and t.datetime_start and t.state.is_finished()]
            remaining = max(0, plan.budget - tally.done(plan))
            # Remaining trials over the workers, each as long as the mean finished trial so far.
            eta = "?" if not durations else _clock(sum(durations) / len(durations) * remaining / self.workers)
            best = "-" if tally.best is None else f"{tally.best:.3f}"
            postfix = f"running {tally.running}, failed {tally.failed}, best {best}, ETA {eta}"
            if (bar.n, bar.postfix) != (tally.done(plan), postfix):  # a log file gets a line per change only
                bar.n = tally.done(plan)
                bar.set_postfix_str(postfix, refresh=False)
                bar.refresh()

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()


def _clock(seconds: float) -> str:
    seconds = int(seconds)
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def _summary(studies: dict[str, optuna.Study], plans: dict[str, StudyPlan]) -> bool:
    """A line per study; whether every study is finished with its budget met."""
    met = True
    for name, plan in plans.items():
        study = studies[name]
        tally = _tally(study)
        line = f"{name}: {tally.done(plan)}/{plan.budget} done, {tally.failed} failed"
        if tally.best is not None:
            line += f", best {tally.best:.4f} (trial {study.best_trial.number}, {study.best_trial.params})"
        met = met and tally.finished(plan) and tally.done(plan) >= plan.budget
        print(line, file=sys.stderr)
    return met


def _report_time(studies: dict[str, optuna.Study], started: datetime, workers: int) -> None:
    """How much of the workers' time went into trials, and the harness's own share of a trial's time
    (storage writes, heartbeats, artifacts: the trial's span in the storage minus its training)."""
    wall = (datetime.now() - started).total_seconds()
    spans, overheads = [], []
    for study in studies.values():
        for t in study.get_trials(deepcopy=False):
            if t.state.is_finished() and t.datetime_start and t.datetime_start >= started and t.datetime_complete:
                span = (t.datetime_complete - t.datetime_start).total_seconds()
                spans.append(span)
                if "cost" in t.user_attrs:
                    overheads.append(span - t.user_attrs["cost"]["wall_s"])
    if overheads:
        print(f"took {_clock(wall)}; workers spent {sum(spans) / (workers * wall):.0%} of their time in trials; "
              f"harness overhead {sum(overheads) / sum(spans):.2%} of trial time "
              f"({sum(overheads) / len(overheads):.2f} s per trial)", file=sys.stderr)


def serve_dashboard(target: StorageTarget, port: int) -> None:
    """optuna-dashboard on the storage, bound to 127.0.0.1; replaces this process."""
    executable = shutil.which("optuna-dashboard", path=os.path.dirname(sys.executable)) or \
        shutil.which("optuna-dashboard")
    if executable is None:
        raise ValueError("optuna-dashboard is not installed (pip install optuna-dashboard)")
    target.artifacts.mkdir(parents=True, exist_ok=True)
    os.execv(executable, [executable, target.url, "--host", "127.0.0.1", "--port", str(port),
                          "--artifact-dir", str(target.artifacts)])
