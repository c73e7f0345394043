"""A user's own env, as docs/environments.md shows it (issue 44): its 30-line env module, read out of the page,
trains, is studied and is reported on from a folder of its own with nothing edited in the package; an env that
lacks a part of the goal interface is refused in one line before anything is written."""

import os
import re
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from studyrun import ROOT, tree

PAGE = ROOT / "docs" / "environments.md"
COMMAND = Path(sys.executable).parent / "rig-autotune"
"""the console script, as a user runs it: unlike `python -m`, it puts no folder of theirs on the import path"""


def section() -> str:
    return PAGE.read_text().split("\n## Your own env", 1)[1].split("\n## ", 1)[0]


def env_source() -> str:
    return re.search(r"```python\n(.*?)```", section(), re.S).group(1)


def commands() -> list[str]:
    block = re.search(r"```bash\n(.*?)```", section(), re.S).group(1)
    return [line.split("#")[0].strip() for line in block.splitlines() if line.split("#")[0].strip()]


def run(folder, *args, timeout=600):
    env = {**os.environ, "PATH": f"{COMMAND.parent}{os.pathsep}{os.environ['PATH']}", "PYTHONDONTWRITEBYTECODE": "1"}
    env.pop("PYTHONPATH", None)
    return subprocess.run([*args], cwd=folder, env=env, capture_output=True, text=True, timeout=timeout)


def test_the_page_shows_a_30_line_env_and_the_commands_from_it_to_a_report():
    assert len(env_source().splitlines()) <= 35
    assert [c.split()[:2] for c in commands()] == [["rig-autotune", "train"], ["rig-autotune", "study"],
                                                   ["rig-autotune", "report"]]


def test_the_pages_env_trains_is_studied_and_reported_on_from_its_own_folder(tmp_path):
    """The page's commands as they stand (smoke, 2 trials), in a folder that also holds an empty studies/, which
    `python -m` there would take for the package."""
    (tmp_path / "myenv.py").write_text(env_source())
    (tmp_path / "studies").mkdir()
    for command in commands():
        result = run(tmp_path, "bash", "-c", command)
        assert result.returncode == 0, (command, (result.stdout + result.stderr)[-3000:])
    run_dir = tmp_path / "runs" / "square"
    assert {"config.json", "epochs.csv", "trajectories.npz"} <= {p.name for p in run_dir.iterdir()}
    assert np.load(run_dir / "trajectories.npz")["positions"].shape[-1] == 2
    with sqlite3.connect(tmp_path / "myenv-SquareReach-v0.db") as db:
        names = {name for (name,) in db.execute("SELECT study_name FROM studies")}
        complete = db.execute("SELECT COUNT(*) FROM trials WHERE state = 'COMPLETE'").fetchone()[0]
    assert names == {"myenv-SquareReach-v0-fixed-smoke", "myenv-SquareReach-v0-autotune-smoke"} and complete == 4
    report = (tmp_path / "REPORT.md").read_text()
    assert "myenv-SquareReach-v0-fixed-smoke history" in report
    assert list((tmp_path / "figures").glob("optuna-history-myenv-SquareReach-v0-*-smoke.png"))


LACKING = {
    "Discrete": ("    action_space = gym.spaces.Discrete(4)\n",
                 "a Box action space of shape (n,) in [-1, 1] (it has Discrete(4))"),
    "Wide": ("    action_space = gym.spaces.Box(-2.0, 2.0, (2,), np.float32)\n",
             "a Box action space of shape (n,) in [-1, 1] (it has Box(-2.0, 2.0, (2,), float32))"),
    "Big": ("    observation_space = gym.spaces.Box(0, 255, (64, 64, 3), np.uint8)\n",
            "48x48x3 uint8 observations (it has Box (64, 64, 3) uint8)"),
    "NoSuccess": ("    def _info(self):\n        return {k: v for k, v in super()._info().items() if k != 'success'}\n",
                  "info['success'] at every step"),
    "Position3": ("    def _info(self):\n        return {**super()._info(), 'position': np.zeros(3)}\n",
                  "info['position'] and info['goal_position'] vectors of one length >= 2 "
                  "(they have shapes (3,), (2,))"),
}


@pytest.mark.parametrize("name", LACKING)
@pytest.mark.parametrize("command", ["train", "study"])
def test_an_env_that_lacks_a_part_of_the_interface_is_one_line_exit_2_and_nothing_written(tmp_path, name, command):
    body, message = LACKING[name]
    (tmp_path / "badenv.py").write_text(f"{env_source()}\n\nclass {name}(SquareReach):\n{body}\n\n"
                                        f"gym.register('{name}-v0', entry_point={name})\n")
    before = tree(tmp_path)
    result = run(tmp_path, str(COMMAND), command, "--env", f"badenv:{name}-v0", "--profile", "smoke", timeout=120)
    assert result.returncode == 2
    assert result.stderr == f"rig-autotune: error: env 'badenv:{name}-v0' lacks the goal interface: {message}\n"
    assert tree(tmp_path) == before


@pytest.mark.parametrize("env, message", [
    ("nosuch:Reach-v0", "env 'nosuch:Reach-v0': cannot import module 'nosuch': ModuleNotFoundError: No module named "
                        "'nosuch'"),
    ("myenv:Nope-v0", "env 'myenv:Nope-v0': importing myenv registered no gymnasium id 'Nope-v0'"),
])
def test_a_module_that_does_not_import_or_register_the_id_is_one_line(tmp_path, env, message):
    (tmp_path / "myenv.py").write_text(env_source())
    before = tree(tmp_path)
    result = run(tmp_path, str(COMMAND), "train", "--env", env, timeout=120)
    assert (result.returncode, result.stderr) == (2, f"rig-autotune: error: {message}\n")
    assert tree(tmp_path) == before
