import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from rig import trainer as trainer_module
from rig.config import make_config
from rig.run_dir import RunWriter
from rig.trainer import NonFiniteLossError, train

TIMING = {"explore_s", "update_s", "eval_s", "vae_s", "wall_s"}


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "rig_autotune", *args], capture_output=True, text=True, cwd=cwd)


def read_rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_same_seed_same_epochs_csv(tmp_path):
    for name in ("a", "b"):
        result = run_cli("train", "--profile", "smoke", "--seed", "3", "--out", str(tmp_path / name), "--quiet")
        assert result.returncode == 0, result.stderr
    a, b = read_rows(tmp_path / "a" / "epochs.csv"), read_rows(tmp_path / "b" / "epochs.csv")
    assert len(a) == 3
    assert [{k: v for k, v in r.items() if k not in TIMING} for r in a] == \
           [{k: v for k, v in r.items() if k not in TIMING} for r in b]
    c = tmp_path / "c"
    assert run_cli("train", "--profile", "smoke", "--seed", "4", "--out", str(c), "--quiet").returncode == 0
    assert read_rows(c / "epochs.csv")[0]["neg_elbo"] != a[0]["neg_elbo"]


def test_run_folder_contents(tmp_path):
    result = run_cli("train", "--profile", "smoke", "--mode", "fixed", "--n-e", "60", "--n-b", "3000",
                     "--n-theta", "20", "--out", str(tmp_path), "--quiet")
    assert result.returncode == 0, result.stderr
    assert "profile smoke" in result.stderr  # the profile's values are printed with every run
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["mode"] == "fixed" and config["n_e"] == 60 and config["profile"] == "smoke"
    rows = read_rows(tmp_path / "epochs.csv")
    required = ["epoch", "n_e", "n_b", "n_theta", "neg_elbo", "kl", "recon", "image_distance", "latent_distance",
                "goal_distance", "success", "env_steps", "grad_updates", "buffer_size", "buffer_bytes", "wall_s"]
    assert all(key in rows[0] for key in required)
    assert [int(r["n_e"]) for r in rows] == [60] * 3 and [int(r["n_theta"]) for r in rows] == [20] * 3
    assert [int(r["env_steps"]) for r in rows] == [60, 120, 180]
    assert all(int(r["buffer_size"]) <= 3000 for r in rows)
    trajectories = np.load(tmp_path / "trajectories.npz")
    assert trajectories["positions"].shape == (3, 2, 51, 2)  # epochs, eval episodes, l + 1 steps, xy
    assert trajectories["goal_positions"].shape == (3, 2, 2)


def test_autotune_follows_the_previous_epochs_elbo():
    config = make_config("smoke", mode="autotune", xi=0.01, epochs=4)
    result = train(config)
    epochs = result.epochs
    assert (epochs[0].n_e, epochs[0].n_b, epochs[0].n_theta) == (config.n_e, config.n_b, config.n_theta)
    for previous, current in zip(epochs, epochs[1:]):
        expected = min(max(int(config.xi * previous.neg_elbo), config.n_min), config.n_max)
        expected_b = min(max(int(config.xi * previous.neg_elbo * 50), config.n_b_min), config.n_b_max)
        assert current.n_e == current.n_theta == expected
        assert current.n_b == expected_b
        assert current.buffer_size <= max(current.n_b, 50)
    assert len({e.n_e for e in epochs[1:]}) > 1  # really driven by the measurement
    for e in epochs:
        assert e.neg_elbo == pytest.approx(e.recon + config.beta * e.kl, rel=1e-4)


def test_nan_loss_names_epoch_and_loss_and_keeps_written_epochs(tmp_path, monkeypatch):
    real = trainer_module._finetune_vae

    def poisoned(vae_trainer, buffer, config, epoch):
        if epoch == 1:
            vae_trainer.vae.fc_mu.bias.data.fill_(float("nan"))
        return real(vae_trainer, buffer, config, epoch)

    monkeypatch.setattr(trainer_module, "_finetune_vae", poisoned)
    config = make_config("smoke")
    writer = RunWriter(tmp_path, config)
    with pytest.raises(NonFiniteLossError, match="epoch 1: the VAE loss is nan"):
        train(config, writer)
    assert len(read_rows(tmp_path / "epochs.csv")) == 1  # epoch 0 kept


@pytest.mark.parametrize("args,message", [
    (["--env", "nope"], "unknown env"),
    (["--profile", "huge"], "unknown profile"),
    (["--xi", "0"], "xi must be > 0"),
    (["--xi", "-2"], "xi must be > 0"),
    (["--mode", "fixed", "--n-e", "0"], "n_e must be >= 1"),
    (["--mode", "fixed", "--n-theta", "-5"], "n_theta must be >= 1"),
    (["--mode", "fixed", "--n-b", "0"], "n_b"),
    (["--out", "/proc/no/such/dir"], "cannot write to --out"),
    (["--bogus"], "unrecognized arguments"),
])
def test_bad_input_is_one_line_and_exit_2(args, message, tmp_path):
    extra = [] if "--out" in args else ["--out", str(tmp_path / "run")]
    result = run_cli("train", "--profile", "smoke", *args, *extra)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]


def test_help_explains():
    result = run_cli("train", "--help")
    assert result.returncode == 0 and "--xi" in result.stdout and "epochs.csv" in result.stdout


def test_nav_curriculum_switches_unannounced(tmp_path):
    result = run_cli("train", "--env", "nav-curriculum", "--profile", "smoke", "--epochs", "7", "--out", str(tmp_path),
                     "--quiet")
    assert result.returncode == 0, result.stderr
    # smoke scales the switch epochs 50 and 100 by its epoch scale 0.06
    assert [r["env"] for r in read_rows(tmp_path / "epochs.csv")] == ["nowall"] * 3 + ["multiwall"] * 3 + ["multicolor"]


@pytest.mark.parametrize("env,epochs,stages", [("push", 2, ["push"] * 2),
                                               ("robot-curriculum", 13, ["reach"] * 6 + ["push"] * 6 + ["multipush"])])
def test_robot_training_runs(env, epochs, stages, tmp_path):
    result = run_cli("train", "--env", env, "--profile", "smoke", "--epochs", str(epochs), "--out", str(tmp_path),
                     "--quiet")
    assert result.returncode == 0, result.stderr
    rows = read_rows(tmp_path / "epochs.csv")
    assert [r["env"] for r in rows] == stages
    trajectories = np.load(tmp_path / "trajectories.npz")
    assert trajectories["positions"].shape == (epochs, 2, 51, 2)  # end-effector xy per eval step
