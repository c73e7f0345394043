"""What a user reads on the command line and where files land, checked without training (the quickstart
test in test_docs.py runs a smoke train and study from an empty folder): one error prefix, parameters at
4 significant digits, a note when a rerun changes a budget, the dashboard's default DB, the dry run's ETA."""

import os
import time
from importlib.metadata import version
from pathlib import Path

import pytest

import studies
from harness.definition import StudyDefinition
from harness.helptext import field_docs
from harness.launch import clock, shown_params
from harness.plan import StudyPlan
from harness.prepare import prepare_tpe
from harness.storage import latest_db, local_dbs, resolve
from rig.config import TrainConfig, describe, make_config
from rig.device import cpu_name
from rig_autotune import reproduce
from rig_autotune.cli import main as cli_main


@pytest.mark.parametrize("args", [["study", "--trials", "0"], ["stud"], [], ["train", "--xi", "x"],
                                  ["dashboard", "--port", "0"], ["confirm", "--env", "reach"]])
def test_every_refusal_of_the_command_has_one_prefix(args, capsys):
    with pytest.raises(SystemExit) as stopped:
        cli_main(args)
    err = capsys.readouterr().err
    assert stopped.value.code == 2 and err.startswith("rig-autotune: error: ") and len(err.splitlines()) == 1, err


def test_the_envs_a_study_accepts_are_the_definitions_in_studies_and_any_users_env(capsys):
    assert studies.ENVS == ("multipush", "multiwall", "nav-curriculum", "nowall", "push", "robot-curriculum")
    with pytest.raises(SystemExit):
        cli_main(["study", "--help"])
    assert ",".join(studies.ENVS) in "".join(capsys.readouterr().out.split())  # --help names the same list
    with pytest.raises(ValueError, match="defined: multipush, multiwall, nav-curriculum, nowall, push, robot-curr"):
        studies.load("reach")  # a built-in env without a definition
    assert studies.load("mypkg:MyReach-v0") == StudyDefinition(env="mypkg:MyReach-v0")  # the paper's spaces


def test_version(capsys):
    with pytest.raises(SystemExit) as stopped:
        cli_main(["--version"])
    assert stopped.value.code == 0 and capsys.readouterr().out == f"rig-autotune {version('rig-autotune')}\n"


def test_report_is_a_subcommand_that_hands_on_its_arguments(capsys):
    with pytest.raises(SystemExit) as stopped:
        cli_main(["report", "--profile", "nosuch"])
    err = capsys.readouterr().err
    assert stopped.value.code == 2 and len(err.splitlines()) == 1
    assert "argument --profile: invalid choice: 'nosuch'" in err
    with pytest.raises(SystemExit) as stopped:  # any other subcommand refuses what it does not know
        cli_main(["train", "--profile", "smoke", "--nosuch"])
    assert stopped.value.code == 2 and "unrecognized arguments: --nosuch" in capsys.readouterr().err


HELP_FIELDS = {
    "train": [(TrainConfig, name) for name in ("env", "mode", "xi", "n_e", "n_b", "n_theta", "epochs", "seed",
                                               "threads", "sac_bf16", "vae_bf16", "elbo_convention", "beta")],
    "study": [(StudyDefinition, "trials"), *((StudyPlan, name) for name in ("objectives", "bf16", "pruner",
                                                                              "heartbeat_s"))],
}
"""the config fields whose docstrings each command's --help shows, one an option"""


@pytest.mark.parametrize("command", sorted(HELP_FIELDS))
def test_the_help_of_an_option_is_its_config_fields_docstring(command, capsys):
    with pytest.raises(SystemExit):
        cli_main([command, "--help"])
    shown = "".join(capsys.readouterr().out.split())  # argparse wraps lines, at hyphens too
    for cls, name in HELP_FIELDS[command]:
        assert "".join(field_docs(cls)[name][0].split()) in shown, (cls.__name__, name)
    assert "(default:1.0)" in shown if command == "train" else "(default:30)" in shown  # the field's default


def test_the_field_docstrings_are_read_from_the_source():
    docs = field_docs(TrainConfig)
    assert docs["xi"] == ("scale of -beta-ELBO in the auto-tune rule: N = clip(xi * L * count_scale)", 1.0)
    assert set(docs) == {f for f in TrainConfig.__dataclass_fields__}  # every field has its one line
    assert field_docs("harness.plan:StudyPlan") == field_docs(StudyPlan)  # read without importing it


def test_parameters_and_the_profile_are_shown_at_4_significant_digits():
    assert shown_params({"xi": 0.34878527126234876}) == "xi 0.3488"
    assert shown_params({"N_e": 3432, "N_b": 182087, "N_theta": 2943}) == \
        "N_e 3,432, N_b 182,087, N_theta 2,943 in paper units"
    assert "count_scale=0.01667," in describe(make_config("smoke"))  # 1/60


def test_a_rerun_that_changes_a_budget_says_so(tmp_path, capsys):
    target = resolve("nowall", str(tmp_path / "a.db"), None, None, must_exist=False)
    for budget in (2, 2, 3, 1):
        prepare_tpe(target, studies.load("nowall"), ["fixed"], "smoke", budget, heartbeat_s=30)
    assert capsys.readouterr().err.splitlines() == [
        "nowall-fixed-smoke: budget raised from 2 to 3 COMPLETE trials by this rerun",
        "nowall-fixed-smoke: budget lowered from 3 to 1 COMPLETE trials by this rerun"]


def test_the_dashboard_opens_the_db_written_last_in_the_current_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stopped:  # said in one line, nothing created
        cli_main(["dashboard"])
    assert stopped.value.code == 2 and "no database (*.db) in" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    # Times set, not "now": the kernel stamps a file from a coarse clock that may lag time.time() by a tick.
    now = time.time()
    for age, name in enumerate(("multiwall", "nowall", "push")):  # push written first, multiwall last
        (tmp_path / f"{name}.db").touch()
        os.utime(tmp_path / f"{name}.db", (now - 100 * age,) * 2)
    assert local_dbs() == [Path("multiwall.db"), Path("nowall.db"), Path("push.db")]
    assert latest_db() == Path("multiwall.db")
    os.utime(tmp_path / "push.db", (now + 10,) * 2)
    assert latest_db() == Path("push.db")
    (tmp_path / "nowall.db-wal").touch()  # a running study writes its WAL file first
    os.utime(tmp_path / "nowall.db-wal", (now + 20,) * 2)
    assert latest_db() == Path("nowall.db")


def test_the_default_db_is_in_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve("nowall", None, None, None, must_exist=False).sqlite_path == tmp_path / "nowall.db"


def test_a_dry_run_of_a_fresh_folder_gives_an_eta_from_the_profiles_measured_cost(tmp_path):
    steps = reproduce.plan("quick", tmp_path, workers=4)
    cores = min(4, len(os.sched_getaffinity(0)))
    expected = clock(sum(step.trials * step.trial_cpu_s for step in steps if step.trials) / cores)
    line = reproduce.status_line(0, steps, [reproduce.progress(s, "quick") for s in steps], "quick", workers=4)
    assert line.endswith(f"plan 0/{sum(s.trials for s in steps)} trials, ETA {expected}"), line
    e2 = next(step for step in steps if step.name.startswith("E2 nowall"))
    assert e2.trial_cpu_s == reproduce.TRIAL_COSTS["quick"].epoch_s * make_config("quick").epochs
    paper = reproduce.plan("paper", tmp_path, workers=4)
    states = [reproduce.progress(s, "paper") for s in paper]
    assert reproduce.status_line(0, paper, states, "paper", 4).endswith("ETA unknown (no measured cost of a paper trial)")


def test_the_eta_says_when_its_costs_were_measured_on_another_cpu(tmp_path):
    steps = reproduce.plan("quick", tmp_path, workers=4)
    here = [reproduce.Progress(0, (100.0,), frozenset({cpu_name()}))] * len(steps)
    assert "measured on other" not in reproduce.status_line(0, steps, here, "quick", workers=4)
    for other in ("Some Other CPU (AVX2)", reproduce.UNRECORDED):
        states = [reproduce.Progress(0, (100.0,), frozenset({cpu_name(), other}))] + here[1:]
        line = reproduce.status_line(0, steps, states, "quick", workers=4)
        assert line.endswith(f", from costs measured on other or unrecorded CPUs (this one: {cpu_name()})"), line
        # a finished step's costs are not in the ETA, so neither is its CPU
        finished = [reproduce.Progress(steps[0].trials, (100.0,), frozenset({other}))] + here[1:]
        assert "measured on other" not in reproduce.status_line(0, steps, finished, "quick", workers=4)
