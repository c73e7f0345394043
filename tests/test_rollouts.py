"""What a run shows of itself (issue 42): the evaluation recorded at its video epochs without changing a number of
the run, its run folder's videos, goal strips and TensorBoard events (read back by TensorBoard's own reader), and
`rig-autotune enjoy` replaying a finished run."""

import dataclasses

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from rig.config import make_config
from rig.conventions import image_distance
from rig.run_dir import RunWriter
from rig.tensorboard_log import STRIP_TAG, TAGS, VIDEO_TAG
from rig.trainer import EpochStats, train
from rig.video import frame_count, read_image, strip_images, strip_name, video_name
from rig_autotune import cli
from studyrun import TIMING, read_rows

RECORDED = make_config("smoke", seed=3, video_epochs=(0, -1), video_episodes=2)
"""a smoke run recorded at its first and last epochs, two episodes each"""
STEPS = RECORDED.max_path_length + 1
SIDE = 48


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """RECORDED's run folder and epochs."""
    out = tmp_path_factory.mktemp("recorded")
    writer = RunWriter(out, RECORDED)
    result = train(RECORDED, writer, weights=writer.weights)
    writer.finished()
    return out, result.epochs


def test_recording_changes_no_number_of_the_run(recorded):
    _, epochs = recorded
    bare = train(dataclasses.replace(RECORDED, video_epochs=())).epochs
    assert [{k: v for k, v in e.row().items() if k not in TIMING} for e in bare] == \
           [{k: v for k, v in e.row().items() if k not in TIMING} for e in epochs]
    assert all(np.array_equal(a.positions, b.positions) for a, b in zip(bare, epochs))
    assert [e.rollouts is not None for e in epochs] == [True, False, True] and all(e.rollouts is None for e in bare)


def test_a_video_epoch_records_observation_goal_and_reconstruction(recorded):
    _, epochs = recorded
    for stats in (epochs[0], epochs[2]):
        frames, finals = stats.rollouts.frames, stats.rollouts.finals
        assert frames.shape == (2, STEPS, 3, SIDE, SIDE, 3) and frames.dtype == np.uint8
        assert finals.shape == (RECORDED.eval_episodes, 2, SIDE, SIDE, 3)
        # the recorded episodes end in their final images; the goal stays; the reconstruction is the VAE's own
        assert np.array_equal(frames[:, -1, :2], finals[:2])
        assert all(np.array_equal(episode[:, 1], np.broadcast_to(episode[0, 1], episode[:, 1].shape))
                   for episode in frames)
        assert not np.array_equal(frames[:, :, 2], frames[:, :, 0])
        assert np.mean([image_distance(*pair) for pair in finals]) == pytest.approx(stats.image_distance, rel=1e-6)


def test_the_run_folder_holds_each_video_and_goal_strip(recorded):
    out, epochs = recorded
    for stats in (epochs[0], epochs[2]):
        assert frame_count((out / video_name(stats.epoch)).read_bytes()) == 2 * STEPS
        finals, goals = strip_images(read_image((out / strip_name(stats.epoch)).read_bytes()), SIDE)
        assert np.array_equal(finals, stats.rollouts.finals[:, 0]) and np.array_equal(goals, stats.rollouts.finals[:, 1])
    assert not (out / video_name(1)).exists()


def test_every_number_of_an_epoch_has_a_tensorboard_tag():
    stats = EpochStats.__dataclass_fields__
    numbers = {name for name, f in stats.items() if f.compare} - {"epoch", "env"}
    assert set(TAGS) == numbers and len(set(TAGS.values())) == len(TAGS)


def events(folder) -> EventAccumulator:
    accumulator = EventAccumulator(str(folder), size_guidance={"scalars": 0, "images": 0})
    accumulator.Reload()
    return accumulator


def test_tensorboard_reads_back_every_scalar_video_and_strip_of_the_run(recorded):
    out, epochs = recorded
    board = events(out)
    assert set(board.Tags()["scalars"]) == set(TAGS.values())
    rows = read_rows(out / "epochs.csv")
    for name, tag in TAGS.items():
        scalars = board.Scalars(tag)
        assert [s.step for s in scalars] == [0, 1, 2]
        np.testing.assert_allclose([s.value for s in scalars], [float(r[name]) for r in rows], rtol=1e-6)
    videos, strips = board.Images(VIDEO_TAG), board.Images(STRIP_TAG)
    assert [v.step for v in videos] == [s.step for s in strips] == [0, 2]
    assert all(frame_count(v.encoded_image_string) == 2 * STEPS for v in videos)
    assert np.array_equal(read_image(strips[1].encoded_image_string),
                          read_image((out / strip_name(2)).read_bytes()))
    # a resumed run's writer is handed the earlier epochs again: they replace its events, never doubled
    again = RunWriter(out, RECORDED, epochs[:2])
    again.board.close()
    assert len(list(out.glob("events.out.tfevents.*"))) == 1
    assert [s.step for s in events(out).Scalars(TAGS["image_distance"])] == [0, 1]


def test_train_records_the_epochs_it_is_told_or_none(tmp_path):
    cli.main(["train", "--profile", "smoke", "--epochs", "2", "--video-epochs", "--out", str(tmp_path), "--quiet"])
    assert not list(tmp_path.glob("*.webp")) and not list(tmp_path.glob("*.png"))
    assert list(tmp_path.glob("events.out.tfevents.*"))  # the scalars are always written
    cli.main(["train", "--profile", "smoke", "--epochs", "2", "--video-epochs", "0", "--video-episodes", "2",
              "--out", str(tmp_path), "--quiet", "--overwrite"])
    assert [p.name for p in tmp_path.glob("*.webp")] == [video_name(0)]
    assert frame_count((tmp_path / video_name(0)).read_bytes()) == 2 * STEPS


def test_enjoy_replays_a_finished_run_on_its_env_and_another(recorded, tmp_path, monkeypatch, capsys):
    out, epochs = recorded
    monkeypatch.chdir(tmp_path)
    cli.main(["enjoy", str(out), "--episodes", "3"])
    printed = capsys.readouterr()
    video = tmp_path / f"enjoy-{out.name}-nowall.webp"
    assert frame_count(video.read_bytes()) == 3 * STEPS
    lines = printed.out.splitlines()
    assert lines[0].endswith("3 epochs of nowall; 3 episodes on nowall, seed 0")
    assert [line.split(":")[0] for line in lines[1:]] == ["episode 0", "episode 1", "episode 2", "mean"]
    assert f"wrote {video.name}" in printed.err
    cli.main(["enjoy", str(out), "--episodes", "1", "--env", "multiwall", "--out", str(tmp_path / "transfer.webp")])
    assert "1 episodes on multiwall" in capsys.readouterr().out
    assert frame_count((tmp_path / "transfer.webp").read_bytes()) == STEPS


@pytest.mark.parametrize("args, message", [
    (["{run}", "--study", "s"], "give a run folder (RUN) or --study, one of them"),
    (["{run}", "--trial", "1"], "--trial N (N >= 0) names a trial of --study"),
    (["{run}", "--env", "nav-curriculum"], "--env nav-curriculum is a curriculum; give one of its envs"),
    (["{tmp}"], "holds no weights.pt: not a run folder, or its run has not finished"),
    (["{run}", "--env", "reach"], "the run's policy does not act in reach: its actions have shape (3,)"),
])
def test_enjoy_refuses_bad_input_in_one_line_and_writes_nothing(recorded, tmp_path, monkeypatch, capsys, args,
                                                                message):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stop:
        cli.main(["enjoy", *[a.format(run=recorded[0], tmp=tmp_path) for a in args]])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []
