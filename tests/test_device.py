"""The device plumbing on the CPU (every machine), and the worker-to-GPU assignment (pure)."""

import csv
import subprocess
import sys

import pytest
import torch

from harness.devices import WorkerDevice, assign, describe, visible_gpus
from rig import device
from rig.config import make_config

NO_CUDA = not torch.cuda.is_available()


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "rig_autotune", *args], capture_output=True, text=True)


@pytest.mark.skipif(not NO_CUDA, reason="checks the machines without CUDA")
def test_auto_is_the_cpu_without_cuda_and_cuda_is_refused():
    assert device.resolve("auto") == "cpu" and device.resolve("cpu") == "cpu"
    for name in ("cuda", "cuda:0"):
        with pytest.raises(ValueError, match="sees no CUDA device"):
            device.resolve(name)


def test_bad_device_names_are_refused():
    for name in ("gpu", "cuda:", "cuda:x", "CPU"):
        with pytest.raises(ValueError, match="must be auto, cpu, cuda or cuda:N"):
            device.resolve(name)
    with pytest.raises(ValueError, match="device must be cpu or cuda:N"):
        make_config("smoke", device="auto")  # a config records the device a run took, never auto
    assert make_config("smoke", device="cuda:1").device == "cuda:1"  # a stored config loads anywhere


def test_frames_fit_from_the_buffers_largest_capacity():
    fixed = make_config("paper", mode="fixed")
    # 300,000 transitions plus one trajectory over, 51 frames per 50 transitions, 6912 bytes each
    assert device.max_frame_bytes(fixed) == 300_050 * 51 // 50 * 6912
    assert device.max_frame_bytes(make_config("paper", mode="fixed", n_b=1000)) == 1050 * 51 // 50 * 6912
    assert device.max_frame_bytes(make_config("paper", mode="autotune", n_b=1000)) == device.max_frame_bytes(fixed)
    assert device.frames_device(make_config("smoke")) == torch.device("cpu")
    assert device.describe(make_config("smoke")).startswith("device: cpu (")


@pytest.mark.skipif(not NO_CUDA, reason="checks the machines without CUDA")
def test_cli_device_cuda_without_cuda_is_one_line_exit_2(tmp_path):
    for args, name in ((("train", "--profile", "smoke", "--out", str(tmp_path / "run")), "cuda"),
                       (("calibrate", "--profile", "smoke"), "cuda:0"),
                       (("study", "--profile", "smoke", "--db", str(tmp_path / "s.db")), "cuda"),
                       (("train", "--profile", "smoke", "--out", str(tmp_path / "run")), "tpu")):
        result = run_cli(*args, "--device", name)
        assert result.returncode == 2, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1 and "--device" in result.stderr
    assert not list(tmp_path.iterdir())  # nothing was created


def test_explicit_cpu_and_auto_here_give_the_same_epochs(tmp_path):
    """--device cpu takes the same code path as the default; both print the device they took."""
    rows = []
    for name, extra in (("cpu", ("--device", "cpu")), ("default", ())):
        result = run_cli("train", "--profile", "smoke", "--epochs", "2", "--seed", "5", "--quiet",
                         "--out", str(tmp_path / name), *extra)
        assert result.returncode == 0, result.stderr
        assert ("device: cpu (" in result.stderr) == (NO_CUDA or name == "cpu")
        with open(tmp_path / name / "epochs.csv") as f:
            rows.append([{k: v for k, v in r.items() if not k.endswith("_s")} for r in csv.DictReader(f)])
    if NO_CUDA:
        assert rows[0] == rows[1]


def test_workers_take_their_own_gpu_while_there_are_enough_else_share():
    cpu = WorkerDevice("cpu", None)
    assert assign("cpu", 3, ["0", "1"]) == [cpu] * 3 and assign("auto", 2, []) == [cpu] * 2
    assert [d.gpu for d in assign("auto", 2, ["0", "1", "2"])] == ["0", "1"]
    shared = assign("cuda", 4, ["0", "1"])
    assert [d.gpu for d in shared] == ["0", "1", "0", "1"] and {d.device for d in shared} == {"cuda:0"}
    assert [d.gpu for d in assign("cuda:1", 3, ["0", "1"])] == ["1"] * 3
    assert shared[1].environ == {"CUDA_VISIBLE_DEVICES": "1"} and cpu.environ == {}
    assert describe([cpu] * 2) == "on the CPU"
    assert describe(shared) == "on CUDA_VISIBLE_DEVICES 0 1 0 1 (worker 0 first, shared)"
    assert describe(assign("cuda", 2, ["0", "1"])).endswith("(worker 0 first, one each)")
    with pytest.raises(ValueError, match="sees no CUDA device"):
        assign("cuda", 2, [])
    with pytest.raises(ValueError, match="sees 2 CUDA device"):
        assign("cuda:2", 2, ["0", "1"])
    with pytest.raises(ValueError, match="must be auto"):
        assign("gpu", 2, ["0"])


def test_gpus_are_named_as_the_parents_cuda_visible_devices_names_them():
    assert visible_gpus(2, {}) == ["0", "1"]
    assert visible_gpus(2, {"CUDA_VISIBLE_DEVICES": "3, 5"}) == ["3", "5"]
    assert visible_gpus(1, {"CUDA_VISIBLE_DEVICES": "GPU-ab12,7"}) == ["GPU-ab12"]  # torch stops at a bad entry
    assert visible_gpus(0, {"CUDA_VISIBLE_DEVICES": ""}) == []


@pytest.mark.skipif(not torch.__version__.endswith("+cpu"), reason="a CUDA build: torch counts the GPUs")
def test_a_studys_parent_finds_its_workers_devices_without_importing_a_cpu_build_of_torch():
    # The parent trains nothing: importing torch would cost it 2-3 CPU-s, in every study and confirmation.
    code = ("import sys; from harness.devices import for_workers; "
            "print(*[d.device for d in for_workers('auto', 2)], 'torch' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.stdout.split() == ["cpu", "cpu", "False"], result.stderr[-2000:]
