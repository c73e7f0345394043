"""The command lines answer `--help`, and refuse a bad argument, before they import torch, Optuna or matplotlib
(issue 22): those take seconds to load, and every `--help` waited for them."""

import subprocess
import sys

import pytest

from studyrun import ROOT

HEAVY = ("torch", "optuna", "matplotlib")
RUN = """
import runpy, sys
sys.argv = [sys.argv[1], *sys.argv[2:]]
try:
    runpy.run_module(sys.argv[0], run_name="__main__", alter_sys=True)
except SystemExit as stop:
    print("exit", stop.code, sorted(m for m in {heavy} if m in sys.modules))
"""
SUBCOMMANDS = ("train", "enjoy", "calibrate", "study", "worker", "confirm", "pbt", "dashboard", "report")


def run(module: str, *args: str) -> tuple[str, str]:
    """The module run as `python -m module args`: its exit code and the heavy modules it had imported, and its stderr."""
    result = subprocess.run([sys.executable, "-c", RUN.format(heavy=HEAVY), module, *args], capture_output=True,
                            text=True, timeout=120, cwd=ROOT)
    return result.stdout.strip().splitlines()[-1], result.stderr


@pytest.mark.parametrize("args", [["--help"]] + [[name, "--help"] for name in SUBCOMMANDS])
def test_help_imports_none_of_torch_optuna_matplotlib(args):
    assert run("rig_autotune", *args)[0] == "exit 0 []"


@pytest.mark.parametrize("args, message", [
    (["study", "--profile", "nosuch"], "argument --profile: invalid choice: 'nosuch'"),
    (["train", "--profile", "nosuch"], "argument --profile: invalid choice: 'nosuch'"),
    (["study", "--env", "nosuch"], "'nosuch'"),
    (["train", "--env", "nosuch"], "'nosuch'"),
    (["confirm", "--env", "nosuch"], "'nosuch'"),
    (["calibrate", "--env", "nosuch"], "'nosuch'"),
    (["pbt", "--env", "nosuch"], "'nosuch'"),
    (["train", "--seed", "-1"], "seed must be >= 0, got -1"),
    (["study", "--objectives", "distance,cost", "--pruner", "median"], "--pruner median: a multi-objective study"),
    (["confirm", "--seeds", "11"], "--seeds 11: the study definition of nowall defines 10 seeds"),
    (["study", "--trials", "2", "--reevaluate", "3"], "--reevaluate 3: the search has 2 trials"),
    (["pbt", "--population", "1"], "--population must be >= 2"),
    (["train", "--profile", "smoke", "--video-epochs", "0", "3"], "video_epochs must be epochs of the run, -3 to 2"),
    (["enjoy"], "give a run folder (RUN) or --study, one of them"),
    (["enjoy", "runs/a", "--env", "nav-curriculum"], "--env nav-curriculum is a curriculum"),
])
def test_a_bad_argument_is_refused_before_torch_optuna_matplotlib(args, message):
    line, stderr = run("rig_autotune", *args)
    assert line == "exit 2 []" and message in stderr


def test_a_report_loads_no_torch():
    """A report reads the DB and draws: the trainer's libraries are not among what it loads (2 CPU-s a report)."""
    code = "import sys, reports.build, reports.draw; print(sorted(m for m in ('torch', 'rig.vae') if m in sys.modules))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.stdout.strip() == "[]", result.stderr[-2000:]


def test_the_report_answers_help_and_a_bad_profile_before_its_libraries():
    assert run("reports", "--help")[0] == "exit 0 []"
    line, stderr = run("reports", "--profile", "nosuch")
    assert line == "exit 2 []" and "argument --profile: invalid choice: 'nosuch'" in stderr
