"""The harness under faults (issue 9), on the smoke profile with 1-second heartbeats: workers killed or
suspended at each point of a trial, an artifact folder that stops taking files, the parent killed. Each
time the study ends with exactly its budget of COMPLETE trials, or exits non-zero with a line saying
why; no worker outlives its parent; no stored trial is lost."""

import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time

import optuna
import pytest
import sqlalchemy
from optuna.storages._rdb.models import BaseModel as OptunaTables
from optuna.trial import TrialState

from harness import storage as storage_module
from harness import worker
from harness.prepare import prepare_tpe
from harness.storage import Keep, resolve
from rig import checkpoint as checkpoints
from rig.config import TrainConfig, make_config
from rig.trainer import EpochStats, train
from studies import load
from studyrun import (ROOT, TIMING, assert_each_interrupted_trial_requeued_once, children, cli, running_trials,
                      sqlite_url, start, storage_env, study_of, wait_until_gone, worker_pid)

SMOKE = make_config("smoke")
NAME = "nowall-autotune-smoke"


def new_study(tmp_path, budget):
    """A TPE study of `budget` trials with 1-second heartbeats (a silent trial is failed after 3 s)."""
    target = resolve("nowall", str(tmp_path / "faults.db"), None, None, must_exist=False)
    [name] = prepare_tpe(target, load("nowall"), ["autotune"], "smoke", budget=budget, heartbeat_s=1)
    return target, name


def states(target):
    return [t.state for t in study_of(target.url, NAME).get_trials()]


def assert_budget_met_with_the_victim_retried(target, victim, budget):
    trials = study_of(target.url, NAME).get_trials()
    assert sum(t.state == TrialState.COMPLETE for t in trials) == budget
    assert [t.number for t in trials if t.state == TrialState.FAIL] == [victim.number]
    assert "error" not in trials[victim.number].user_attrs  # a dead worker's trial, not a broken one
    [retry] = [t for t in trials if t.system_attrs.get("failed_trial") == victim.number]
    assert retry.state == TrialState.COMPLETE
    if "seed" in victim.user_attrs:  # it had started: the retry runs the same (a worker dead before has none)
        assert retry.params == victim.params and retry.user_attrs["seed"] == victim.user_attrs["seed"]


def test_a_partly_written_schema_is_taken_for_a_new_storage(tmp_path):
    # What a process sees while another one creates the DB: some of Optuna's tables, not yet its version row.
    db = tmp_path / "fresh.db"
    engine = sqlalchemy.create_engine(sqlite_url(db))
    OptunaTables.metadata.tables["studies"].create(engine)
    engine.dispose()
    target = resolve(None, str(db), None, None, must_exist=False)
    assert optuna.get_all_study_names(target.open()) == []


def test_a_read_that_fails_once_is_tried_again_and_a_damaged_db_fails_with_one_line(tmp_path, monkeypatch):
    db = tmp_path / "study.db"
    engine = sqlalchemy.create_engine(sqlite_url(db))
    OptunaTables.metadata.create_all(engine)
    engine.dispose()
    connect, calls = storage_module.sqlite3.connect, []

    def fails_once(*args, **kwargs):
        calls.append(args)
        if len(calls) == 1:
            raise storage_module.sqlite3.DatabaseError("database disk image is malformed")
        return connect(*args, **kwargs)

    monkeypatch.setattr(storage_module.sqlite3, "connect", fails_once)
    monkeypatch.setattr(storage_module.time, "sleep", lambda s: None)
    assert resolve(None, str(db), None, None, must_exist=True).sqlite_path == db and len(calls) == 2
    monkeypatch.setattr(storage_module.sqlite3, "connect", connect)
    data = bytearray(db.read_bytes())
    data[100:4096] = b"\xff" * (4096 - 100)  # page 1 past the header: the schema table
    db.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"^cannot read database '.*study.db': .*malformed"):
        resolve(None, str(db), None, None, must_exist=True)
    assert db.read_bytes() == bytes(data)  # read, never written


# Python code run as a lone worker that SIGKILLs itself at one point of a trial.
_DIES_AT = {
    "before its first heartbeat": "optuna.storages.RDBStorage.record_heartbeat",
    "while telling": "optuna.study.Study.tell",
}


@pytest.mark.parametrize("point", _DIES_AT)
def test_a_worker_killed_at_any_point_leaves_a_trial_that_is_retried(tmp_path, point):
    target, name = new_study(tmp_path, budget=2)
    code = (f"import os, signal, optuna, harness.worker; {_DIES_AT[point]} = lambda *a, **k: "
            f"os.kill(os.getpid(), signal.SIGKILL); harness.worker.main(sys.argv[1:])")
    victim = subprocess.run([sys.executable, "-c", f"import sys; {code}", "--artifacts", str(target.artifacts),
                             "--threads", "1", "--study", name], env=storage_env(target.url), cwd=ROOT, timeout=300)
    assert victim.returncode == -signal.SIGKILL
    [dead] = study_of(target.url, name).get_trials()
    assert dead.state == TrialState.RUNNING
    # Optuna never marks a trial stale that has no heartbeat: before the fix this worker waited for ever.
    rescue = cli("worker", "--study", name, "--db", target.sqlite_path, "--workers", 1, "--threads", 1, timeout=300)
    assert rescue.returncode == 0, rescue.stderr[-3000:]
    assert_budget_met_with_the_victim_retried(target, dead, budget=2)


def suspend_outside_a_write(pid: int, db) -> None:
    """SIGSTOP `pid` at a moment when it holds no write lock on SQLite file `db`: a worker asleep in the middle
    of a transaction (its heartbeat's, an epoch's report) blocks every other writer until it wakes, which
    SQLite cannot help and is not what the test is about (a loaded machine made that moment likelier)."""
    for _ in range(100):
        os.kill(pid, signal.SIGSTOP)
        probe = sqlite3.connect(db, timeout=0)
        try:
            probe.execute("BEGIN IMMEDIATE")
            probe.rollback()
            return
        except sqlite3.OperationalError:  # locked: let it finish that transaction
            os.kill(pid, signal.SIGCONT)
            time.sleep(0.05)
        finally:
            probe.close()
    raise AssertionError(f"worker {pid} held the database's write lock at every try")


def test_a_worker_suspended_past_the_grace_goes_on_with_the_next_trial(tmp_path):
    # A laptop asleep, a VM paused: another worker fails the silent trial; the sleeper wakes up and tells it.
    db = tmp_path / "faults.db"
    parent = start("study", "--env", "nowall", "--mode", "autotune", "--profile", "smoke", "--trials", 3,
                   "--workers", 2, "--heartbeat", 1, "--db", db)
    running = running_trials(db, NAME, parent, epochs=range(1, SMOKE.epochs))
    assert running, "no trial was seen running"
    victim = running[0]
    suspend_outside_a_write(worker_pid(victim), db)
    try:
        deadline = time.monotonic() + 240
        while study_of(sqlite_url(db), NAME).trials[victim.number].state == TrialState.RUNNING:
            assert time.monotonic() < deadline and parent.poll() is None, "the suspended trial was never failed"
            time.sleep(0.2)
    finally:
        os.kill(worker_pid(victim), signal.SIGCONT)
    output, _ = parent.communicate(timeout=300)
    assert parent.returncode == 0, output[-3000:]
    assert f"trial {victim.number} was failed meanwhile by another worker" in output
    assert "exited with code" not in output and "killed by" not in output  # the sleeper went on
    target = resolve(None, str(db), None, None, must_exist=True)
    assert_budget_met_with_the_victim_retried(target, victim, budget=3)


def test_an_artifact_folder_that_stops_taking_files_ends_the_study_with_its_reason(tmp_path):
    db, artifacts = tmp_path / "faults.db", tmp_path / "artifacts"
    parent = start("study", "--env", "nowall", "--mode", "autotune", "--profile", "smoke", "--trials", 4,
                   "--workers", 2, "--heartbeat", 1, "--db", db, "--artifacts", artifacts)
    assert running_trials(db, NAME, parent, epochs=range(1, SMOKE.epochs)), "no trial was seen running"
    # A full or read-only disk, as root too: a file where the folder was. Moved, not rmtree'd: the workers'
    # checkpoint writes come and go inside it, and rmtree fails on a file renamed away under it.
    artifacts.rename(tmp_path / "moved-away")
    artifacts.write_text("")
    output, _ = parent.communicate(timeout=300)  # before the fix: trials failed uncounted, for ever
    assert parent.returncode == 1, output[-3000:]
    assert "cannot write the artifact folder" in output
    trials = study_of(sqlite_url(db), NAME).get_trials()
    assert not [t for t in trials if t.state == TrialState.RUNNING]
    failed = [t for t in trials if t.state == TrialState.FAIL]
    assert failed and all("error" in t.user_attrs for t in failed)  # each counted by the stop rule
    assert len(trials) <= 4 + 2  # no trial was started once the folder could not be written


def test_a_trial_that_fails_outside_training_is_counted(tmp_path, monkeypatch):
    # Storing the trajectories fails after training: the stop rule must count it like a NaN.
    target, name = new_study(tmp_path, budget=2)
    monkeypatch.setattr(worker.StorageTarget, "artifact_store", lambda self: None)  # upload_artifact then raises
    worker.work(target, [name], threads=1)  # returns: every trial failing ends the study
    trials = study_of(target.url, name).get_trials()
    assert [t.state for t in trials] == [TrialState.FAIL, TrialState.FAIL]
    assert all(t.user_attrs["error"].startswith("AttributeError") for t in trials)
    rerun = cli("study", "--env", "nowall", "--mode", "autotune", "--profile", "smoke", "--trials", 2,
                "--db", target.sqlite_path, timeout=120)
    assert rerun.returncode == 1 and "2 failed" in rerun.stderr, rerun.stderr  # not 0: the budget was not met


def test_kill_9_of_the_parent_stops_its_workers_and_requeues_their_trials(tmp_path):
    db = tmp_path / "faults.db"
    parent = start("study", "--env", "nowall", "--mode", "autotune", "--profile", "smoke", "--trials", 4,
                   "--workers", 2, "--heartbeat", 1, "--db", db)
    assert running_trials(db, NAME, parent, epochs=range(1, SMOKE.epochs)), "no trial was seen running"
    workers = children(parent.pid)
    complete = {t.number: t.params for t in study_of(sqlite_url(db), NAME).get_trials(states=(TrialState.COMPLETE,))}
    parent.kill()
    parent.communicate()
    seconds = wait_until_gone(workers)
    print(f"no worker left {seconds:.1f} s after kill -9 of the parent")
    trials = study_of(sqlite_url(db), NAME).get_trials()
    assert len(workers) == 2 and not [t for t in trials if t.state == TrialState.RUNNING]
    assert_each_interrupted_trial_requeued_once(trials)
    assert all(trials[number].state == TrialState.COMPLETE and trials[number].params == params
               for number, params in complete.items())  # no stored trial lost


def test_an_interrupt_is_not_counted_among_a_trials_retries(tmp_path, monkeypatch):
    # A long trial of a study run in parts is stopped at the end of every part; after storage.MAX_RETRIES
    # parts Optuna's retry callback would give it up, and TPE would sample a new one.
    target, name = new_study(tmp_path, budget=1)
    history = list(range(storage_module.MAX_RETRIES))  # retried for dead workers as often as allowed
    study_of(target.url, name).add_trial(optuna.create_trial(
        state=TrialState.WAITING, params={"xi": 1.0},
        distributions={"xi": optuna.distributions.FloatDistribution(0.1, 2.0, log=True)},
        system_attrs={"failed_trial": 0, "retry_history": history}))

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(worker, "run_trial", stopped)
    try:
        with pytest.raises(KeyboardInterrupt):
            worker.work(target, [name], threads=1)
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, worker._SIGNALS)  # work() leaves them blocked
    [stopped_trial, requeued] = study_of(target.url, name).get_trials()
    assert (stopped_trial.state, requeued.state) == (TrialState.FAIL, TrialState.WAITING)
    assert requeued.params == {"xi": 1.0} and requeued.system_attrs["failed_trial"] == 0
    assert requeued.system_attrs["retry_history"] == history  # the stop used none


def test_what_a_trial_raises_as_a_stop_unwinds_is_the_stop_not_an_error(tmp_path, monkeypatch):
    # A stop signal that lands inside a storage call can leave its cleanup raising something else instead.
    target, name = new_study(tmp_path, budget=1)

    def cut_short(*args, **kwargs):
        try:
            worker._raise_interrupt()
        except KeyboardInterrupt:
            raise RuntimeError("Cannot operate on a closed database.") from None

    monkeypatch.setattr(worker, "run_trial", cut_short)
    monkeypatch.setattr(worker, "_stopping", threading.Event())  # the test process's own stays clear
    try:
        with pytest.raises(KeyboardInterrupt):
            worker.work(target, [name], threads=1)
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, worker._SIGNALS)
    [stopped_trial, requeued] = study_of(target.url, name).get_trials()
    assert (stopped_trial.state, requeued.state) == (TrialState.FAIL, TrialState.WAITING)
    assert "error" not in stopped_trial.user_attrs


def test_a_worker_reads_a_lowered_budget_at_every_claim(tmp_path):
    target, name = new_study(tmp_path, budget=3)
    [joined] = [worker.join(target, target.lock(), name)]
    study = study_of(target.url, name)
    study.tell(study.ask({"xi": optuna.distributions.FloatDistribution(0.1, 2.0, log=True)}), 1.0)
    prepare_tpe(target, load("nowall"), ["autotune"], "smoke", budget=1, heartbeat_s=1)  # a rerun's --trials 1
    assert worker._claim([joined]) == worker._DONE
    assert states(target) == [TrialState.COMPLETE]


def test_the_claim_lock_gives_up_with_one_line(tmp_path, monkeypatch):
    target, _ = new_study(tmp_path, budget=1)
    monkeypatch.setattr(storage_module, "LOCK_TIMEOUT_S", 0.5)
    with target.lock().held():
        with pytest.raises(ValueError, match="held by another process for over 0.5 s"):
            with target.lock().held():
                pass


def untimed_series(series):
    return {k: v for k, v in series.items() if k not in TIMING}


def test_a_trial_whose_worker_is_killed_resumes_from_its_checkpoint(tmp_path):
    # Issue 12: the retry trains only the epochs after the checkpoint, and records the whole run, which
    # equals an uninterrupted run's in every column but the timings.
    target, name = new_study(tmp_path, budget=1)
    victim = subprocess.Popen([sys.executable, "-m", "harness.worker", "--artifacts", str(target.artifacts),
                               "--threads", "1", "--study", name], env=storage_env(target.url), cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    [running] = running_trials(target.sqlite_path, name, victim, epochs=range(1, SMOKE.epochs))
    victim.kill()
    victim.wait()
    checkpoint = target.checkpoints / name / f"trial-{running.number}.pt"
    saved = checkpoints.load(checkpoint).epochs_done
    assert 1 <= saved < SMOKE.epochs
    worker.work(target, [name], threads=1)
    trials = study_of(target.url, name).get_trials()
    [retry] = [t for t in trials if t.state == TrialState.COMPLETE]
    assert retry.system_attrs["failed_trial"] == running.number
    assert retry.user_attrs["resumed_from_epoch"] == saved
    assert sorted(retry.intermediate_values) == list(range(SMOKE.epochs))
    whole = train(TrainConfig.from_dict(retry.user_attrs["config"]))
    expected = {key: [row[key] for row in map(EpochStats.row, whole.epochs)] for key in whole.epochs[0].row()}
    assert untimed_series(retry.user_attrs["series"]) == untimed_series(expected)
    assert not checkpoint.exists()  # deleted once the trial completed


def test_an_unreadable_checkpoint_is_said_in_one_line_and_the_trial_starts_over(tmp_path, capsys):
    target, name = new_study(tmp_path, budget=1)
    checkpoint = target.checkpoints / name / "trial-0.pt"
    checkpoint.parent.mkdir(parents=True)
    checkpoint.write_bytes(b"PK\x03\x04 a zip cut short")
    worker.work(target, [name], threads=1, keep=Keep(checkpoints=True))
    [said] = [line for line in capsys.readouterr().out.splitlines() if "cannot be read" in line]
    assert said.endswith("it starts from the beginning") and "trial 0" in said
    [trial] = study_of(target.url, name).get_trials()
    assert trial.state == TrialState.COMPLETE and trial.user_attrs["resumed_from_epoch"] == 0
    assert checkpoints.load(checkpoint).epochs_done == SMOKE.epochs  # kept, as asked


def test_the_parents_stop_signal_is_recorded_where_it_lands_not_raised_there():
    """The parent reads the storage between its sleeps: a stop signal raised as an exception inside such a read
    became the read's own error (a StorageInternalError: exit 1, not 128 + the signal), so it is only recorded;
    the sleep ends at once, and a second signal does not interrupt the stopping."""
    from harness.launch import _sleep_until, _stop_signals

    before = signal.getsignal(signal.SIGTERM)
    with _stop_signals() as received:
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
        started = time.monotonic()
        _sleep_until(lambda: bool(received), 60)
        assert time.monotonic() - started < 5
    assert received == [signal.SIGTERM]
    assert signal.getsignal(signal.SIGTERM) is before
