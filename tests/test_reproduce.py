import signal
import subprocess
import sys
from pathlib import Path

import optuna
from optuna.trial import TrialState

from rig_autotune.reproduce import plan, progress
from studyrun import alive, children, running_trials


def test_the_quick_plan_covers_every_experiment_in_order():
    steps = plan("quick", Path("results/quick"), workers=4)
    names = [s.name.split(":")[0] for s in steps]
    # every search (and E5) before the confirmations, whose common xi (C7) needs all four searches over xi
    envs = ("nowall", "multiwall", "push", "multipush")
    assert names == ["E1", "the regime", *(f"{e} {env}" for env in envs for e in ("E2", "E5")),
                     *(f"E2 {env}" for env in envs), "E4 nav-curriculum", "E4 robot-curriculum", "the report"]
    # 40 TPE trials per mode; E5: 10 seeds x (the paper's counts, 3 limited baselines); 10 seeds x (best fixed,
    # best xi, the common xi, 3 limited baselines); 10 x 3 a curriculum
    assert [s.trials for s in steps[1:]] == [4] + [80, 40] * 4 + [60] * 4 + [30, 30, 0]
    e5 = steps[3]
    assert e5.command[:4] == ("rig_autotune", "sensitivity", "--env", "nowall") and e5.db == steps[2].db
    assert e5.studies == ("nowall-sensitivity-quick",) and e5.drains and e5.trial_cpu_s == steps[2].trial_cpu_s
    assert all(s.db.parent == Path("results/quick") for s in steps)
    assert set(steps[-1].command[steps[-1].command.index("--db") + 1:]) >= {str(s.db) for s in steps[:-1]}
    searches = [str(Path("results/quick") / f"{env}.db") for env in ("nowall", "multiwall", "push", "multipush")]
    for confirm in steps[10:16]:
        at = confirm.command.index("--common-xi-from")
        assert list(confirm.command[at + 1:at + 5]) == searches


def test_a_plan_of_some_e2_envs_confirms_no_common_xi():
    steps = plan("quick", Path("results/quick"), 4, ("push",))
    assert [s.trials for s in steps[2:-1]] == [80, 40, 50, 20, 20]  # a later plan of all four adds the common xi's runs
    assert not any("--common-xi-from" in s.command for s in steps)


def test_the_report_of_a_part_of_the_plan_reads_every_db_already_in_the_folder(tmp_path):
    (tmp_path / "earlier.db").touch()  # stored by an earlier part, e.g. `--envs nowall`
    report = plan("quick", tmp_path, 4, ("push",), (), False)[-1]
    assert report.command[report.command.index("--db") + 1:] == tuple(
        str(tmp_path / name) for name in ("earlier.db", "elbo-regime.db", "push.db"))


def test_a_small_plan_runs_every_step_and_a_rerun_runs_none(tmp_path):
    args = [sys.executable, "-m", "rig_autotune.reproduce", "--profile", "smoke", "--out", str(tmp_path),
            "--workers", "2", "--envs", "nowall", "--curricula", "--no-e1", "--trials", "1", "--seeds", "1"]
    # SIGTERM to the plan's process alone (`timeout`, `kill`) stops the step it runs, whose trials are requeued
    stopped = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert running_trials(tmp_path / "nowall.db", "nowall-fixed-smoke", stopped), "no trial was seen running"
    workers = [pid for pid in children(stopped.pid) for pid in children(pid)]
    stopped.send_signal(signal.SIGTERM)
    output, _ = stopped.communicate(timeout=120)
    assert stopped.returncode == 128 + signal.SIGTERM and "interrupted by SIGTERM" in output, output[-3000:]
    assert workers and not any(alive(pid) for pid in workers)
    first = subprocess.run(args, capture_output=True, text=True, timeout=900)
    assert first.returncode == 0, first.stderr[-2000:]
    steps = plan("smoke", tmp_path, 2, ("nowall",), (), False, 1, 1)
    assert [progress(s, "smoke").done for s in steps] == [1, 2, 4, 5, 0]
    assert (tmp_path / "REPORT.md").exists() and any((tmp_path / "figures").glob("*.png"))
    again = subprocess.run(args, capture_output=True, text=True, timeout=900)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "joined" not in again.stderr  # no worker was started: every study step was already done
    assert "plan 12/12 trials" in again.stderr
    dry = subprocess.run([*args, "--dry-run"], capture_output=True, text=True, timeout=120)
    lines = [line for line in dry.stdout.splitlines() if line.startswith("[reproduce")]
    assert dry.returncode == 0 and len(lines) == 5 and all("plan 12/12 trials, ETA 0:00:00" in line for line in lines)


def test_a_drain_lets_the_running_step_finish_its_trials_and_starts_no_other(tmp_path):
    # 8 trials a study, 16 in the step: with 4, a loaded machine let the 2 workers claim them all before the
    # signal reached them, and the step was rightly done
    args = [sys.executable, "-m", "rig_autotune.reproduce", "--profile", "smoke", "--out", str(tmp_path),
            "--workers", "2", "--envs", "nowall", "--curricula", "--no-e1", "--trials", "8", "--seeds", "1"]
    drained = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    running = running_trials(tmp_path / "nowall.db", "nowall-fixed-smoke", drained)
    assert running, "no trial was seen running"
    drained.send_signal(signal.SIGUSR1)
    output, _ = drained.communicate(timeout=600)
    assert drained.returncode == 128 + signal.SIGUSR1, output[-3000:]
    assert "drained by SIGUSR1" in output and "[reproduce] E2 nowall: TPE" not in output, output[-3000:]
    storage = f"sqlite:///{tmp_path / 'nowall.db'}"
    trials = optuna.load_study(study_name="nowall-fixed-smoke", storage=storage).get_trials()
    assert {t.number for t in running} <= {t.number for t in trials if t.state == TrialState.COMPLETE}
    assert all(t.state == TrialState.COMPLETE for t in trials), [t.state for t in trials]  # none requeued
    assert "nowall-confirm-smoke" not in optuna.get_all_study_names(storage)  # the next step did not start
