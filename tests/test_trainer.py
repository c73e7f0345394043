import json
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest
import torch

from rig import trainer as trainer_module
from rig.buffer import LatentReplayBuffer
from rig.checkpoint import FORMAT, CheckpointError, load_weights
from rig.config import make_config
from rig.envs import make_env
from rig.conventions import image_distance
from rig.run_dir import RunWriter
from rig.sac import SAC
from rig.trainer import NonFiniteLossError, train
from rig.vae import ConvVAE, VAETrainer
from rig_autotune import cli
from studyrun import TIMING, read_rows, tree


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "rig_autotune", *args], capture_output=True, text=True, cwd=cwd)


def train_here(*args):
    """`rig-autotune train` in this process: where a test is about the run, not the process, it saves the ~6 CPU-s
    of a new process's torch and its first optimizer (which imports torch._dynamo)."""
    cli.main(["train", *args])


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


def test_run_folder_contents(tmp_path, capsys):
    train_here("--profile", "smoke", "--mode", "fixed", "--n-e", "60", "--n-b", "3000", "--n-theta", "20",
               "--out", str(tmp_path), "--quiet")
    assert "profile smoke" in capsys.readouterr().err  # the profile's values are printed with every run
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["mode"] == "fixed" and config["n_e"] == 60 and config["profile"] == "smoke"
    assert config["elbo_convention"] == "reference" and config["beta"] == 20.0
    rows = read_rows(tmp_path / "epochs.csv")
    required = ["epoch", "n_e", "n_b", "n_theta", "neg_elbo", "kl", "recon", "sse", "neg_elbo_reference",
                "neg_elbo_per_image", "image_distance", "latent_distance", "goal_distance", "hand_distance",
                "puck_distance", "success", "env_steps", "grad_updates", "buffer_size", "buffer_bytes", "wall_s"]
    assert all(key in rows[0] for key in required)
    assert [int(r["n_e"]) for r in rows] == [60] * 3 and [int(r["n_theta"]) for r in rows] == [20] * 3
    assert [int(r["env_steps"]) for r in rows] == [60, 120, 180]
    assert all(int(r["buffer_size"]) <= 3000 for r in rows)
    trajectories = np.load(tmp_path / "trajectories.npz")
    assert trajectories["positions"].shape == (3, 2, 51, 2)  # epochs, eval episodes, l + 1 steps, xy
    assert trajectories["goal_positions"].shape == (3, 2, 2)


def test_a_finished_run_keeps_its_networks_and_no_checkpoint(tmp_path):
    train_here("--profile", "smoke", "--out", str(tmp_path), "--quiet")
    names = sorted(p.name for p in tmp_path.iterdir())
    assert [n for n in names if not n.startswith("events.out.tfevents.")] == \
           ["config.json", "epochs.csv", "goals-epoch-2.png", "trajectories.npz", "video-epoch-2.webp", "weights.pt"]
    weights = load_weights(tmp_path / "weights.pt")
    assert json.loads(json.dumps(weights.config)) == json.loads((tmp_path / "config.json").read_text())
    assert weights.epochs_done == 3
    vae = ConvVAE(weights.config["latent_dim"])
    vae.load_state_dict(weights.vae)  # the networks load into the modules the run trained
    sac = trainer_module.new_sac(make_config("smoke"), action_dim=2)
    for name in ("policy", "q", "q_target"):
        getattr(sac, name).load_state_dict(getattr(weights, name))
    torch.save({"format": 1, "config": {}}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match=f"is not a rig weights file of format {FORMAT}"):
        load_weights(tmp_path / "other.pt")


FINISHED = "--out '{out}' holds a finished run; --resume continues a stopped run of the same settings, --overwrite " \
           "replaces it"


@pytest.mark.parametrize("args, message", [
    ([], FINISHED),
    (["--seed", "7"], FINISHED),
    (["--resume"], "--resume: '{out}' holds a finished run; nothing to continue"),
    (["--resume", "--overwrite"], "--resume continues the run in --out, --overwrite replaces it: give one of them"),
])
def test_a_folder_that_holds_a_run_is_refused_in_one_line_and_left_as_it_was(finished_run, args, message):
    before = tree(finished_run)
    result = run_cli("train", "--profile", "smoke", "--out", str(finished_run), "--quiet", *args)
    assert (result.returncode, result.stderr) == (2, f"rig-autotune: error: {message.format(out=finished_run)}\n")
    assert tree(finished_run) == before


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("finished")
    assert run_cli("train", "--profile", "smoke", "--out", str(out), "--quiet").returncode == 0
    return out


def test_overwrite_replaces_a_run(tmp_path):
    train_here("--profile", "smoke", "--epochs", "1", "--out", str(tmp_path), "--quiet")
    train_here("--profile", "smoke", "--epochs", "2", "--seed", "5", "--out", str(tmp_path), "--quiet", "--overwrite")
    assert [r["epoch"] for r in read_rows(tmp_path / "epochs.csv")] == ["0", "1"]
    assert load_weights(tmp_path / "weights.pt").config["seed"] == 5


def test_resume_continues_a_run_killed_mid_way_to_the_uninterrupted_runs_result(tmp_path):
    """kill -9 once 2 of 6 epochs are written, then --resume: the same epochs (but their timings), positions and
    final networks as a run never stopped, same seed, same CPU."""
    args = ["train", "--profile", "smoke", "--epochs", "6", "--seed", "3", "--quiet"]
    assert run_cli(*args, "--out", str(tmp_path / "whole")).returncode == 0
    cut = tmp_path / "cut"
    proc = subprocess.Popen([sys.executable, "-m", "rig_autotune", *args, "--out", str(cut)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while proc.poll() is None and len(read_rows(cut / "epochs.csv") if (cut / "epochs.csv").exists() else ()) < 2:
        time.sleep(0.01)
    proc.kill()
    proc.wait()
    assert (cut / "checkpoint.pt").exists() and not (cut / "weights.pt").exists()  # stopped mid-way
    again = run_cli(*args, "--out", str(cut))  # a rerun without --resume is refused, and says what to do
    assert again.returncode == 2 and "holds a run stopped after" in again.stderr and "--resume" in again.stderr
    other = run_cli("train", "--profile", "smoke", "--epochs", "6", "--seed", "4", "--quiet", "--out", str(cut),
                    "--resume")
    assert other.returncode == 2 and "holds a different run" in other.stderr and "seed 3, not 4" in other.stderr
    resumed = run_cli(*args, "--out", str(cut), "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert not (cut / "checkpoint.pt").exists()
    whole, parts = read_rows(tmp_path / "whole" / "epochs.csv"), read_rows(cut / "epochs.csv")
    assert len(parts) == 6
    assert [{k: v for k, v in r.items() if k not in TIMING} for r in whole] == \
           [{k: v for k, v in r.items() if k not in TIMING} for r in parts]
    with np.load(tmp_path / "whole" / "trajectories.npz") as a, np.load(cut / "trajectories.npz") as b:
        assert all(np.array_equal(a[key], b[key]) for key in ("positions", "goal_positions"))
    a, b = load_weights(tmp_path / "whole" / "weights.pt"), load_weights(cut / "weights.pt")
    for name in ("vae", "policy", "q", "q_target"):
        first, second = getattr(a, name), getattr(b, name)
        assert first.keys() == second.keys() and all(torch.equal(first[k], second[k]) for k in first)


def test_autotune_follows_the_previous_epochs_elbo():
    config = make_config("smoke", mode="autotune", xi=0.01, epochs=4)
    result = train(config)
    epochs = result.epochs
    assert (epochs[0].n_e, epochs[0].n_b, epochs[0].n_theta) == (config.n_e, config.n_b, config.n_theta)
    for previous, current in zip(epochs, epochs[1:]):
        scaled = config.xi * previous.neg_elbo * config.count_scale  # N = clip(xi * L * s)
        assert current.n_theta == min(max(int(scaled), config.n_min), config.n_max)
        assert current.n_e == min(max(1 + int(scaled), config.n_min), config.n_max)
        assert current.n_b == min(max(int(50 * scaled), config.n_b_min), config.n_b_max)
        assert current.buffer_size <= max(current.n_b, 50)
    assert len({e.n_e for e in epochs[1:]}) > 1  # really driven by the measurement
    for e in epochs:  # L in the reference's units: 128 * SSE + 20 * KL, and both other ways logged
        assert e.neg_elbo == pytest.approx(e.recon + config.beta * e.kl, rel=1e-4)
        assert e.recon == pytest.approx(128 * e.sse, rel=1e-5) and e.neg_elbo_reference == e.neg_elbo
        assert e.neg_elbo_per_image == pytest.approx(e.sse + config.beta * e.kl, rel=1e-5)
    assert result.pretrain == trainer_module.pretrain(config)  # the calibration sees the run's own L


def test_per_image_convention_drives_the_rule_in_its_units():
    config = make_config("smoke", mode="autotune", xi=1.0, epochs=2, elbo_convention="per-image", beta=5.0)
    first = train(config).epochs[0]
    assert first.neg_elbo == first.neg_elbo_per_image == pytest.approx(first.sse + 5.0 * first.kl, rel=1e-5)
    assert first.neg_elbo_reference == pytest.approx(128 * first.sse + 5.0 * first.kl, rel=1e-5)


def test_vae_fine_tunes_on_half_0_then_re_encodes_then_measures_half_1(monkeypatch):
    """Each epoch: k train steps on the buffer's half 0, every latent re-encoded by the tuned VAE, L on half 1."""
    events = []
    sample_frames, refresh = LatentReplayBuffer.sample_frames, LatentReplayBuffer.refresh_latents
    step, evaluate = VAETrainer.train_step, VAETrainer.evaluate

    def spy_sample(self, batch_size, half):
        frames = sample_frames(self, batch_size, half)
        events.append(("sample", half, id(frames), frames))  # holding the array keeps its id unique
        return frames

    def spy_step(self, frames, pretraining=False):
        if not pretraining:
            events.append(("train", id(frames)))
        return step(self, frames, pretraining)

    def spy_evaluate(self, batches):
        events.append(("evaluate", tuple(id(b) for b in batches)))
        return evaluate(self, batches)

    monkeypatch.setattr(LatentReplayBuffer, "sample_frames", spy_sample)
    monkeypatch.setattr(LatentReplayBuffer, "refresh_latents", lambda self, encode: (events.append(("refresh",)),
                                                                                      refresh(self, encode))[1])
    monkeypatch.setattr(VAETrainer, "train_step", spy_step)
    monkeypatch.setattr(VAETrainer, "evaluate", spy_evaluate)
    config = make_config("smoke", epochs=2)
    train(config)
    half_of = {e[2]: e[1] for e in events if e[0] == "sample"}
    kinds = [e[0] for e in events if e[0] != "sample"]
    per_epoch = ["train"] * config.vae_batches + ["refresh", "evaluate"]
    assert kinds[-2 * len(per_epoch):] == per_epoch * 2
    trained = [e[1] for e in events if e[0] == "train"]
    tested = [b for e in events if e[0] == "evaluate" and all(i in half_of for i in e[1]) for b in e[1]]
    assert {half_of[i] for i in trained} == {0} and {half_of[i] for i in tested} == {1}
    assert len(tested) == 2 * config.elbo_batches


def test_image_distance_is_the_l2_norm_over_values_in_0_1():
    a = np.zeros((48, 48, 3), np.uint8)
    b = a.copy()
    b[3, 4, 1] = 255
    assert image_distance(a, b) == pytest.approx(1.0)
    assert image_distance(a, np.full_like(a, 51)) == pytest.approx(0.2 * np.sqrt(6912), rel=1e-6)


def test_evaluation_goals_are_the_envs_goal_images():
    torch.manual_seed(0)
    given, goals = [], []

    class GoalSpy(gym.Wrapper):
        def reset(self, **kwargs):
            obs, info = super().reset(**kwargs)
            given.append(info["goal_image"].copy())
            return obs, info

    env = GoalSpy(make_env("nowall"))
    env.reset(seed=0)
    given.clear()
    vae, sac = ConvVAE(4), SAC(4, 2, (8,), policy_lr=0, q_lr=0, alpha_lr=0, gamma=0.99, tau=0.01)
    act = sac.act
    sac.act = lambda z_s, z_g, deterministic=False: (goals.append(z_g.clone()), act(z_s, z_g, deterministic))[1]
    trainer_module.evaluate(env, vae, sac, episodes=3, path_length=50)
    assert len(given) == 3 and len(goals) == 150
    for episode, goal_image in enumerate(given):  # every step of an episode aims at its goal image's latent
        expected = torch.from_numpy(vae.encode_mean(goal_image[None]))
        assert all(torch.equal(z_g, expected) for z_g in goals[50 * episode:50 * (episode + 1)])


class _EndsAfter10(gym.Wrapper):
    """nowall, terminated by the env after 10 steps (e.g. a robot that leaves its workspace)."""

    def reset(self, **kwargs):
        self.steps = 0
        return super().reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        self.steps += 1
        return obs, reward, terminated or self.steps == 10, truncated, info


if "test/EndsAfter10-v0" not in gym.registry:
    gym.register("test/EndsAfter10-v0", entry_point=lambda **kw: _EndsAfter10(make_env("nowall").unwrapped))


def test_an_env_that_terminates_ends_its_episodes_there_and_is_not_bootstrapped_through():
    env = make_env("test/EndsAfter10-v0")
    env.reset(seed=0)
    vae, sac = ConvVAE(4), SAC(4, 2, (8,), policy_lr=0, q_lr=0, alpha_lr=0, gamma=0.99, tau=0.01)
    buffer = LatentReplayBuffer(1000, (48, 48, 3), 2, 4, np.random.default_rng(0))
    trainer_module._explore(env, vae, sac, buffer, 35, np.random.default_rng(0))
    # three episodes end at their 10th step (terminal), the fourth is cut after 5 steps (not terminal)
    assert len(buffer) == 35 and len(buffer.frames) == 35 + 4
    np.testing.assert_array_equal(np.flatnonzero(buffer.terminal.view()), [9, 19, 29])
    evaluation = trainer_module.evaluate(env, vae, sac, episodes=2, path_length=50)
    assert evaluation.positions.shape == (2, 51, 2)
    assert np.all(evaluation.positions[:, 10:] == evaluation.positions[:, 10:11])  # stopped at step 10
    result = train(make_config("smoke", env="test/EndsAfter10-v0", epochs=2))
    assert len(result.epochs) == 2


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
    (["--profile", "huge"], "invalid choice: 'huge'"),
    (["--xi", "0"], "xi must be finite and > 0"),
    (["--xi", "-2"], "xi must be finite and > 0"),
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
    train_here("--env", "nav-curriculum", "--profile", "smoke", "--epochs", "7", "--out", str(tmp_path), "--quiet")
    # smoke scales the switch epochs 50 and 100 by its epoch scale 0.06
    assert [r["env"] for r in read_rows(tmp_path / "epochs.csv")] == ["nowall"] * 3 + ["multiwall"] * 3 + ["multicolor"]


@pytest.mark.parametrize("env,epochs,stages", [("push", 2, ["push"] * 2),
                                               ("robot-curriculum", 13, ["reach"] * 6 + ["push"] * 6 + ["multipush"])])
def test_robot_training_runs(env, epochs, stages, tmp_path):
    train_here("--env", env, "--profile", "smoke", "--epochs", str(epochs), "--out", str(tmp_path), "--quiet")
    rows = read_rows(tmp_path / "epochs.csv")
    assert [r["env"] for r in rows] == stages
    trajectories = np.load(tmp_path / "trajectories.npz")
    assert trajectories["positions"].shape == (epochs, 2, 51, 2)  # end-effector xy per eval step


@pytest.mark.parametrize("native", [True, False])
def test_bf16_runs_where_the_device_computes_it_natively_and_float32_with_a_note_elsewhere(native, tmp_path,
                                                                                           monkeypatch, capsys):
    from rig import precision

    monkeypatch.setattr(precision, "native", lambda device: native)
    train_here("--profile", "smoke", "--epochs", "1", "--bf16", "--device", "cpu", "--out", str(tmp_path), "--quiet")
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["sac_bf16"] is config["vae_bf16"] is native
    assert ("does not compute bfloat16 natively" in capsys.readouterr().err) is not native
