"""Which torch device a run uses, and where its replay frames live.

`resolve("auto")` takes the first CUDA device when torch sees one, else the CPU; configs record the
resolved name (`cpu` or `cuda:N`), never `auto`, so a config means the same run on every machine.
On CUDA the VAE, SAC and the buffer's latents, actions, goals and rewards live on the device; the
frames too while they fit (`frames_device`), else they stay in host memory and a batch of them is
copied over when the VAE needs it.
"""

from __future__ import annotations

import math
import platform

import torch

from rig.config import TrainConfig, check_device_name
from rig.conventions import IMAGE_SHAPE

FRAME_ROOM = 2.5
"""peak bytes of the frame store per live byte: it grows by half again as much, old and new side by side"""
FRAME_BYTES = math.prod(IMAGE_SHAPE)
"""one stored uint8 frame"""
FRAME_SHARE = 0.5
"""the frames go on the device while their peak takes at most this share of its free memory"""


def resolve(name: str) -> str:
    """`auto`, `cpu`, `cuda` or `cuda:N` -> `cpu` or `cuda:N` that torch can use; ValueError (one line) if not."""
    check_device_name(name)
    count = torch.cuda.device_count()
    if name == "auto":
        return "cuda:0" if count else "cpu"
    if name == "cpu":
        return name
    if not count:
        raise ValueError(f"--device {name}: torch {torch.__version__} sees no CUDA device "
                         f"(a CPU build, or no driver; the README's 'GPU' section says how to get the CUDA build)")
    index = int(name.partition(":")[2] or 0)
    if index >= count:
        raise ValueError(f"--device {name}: torch sees {count} CUDA device(s), cuda:0 to cuda:{count - 1}")
    return f"cuda:{index}"


def max_frame_bytes(config: TrainConfig) -> int:
    """Bytes of the most frames the buffer can hold: its largest capacity in transitions, one frame
    more per trajectory, and one trajectory over capacity before the trim."""
    transitions = (config.n_b_max if config.mode == "autotune" else config.n_b) + config.max_path_length
    return transitions * (config.max_path_length + 1) // config.max_path_length * FRAME_BYTES


def frames_device(config: TrainConfig) -> torch.device:
    """The config's device for the frames when their peak fits in FRAME_SHARE of its free memory, else the CPU."""
    device = torch.device(config.device)
    if device.type != "cuda":
        return device
    free, _ = torch.cuda.mem_get_info(device)
    return device if FRAME_ROOM * max_frame_bytes(config) <= FRAME_SHARE * free else torch.device("cpu")


def describe(config: TrainConfig) -> str:
    """One line for the start of a run: the device it took and where the frames live."""
    if config.device == "cpu":
        cuda = "CUDA device(s) unused" if torch.cuda.device_count() else "torch sees no CUDA device"
        return f"device: cpu ({cuda})"
    device = torch.device(config.device)
    free, total = torch.cuda.mem_get_info(device)
    frames = frames_device(config)
    peak = FRAME_ROOM * max_frame_bytes(config)
    where = "on the device" if frames == device else "in host memory (too large for the device)"
    return (f"device: {config.device} ({torch.cuda.get_device_name(device)}, {free / 2**30:.0f} of "
            f"{total / 2**30:.0f} GiB free); replay frames {where}, up to {peak / 2**30:.1f} GiB")


def cpu_name() -> str:
    """The CPU's model name, family and model, and its widest vector extension (Mesa's llvmpipe and OpenBLAS
    use it). The family and model tell apart what virtual machines name alike: two machines, each "AMD EPYC"
    with AVX2, ran the same quick trial in 109 and 262 CPU-s (the slower one family 23 model 1, a Zen 1)."""
    try:
        with open("/proc/cpuinfo") as info:
            lines = info.read().splitlines()
    except OSError:
        return platform.processor() or "unknown CPU"

    def field(name: str) -> str | None:
        return next((line.split(":", 1)[1].strip() for line in lines if line.split(":", 1)[0].strip() == name), None)

    flags = (field("flags") or "").split()
    simd = next((name for flag, name in (("avx512f", "AVX-512"), ("avx2", "AVX2"), ("avx", "AVX")) if flag in flags),
                "no AVX")
    family, model = field("cpu family"), field("model")
    where = f"family {family} model {model}, " if family and model else ""
    return f"{field('model name') or 'unknown CPU'} ({where}{simd})"
