"""Bad input to every command (issue 9): one line on stderr, exit code 2, nothing written or changed."""

import os
import socket
import subprocess
import sys

import pytest

from studyrun import ROOT, harness_files, tree

RIG = ["-m", "rig_autotune"]
REPORT = ["-m", "reports"]
E1 = ["-m", "experiments.elbo_diversity"]


def _file(path):
    path.write_text("just some notes\n")


@pytest.mark.parametrize("command, args, prepare, message", [
    (RIG, ["train", "--seed", "-1", "--out", "{tmp}/run"], None, "seed must be >= 0, got -1"),
    (RIG, ["train", "--xi", "inf", "--out", "{tmp}/run"], None, "xi must be finite and > 0, got inf"),
    (RIG, ["train", "--env", "CartPole-v1", "--out", "{tmp}/run"], None,
     "env 'CartPole-v1' lacks the goal interface: a Box action space of shape (n,) in [-1, 1] (it has Discrete(2)); "
     "48x48x3 uint8 observations (it has Box (4,) float32); info['goal_image'] at reset; info['goal_distance'], "
     "info['success'], info['position'], info['goal_position'] at every step"),
    (RIG, ["dashboard", "--port", "70000", "--db", "{tmp}/a.db"], None, "must be a TCP port, 1 to 65535, got 70000"),
    (RIG, ["pbt", "--population", "1", "--db", "{tmp}/a.db"], None, "--population must be >= 2"),
    (RIG, ["sensitivity", "--env", "nosuch", "--db", "{tmp}/a.db"], None, "unknown env 'nosuch'; choose one of"),
    (RIG, ["sensitivity", "--profile", "huge", "--db", "{tmp}/a.db"], None, "argument --profile: invalid choice: 'huge'"),
    (RIG, ["sensitivity", "--seeds", "11", "--db", "{tmp}/a.db"], None,
     "--seeds 11: the study definition of nowall defines 10 seeds"),
    (RIG, ["sensitivity", "--seeds", "0", "--db", "{tmp}/a.db"], None, "argument --seeds: must be >= 1, got 0"),
    (RIG, ["study", "--artifacts", "{tmp}/file", "--db", "{tmp}/a.db"], _file, "cannot write the artifact folder"),
    (RIG, ["worker", "--study", "x", "--artifacts", "{tmp}/file/sub", "--db", "{tmp}/file"], _file,
     "is not a SQLite database"),
    (REPORT, ["--out", "{tmp}/file", "--db", "{tmp}/absent.db"], _file, "cannot write --out"),
    (REPORT, ["--out", "{tmp}/out", "--db", "{tmp}/absent.db", "{tmp}/file"], _file, "no DB could be read"),
    (E1, ["--db", "{tmp}/file", "--profile", "smoke"], _file, "is not a SQLite database"),
    (E1, ["--dataset", "fashion-mnist", "--data-root", "{tmp}", "--db", "{tmp}/e1.db", "--part", "classes"], None,
     "--dataset fashion-mnist: no torchvision files of it"),
    (E1, ["--threads", "-5", "--db", "{tmp}/e1.db"], None, "argument --threads: must be >= 1, got -5"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, command, args, prepare, message):
    if prepare is not None:
        prepare(tmp_path / "file")
    before, studies_before = tree(tmp_path), harness_files()
    result = subprocess.run([sys.executable, *command, *[a.format(tmp=tmp_path) for a in args]], capture_output=True,
                            text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert tree(tmp_path) == before and harness_files() == studies_before


def make_dry_run(*args, env=None):
    result = subprocess.run(["make", "-n", *args], capture_output=True, text=True, timeout=60, cwd=ROOT,
                            env={**os.environ, **(env or {})})
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_make_takes_its_variables_from_the_command_line_only():
    # POSIX shells export ENV, the path of a startup file; it is not the env to train on.
    assert "--env 'nowall'" in make_dry_run("train", env={"ENV": "/root/.kshrc", "PROFILE": "paper"})
    assert "--env 'push' --profile 'smoke'" in make_dry_run("train", "ENV=push", "PROFILE=smoke")


def test_make_shows_no_storage_password():
    shown = make_dry_run("study", "STORAGE=postgresql://rig:secret@127.0.0.1/rig")
    assert "rig-autotune study" in shown and "secret" not in shown


def test_make_hands_objectives_to_study_and_confirm():
    for target in ("study", "confirm"):
        assert "--objectives 'distance,cost'" in make_dry_run(target, "OBJECTIVES=distance,cost")
        assert "--objectives" not in make_dry_run(target)  # the default: the single-objective studies


def test_make_hands_the_pruner_to_study():
    assert "--pruner 'median'" in make_dry_run("study", "PRUNER=median")
    assert "--pruner" not in make_dry_run("study")  # the default: unpruned studies, as the reproduction compares them


def test_make_hands_the_reevaluation_to_study_and_its_pick_to_confirm():
    assert "--reevaluate '3'" in make_dry_run("study", "REEVALUATE=3")
    assert "--reevaluated" in make_dry_run("confirm", "REEVALUATED=1")
    assert "--reevaluate" not in make_dry_run("study") + make_dry_run("confirm")  # the default: the paper's pick


def test_make_hands_bf16_to_study_confirm_and_sensitivity():
    for target in ("study", "confirm", "sensitivity"):
        assert "--bf16" in make_dry_run(target, "BF16=1")
        assert "--bf16" not in make_dry_run(target)  # the default: float32 studies


def test_make_sensitivity_takes_env_profile_seeds_and_db():
    shown = make_dry_run("sensitivity", "ENV=mypkg:MyReach-v0", "PROFILE=smoke", "SEEDS=2", "DB=x.db")
    assert "rig-autotune sensitivity --env 'mypkg:MyReach-v0' --profile 'smoke'" in shown
    assert "--seeds '2'" in shown and "--db 'x.db'" in shown
    assert "--seeds" not in make_dry_run("sensitivity")  # the definition's 10


def test_a_dashboard_on_a_port_in_use_is_one_line_exit_2(tmp_path):
    import optuna

    optuna.create_study(study_name="s", storage=f"sqlite:///{tmp_path / 'a.db'}")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        args = ["dashboard", "--port", str(port), "--db", str(tmp_path / "a.db")]
        result = subprocess.run([sys.executable, *RIG, *args], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 2
    assert result.stderr == (f"rig-autotune: error: --port {port}: 127.0.0.1:{port} is taken (Address already in use); "
                             "give another port\n")


def test_make_takes_a_users_env_as_module_colon_id():
    shown = make_dry_run("train", "ENV=mypkg:ns/MyReach-v0", "PROFILE=smoke")
    assert "--env 'mypkg:ns/MyReach-v0'" in shown and "--out 'runs/mypkg-ns-MyReach-v0-smoke-s0'" in shown
    assert "--env 'mypkg:MyReach-v0'" in make_dry_run("study", "ENV=mypkg:MyReach-v0")
    assert "--db 'mypkg-MyReach-v0.db'" in make_dry_run("report", "ENV=mypkg:MyReach-v0")


def test_make_dashboard_and_report_follow_env_and_db_as_make_study_does():
    assert "--env" not in make_dry_run("dashboard")  # the *.db written last
    assert "--env 'push'" in make_dry_run("dashboard", "ENV=push")
    assert "--db 'x.db'" in make_dry_run("dashboard", "DB=x.db")
    assert "--db" not in make_dry_run("report")  # every *.db
    assert "--db 'push.db'" in make_dry_run("report", "ENV=push")
    assert "--db 'a.db' 'b.db'" in make_dry_run("report", "DB=a.db b.db", "ENV=push")
    assert "--db" not in make_dry_run("report", "ENV=push", "STORAGE=postgresql://rig@127.0.0.1/rig")
    assert "--out '/tmp/elsewhere'" in make_dry_run("report", "OUT=/tmp/elsewhere")
