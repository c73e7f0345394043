"""Checkpoints (issue 12): a run stopped after any epoch and resumed from its checkpoint gives the
epochs an uninterrupted run with the same seed gives. "The same" means equal in every column of
epochs.csv except the timing columns (wall and CPU seconds, studyrun.TIMING), which differ
between any two runs, and equal evaluation positions."""

import pickle

import numpy as np
import pytest
import torch

from rig import checkpoint as checkpoint_module
from rig.checkpoint import FORMAT, CheckpointError, load
from rig.config import make_config
from rig.trainer import train
from studyrun import TIMING


class _Crash(Exception):
    pass


def crash_after(epoch):
    def callback(stats):
        if stats.epoch == epoch:
            raise _Crash

    return callback


def untimed(epochs):
    return [{k: v for k, v in e.row().items() if k not in TIMING} for e in epochs]


@pytest.mark.parametrize("env,epochs,crash", [
    ("nowall", 4, 1),
    ("nav-curriculum", 5, 2),  # resumed at epoch 3, where smoke's curriculum switches to multiwall
    ("reach", 2, 0),  # MuJoCo: the env's generator is all its state that carries across an epoch
])
def test_a_run_resumed_from_its_checkpoint_gives_the_uninterrupted_runs_epochs(tmp_path, env, epochs, crash):
    config = make_config("smoke", threads=1, env=env, epochs=epochs, seed=3)
    whole = train(config)
    path = tmp_path / "state.pt"
    with pytest.raises(_Crash):
        train(config, crash_after(crash), checkpoint=path)
    state = load(path)
    assert state.epochs_done == crash + 1  # saved before the callback saw the epoch
    seen = []
    resumed = train(config, seen.append, checkpoint=path, resume=state)
    assert [s.epoch for s in seen] == list(range(crash + 1, epochs))  # the callback sees the epochs run now
    assert untimed(resumed.epochs) == untimed(whole.epochs)
    for a, b in zip(whole.epochs, resumed.epochs):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.goal_positions, b.goal_positions)
    assert resumed.pretrain == whole.pretrain
    assert load(path).epochs_done == epochs


def test_the_counts_may_change_at_the_epoch_a_run_resumes(tmp_path):
    # What population-based training does: the next epochs run with perturbed N_e, N_b, N_theta.
    config = make_config("smoke", threads=1, mode="fixed", epochs=3)
    path = tmp_path / "state.pt"
    with pytest.raises(_Crash):
        train(config, crash_after(0), checkpoint=path)
    changed = make_config("smoke", threads=1, mode="fixed", epochs=3, n_e=70, n_b=500, n_theta=30)
    epochs = train(changed, resume=load(path)).epochs
    assert [(e.n_e, e.n_b, e.n_theta) for e in epochs] == [(50, 2000, 50)] + [(70, 500, 30)] * 2
    assert [e.env_steps for e in epochs] == [50, 120, 190] and epochs[-1].buffer_size <= 500


def test_a_scheduled_run_resumes_on_its_schedule_and_refuses_another(tmp_path):
    # A replayed PBT lineage (pbt-best) whose worker died: its retry resumes on the same schedule.
    schedule = ((50, 2000, 50), (70, 500, 30), (20, 800, 60))
    config = make_config("smoke", threads=1, mode="fixed", epochs=3, schedule=schedule)
    whole = train(config)
    assert [(e.n_e, e.n_b, e.n_theta) for e in whole.epochs] == list(schedule)
    path = tmp_path / "state.pt"
    with pytest.raises(_Crash):
        train(config, crash_after(0), checkpoint=path)
    assert untimed(train(config, resume=load(path)).epochs) == untimed(whole.epochs)
    other = make_config("smoke", threads=1, mode="fixed", epochs=3, schedule=(schedule[0],) * 3)
    with pytest.raises(CheckpointError, match="other settings: schedule"):
        train(other, resume=load(path))


def test_a_checkpoint_of_other_settings_is_refused_with_one_line(tmp_path):
    path = tmp_path / "state.pt"
    with pytest.raises(_Crash):
        train(make_config("smoke", threads=1, seed=1), crash_after(1), checkpoint=path)
    with pytest.raises(CheckpointError, match=r"other settings: seed 1, not 2$"):
        train(make_config("smoke", threads=1, seed=2), resume=load(path))
    with pytest.raises(CheckpointError, match="holds 2 epochs; this run has 1"):
        train(make_config("smoke", threads=1, seed=1, epochs=1), resume=load(path))


def test_a_checkpoint_saved_before_a_field_existed_resumes_with_its_default(tmp_path):
    config = make_config("smoke", threads=1, mode="fixed", epochs=2)
    path = tmp_path / "state.pt"
    with pytest.raises(_Crash):
        train(config, crash_after(0), checkpoint=path)
    state = load(path)
    del state.config["vae_bf16"]  # as saved by the code before the field was added
    assert [e.epoch for e in train(config, resume=state).epochs] == [0, 1]
    with pytest.raises(CheckpointError, match=r"other settings: vae_bf16 False, not True$"):
        train(make_config("smoke", threads=1, mode="fixed", epochs=2, vae_bf16=True), resume=state)


def saved_state(tmp_path):
    path = tmp_path / "state.pt"
    with pytest.raises(_Crash):
        train(make_config("smoke", threads=1, epochs=2), crash_after(0), checkpoint=path)
    return path


def test_a_truncated_or_foreign_file_gives_one_line(tmp_path):
    path = saved_state(tmp_path)
    data = path.read_bytes()
    bad = {"truncated": data[:len(data) // 2], "empty": b"", "garbage": b"not a checkpoint\n" * 100}
    for name, content in bad.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(CheckpointError, match=f"checkpoint '.*{name}' cannot be read: ") as raised:
            load(tmp_path / name)
        assert "\n" not in str(raised.value)
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")  # a readable file that is no checkpoint
    with pytest.raises(CheckpointError, match=f"not a rig checkpoint of format {FORMAT}"):
        load(tmp_path / "other.pt")


class _Payload:
    """What a malicious file would hold: an object that runs code when unpickled."""

    def __reduce__(self):
        return (exec, ("import pathlib; pathlib.Path('PWNED').write_text('')",))


def test_loading_never_unpickles_objects(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with open("evil.pt", "wb") as handle:
        torch.save({"format": 1, "config": _Payload()}, handle, pickle_module=pickle)
    with pytest.raises(CheckpointError, match="cannot be read: UnpicklingError"):
        load(tmp_path / "evil.pt")
    assert not (tmp_path / "PWNED").exists()


def test_a_write_that_dies_midway_leaves_the_previous_checkpoint(tmp_path, monkeypatch):
    path = saved_state(tmp_path)
    before = path.read_bytes()
    real = torch.save

    def dies(obj, handle, *args, **kwargs):
        handle.write(b"half a file")
        raise OSError("No space left on device")

    monkeypatch.setattr(checkpoint_module.torch, "save", dies)
    with pytest.raises(OSError):
        checkpoint_module.save(load(path), path)
    monkeypatch.setattr(checkpoint_module.torch, "save", real)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["state.pt"]


def test_delete_takes_the_temporaries_a_killed_writer_left(tmp_path):
    path = tmp_path / "trial-3.pt"
    for name in ("trial-3.pt", ".trial-3.pt.4242.tmp", "trial-30.pt", ".trial-30.pt.4242.tmp"):
        (tmp_path / name).write_bytes(b"x")
    checkpoint_module.delete(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".trial-30.pt.4242.tmp", "trial-30.pt"]
