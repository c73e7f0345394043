"""The parent of the workers: starts them (again, after a crash), relays their lines, shows one live
line per study, stops them on Ctrl-C, SIGTERM or SIGHUP; and the dashboard.

Workers run in their own session, so a Ctrl-C reaches the parent only; it passes one SIGINT to each
worker, whose running trial is then failed and requeued, and a rerun resumes from there. A parent that
dies without a word (kill -9) leaves workers that notice it within a second and stop the same way. SIGUSR1
drains instead: each worker finishes its running trial and takes no new one, so that a run given a fixed
window (a batch job's time limit) ends with nothing half done.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from datetime import datetime
from typing import Callable, Iterator

import optuna
from tqdm import tqdm

from harness import devices as worker_devices
from harness.args import STORAGE_VAR
from harness.plan import StudyPlan, Tally
from harness.storage import Keep, StorageTarget, load_study
from rig.config import describe, make_config

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
"""read by OpenMP, MKL and OpenBLAS when torch loads, so they are set before the worker starts"""
POLL_S = 2.0
"""how often the progress lines are refreshed from the storage"""
STOP_WAIT_S = 60.0
"""how long a worker gets to requeue its trial after Ctrl-C before it is killed"""
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""what stops a study: Ctrl-C, `timeout` or systemd, a closed terminal"""
DRAIN_SIGNAL = signal.SIGUSR1
"""what drains a study: the running trials finish, no new one starts (Slurm: `sbatch --signal=USR1@SECONDS`)"""
RESPAWNS = 3
"""how often a crashed worker is started again (a worker that crashes at once must not loop for ever)"""


def default_threads(workers: int) -> int:
    """Threads per worker so that workers x threads <= cores (at least 1): oversubscribed cores made a
    RIG-like epoch 13x slower here (4 workers x 2 threads on 2 cores)."""
    return max(1, len(os.sched_getaffinity(0)) // workers)


def run_workers(target: StorageTarget, names: list[str], workers: int, threads: int,
                devices: list[worker_devices.WorkerDevice] | None = None, keep: Keep = Keep()) -> int:
    """Runs `workers` worker processes (fewer where fewer trials are left) on the studies until all are
    done, worker i on devices[i] (default: the CPU); the exit code: 0 when every study reached its budget, 1
    when not, 128 + the signal after Ctrl-C (130), SIGTERM or SIGHUP, and after a drain (SIGUSR1) that left
    trials to do."""
    devices = devices or worker_devices.assign("cpu", workers, [])
    storage = target.open()
    studies = {name: load_study(storage, name) for name in names}
    plans = {name: StudyPlan.from_study(study) for name, study in studies.items()}
    tallies = {name: _tally(study) for name, study in studies.items()}
    if all(tallies[name].finished(plan) for name, plan in plans.items()):
        return 0 if _summary(studies, plans) else 1
    # No more workers than trials left (a rerun that resumes, a confirmation gaining one run): each would import
    # torch and exit with nothing to do.
    devices = devices[:max(1, sum(tallies[name].left(plan) for name, plan in plans.items()))]
    workers = len(devices)
    for profile in sorted({plan.profile for plan in plans.values()}):
        print(describe(make_config(profile)), file=sys.stderr)
    print(f"{workers} worker{'s' if workers > 1 else ''} x {threads} thread(s) {worker_devices.describe(devices)} "
          f"on {target.shown}", file=sys.stderr)
    started = datetime.now()
    progress = _Progress(studies, plans, workers)
    with _stop_signals() as received, drain_signal() as drained:
        pool = _Pool(target, names, threads, devices, keep)
        try:
            while not received and pool.poll(lambda: all(_tally(studies[n]).finished(p) for n, p in plans.items())):
                if drained and not pool.draining:
                    tqdm.write(f"draining on {DRAIN_SIGNAL.name}: the running trials finish, no new one starts",
                               file=sys.stderr)
                    pool.drain()
                progress.update()
                # woken by a drain too: the workers hear of it within 0.1 s, not after the rest of the poll
                _sleep_until(lambda: bool(received) or bool(drained) and not pool.draining, POLL_S)
        finally:
            pool.stop()  # after a stop signal, and after an exception of the progress lines: no worker is left
    if received:
        progress.update()
        progress.close()
        print(f"interrupted by {received[0].name}: running trials were requeued; rerun the same command to "
              "resume", file=sys.stderr)
        return 128 + received[0]
    pool.join_relays()
    progress.update()
    progress.close()
    finished = _summary(studies, plans)
    _report_time(studies, started, workers)
    if finished:
        return 0
    if pool.draining:
        print(f"drained by {DRAIN_SIGNAL.name}: rerun the same command to go on", file=sys.stderr)
        return 128 + DRAIN_SIGNAL
    return 1


@contextmanager
def _stop_signals() -> Iterator[list[signal.Signals]]:
    """The first stop signal that arrives inside, recorded rather than raised: an exception raised wherever the
    signal lands (inside a storage read, say) became that code's own error, and the parent exited 1, not 128 + the
    signal. The ones after it are ignored, so that they cannot interrupt the stopping."""
    received: list[signal.Signals] = []

    def stop(signum, _frame):
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
        received.append(signal.Signals(signum))

    previous = {sig: signal.signal(sig, stop) for sig in STOP_SIGNALS}
    try:
        yield received
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextmanager
def drain_signal() -> Iterator[list[signal.Signals]]:
    """DRAIN_SIGNAL, recorded when it arrives inside (its default action would end the process). Unblocked here:
    `make reproduce` starts its steps with it blocked, as run_workers starts its workers."""
    received: list[signal.Signals] = []
    previous = signal.signal(DRAIN_SIGNAL, lambda signum, _frame: received.append(signal.Signals(signum)))
    mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, {DRAIN_SIGNAL})
    try:
        yield received
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        signal.signal(DRAIN_SIGNAL, previous)


def _sleep_until(woken: Callable[[], bool], seconds: float, step: float = 0.1) -> None:
    """time.sleep(seconds), cut short once `woken()`, e.g. when a signal was recorded (a handler that returns does
    not end a sleep)."""
    deadline = time.monotonic() + seconds
    while not woken() and time.monotonic() < deadline:
        time.sleep(min(step, max(0.0, deadline - time.monotonic())))


class _Pool:
    """The worker processes, in their own session (a Ctrl-C reaches the parent only). A worker that
    crashes (killed, or an exit code other than 0, 2 for its one-line error and 130 for an interrupt)
    is started again while the studies are unfinished, up to RESPAWNS times per worker."""

    def __init__(self, target: StorageTarget, names: list[str], threads: int,
                 devices: list[worker_devices.WorkerDevice], keep: Keep):
        # -P: the current folder stays off the import path (a folder there named like a package would hide it)
        self._command = [sys.executable, "-P", "-m", "harness.worker", "--artifacts", str(target.artifacts),
                         "--threads", str(threads), "--parent", str(os.getpid())] + \
                        [arg for name in names for arg in ("--study", name)] + \
                        (["--keep-checkpoints"] if keep.checkpoints else []) + \
                        (["--keep-all-weights"] if keep.all_weights else [])
        # The URL in the environment, not in argv: a password there would show in every user's `ps`.
        self._env = {**os.environ, STORAGE_VAR: target.url, **{var: str(threads) for var in THREAD_VARS}}
        self._devices = devices
        self._procs: list[subprocess.Popen] = []
        self._relays: list[threading.Thread] = []
        self._respawns = [0] * len(devices)
        self._reported: set[int] = set()
        self.draining = False
        for index in range(len(devices)):
            self._start(index)

    def _start(self, index: int) -> None:
        device = self._devices[index]
        # Started with DRAIN_SIGNAL blocked, which it inherits, and unblocks once its handler is in place: one
        # drained while importing torch would otherwise die of it.
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {DRAIN_SIGNAL})
        try:
            proc = subprocess.Popen(self._command + ["--device", device.device],
                                    env={**self._env, **device.environ}, stdout=subprocess.PIPE,
                                    stderr=subprocess.STDOUT, text=True, start_new_session=True)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        relay = threading.Thread(target=_relay, args=(index, proc), daemon=True)
        relay.start()
        if index < len(self._procs):
            self._procs[index] = proc
        else:
            self._procs.append(proc)
        self._relays.append(relay)

    def poll(self, finished) -> bool:
        """Whether a worker still runs, after starting again those that crashed while work is left."""
        for index, proc in enumerate(self._procs):
            if proc.poll() is None or proc.returncode in (0, 130) or proc.pid in self._reported:
                continue
            self._reported.add(proc.pid)
            how = f"was killed by {signal.Signals(-proc.returncode).name}" if proc.returncode < 0 \
                else f"exited with code {proc.returncode}"
            again = proc.returncode != 2 and self._respawns[index] < RESPAWNS and not self.draining and not finished()
            tqdm.write(f"worker {index} (pid {proc.pid}) {how}" + ("; starting it again" if again else ""),
                       file=sys.stderr)
            if again:
                self._respawns[index] += 1
                self._start(index)
        return any(proc.poll() is None for proc in self._procs)

    def drain(self) -> None:
        """DRAIN_SIGNAL to each running worker: it finishes its trial and exits; none is started again."""
        self.draining = True
        for proc in self._procs:
            if proc.poll() is None:
                proc.send_signal(DRAIN_SIGNAL)

    def stop(self) -> None:
        """SIGINT to each running worker, which then requeues its trial; killed after STOP_WAIT_S."""
        for proc in self._procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + STOP_WAIT_S
        for proc in self._procs:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def join_relays(self) -> None:
        for relay in self._relays:
            relay.join()


def _relay(index: int, proc: subprocess.Popen) -> None:
    for line in proc.stdout:
        tqdm.write(f"[worker {index} pid {proc.pid}] {line.rstrip()}", file=sys.stderr)


def _tally(study: optuna.Study) -> Tally:
    return Tally.of(study.get_trials(deepcopy=False))


class _Progress:
    """One line per study: trials done / budget, running, failed, best value, ETA."""

    def __init__(self, studies: dict[str, optuna.Study], plans: dict[str, StudyPlan], workers: int):
        self.studies, self.plans, self.workers = studies, plans, workers
        self.done: dict[str, int] = {}
        # disable=None: no bars where stderr is not a terminal (a log file gets no cursor moves), but a
        # plain line whenever a study's count of done trials changes
        self.bars = {name: tqdm(total=plan.budget, desc=name, position=i, unit="trial", dynamic_ncols=True,
                                bar_format="{desc}: {n}/{total} {bar:20} {postfix}", file=sys.stderr, disable=None)
                     for i, (name, plan) in enumerate(plans.items())}

    def update(self) -> None:
        for name, bar in self.bars.items():
            trials = self.studies[name].get_trials(deepcopy=False)
            tally, plan = Tally.of(trials), self.plans[name]
            durations = [(t.datetime_complete - t.datetime_start).total_seconds() for t in trials
                         if t.datetime_complete and t.datetime_start and t.state.is_finished()]
            remaining = max(0, plan.budget - tally.done(plan))
            # Remaining trials over the workers, each as long as the mean finished trial so far.
            eta = "?" if not durations else clock(sum(durations) / len(durations) * remaining / self.workers)
            best = "-" if tally.best is None else f"{tally.best:.4g}"
            pruned = f"pruned {tally.pruned}, " if plan.pruner != "none" else ""
            postfix = f"running {tally.running}, {pruned}failed {tally.failed}, best {best}, ETA {eta}"
            if bar.disable:
                if self.done.get(name) != tally.done(plan):
                    print(f"{name}: {tally.done(plan)}/{plan.budget} {postfix}", file=sys.stderr)
            elif (bar.n, bar.postfix) != (tally.done(plan), postfix):
                bar.n = tally.done(plan)
                bar.set_postfix_str(postfix, refresh=False)
                bar.refresh()
            self.done[name] = tally.done(plan)

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()


def clock(seconds: float) -> str:
    """h:mm:ss, for progress lines and ETAs."""
    seconds = int(seconds)
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def shown_params(params: dict) -> str:
    """A trial's parameters as the command's lines show them: `N_e 3,432, N_b 182,087, N_theta 2,943 in paper
    units`, or `xi 0.3488` (4 significant digits)."""
    text = ", ".join(f"{name} {value:,}" if isinstance(value, int) else f"{name} {value:.4g}"
                     for name, value in params.items())
    return text + (" in paper units" if any(isinstance(value, int) for value in params.values()) else "")


def _summary(studies: dict[str, optuna.Study], plans: dict[str, StudyPlan]) -> bool:
    """A line per study; whether every study is finished with its budget met."""
    met = True
    for name, plan in plans.items():
        study = studies[name]
        tally = _tally(study)
        pruned = f" ({tally.pruned} pruned)" if tally.pruned else ""
        line = f"{name}: {tally.done(plan)}/{plan.budget} done{pruned}, {tally.failed} failed"
        if tally.best is not None and len(plan.objectives) > 1:
            line += f", Pareto front of {len(study.best_trials)} trials, best distance {tally.best:.4g}"
        elif tally.best is not None:
            best = study.best_trial
            line += f", best {tally.best:.4g} (trial {best.number}, {shown_params(best.params)})"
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
        print(f"took {clock(wall)}; workers spent {sum(spans) / (workers * wall):.0%} of their time in trials; "
              f"harness overhead {sum(overheads) / sum(spans):.2%} of trial time "
              f"({sum(overheads) / len(overheads):.2f} s per trial)", file=sys.stderr)


def serve_dashboard(target: StorageTarget, port: int) -> None:
    """optuna-dashboard on the storage, bound to 127.0.0.1, in this process: its command line takes the
    storage URL only as an argument, which would show a password in every user's `ps`. ValueError with one
    line if the port is taken (the server would say so in a traceback, after its first lines)."""
    import optuna_dashboard

    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds: a closed port is free
        try:
            probe.bind(("127.0.0.1", port))
        except OSError as error:
            raise ValueError(f"--port {port}: 127.0.0.1:{port} is taken ({error.strerror}); "
                             "give another port") from None
    print(f"optuna-dashboard on {target.shown}: http://127.0.0.1:{port}", file=sys.stderr)
    optuna_dashboard.run_server(target.open(), host="127.0.0.1", port=port, artifact_store=target.artifact_store())
