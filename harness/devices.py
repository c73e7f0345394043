"""Which device each worker process trains on: its own GPU while there are enough, else GPUs shared in turn.

A worker on CUDA sees one GPU only (CUDA_VISIBLE_DEVICES in its environment) and trains on its cuda:0.
"""

from __future__ import annotations

import importlib.metadata
import os
from collections import Counter
from dataclasses import dataclass

from rig.config import check_device_name


@dataclass(frozen=True)
class WorkerDevice:
    device: str
    """the worker's --device: cpu, or cuda:0 of the one GPU it sees"""
    gpu: str | None
    """its CUDA_VISIBLE_DEVICES (a GPU as the parent's CUDA_VISIBLE_DEVICES names it); None on the CPU"""

    @property
    def environ(self) -> dict[str, str]:
        """What the worker's environment adds to the parent's."""
        return {} if self.gpu is None else {"CUDA_VISIBLE_DEVICES": self.gpu}


def visible_gpus(count: int, environ: dict[str, str]) -> list[str]:
    """The names of the `count` GPUs torch sees: the parent's CUDA_VISIBLE_DEVICES entries (indices or
    UUIDs) when it is set, else their indices."""
    listed = environ.get("CUDA_VISIBLE_DEVICES")
    names = [name.strip() for name in listed.split(",")] if listed is not None else [str(i) for i in range(count)]
    return names[:count]


def assign(device: str, workers: int, gpus: list[str]) -> list[WorkerDevice]:
    """`device` (auto, cpu, cuda: every GPU in turn, cuda:N: that one) for each of `workers` processes,
    given the GPUs the parent sees; ValueError (one line) for a device that is not there."""
    check_device_name(device)
    if device == "cpu" or (device == "auto" and not gpus):
        return [WorkerDevice("cpu", None)] * workers
    if not gpus:
        raise ValueError(f"--device {device}: torch sees no CUDA device (a CPU build, or no driver; the README's "
                         f"'GPU' section says how to get the CUDA build)")
    if ":" in device:
        index = int(device.partition(":")[2])
        if index >= len(gpus):
            raise ValueError(f"--device {device}: torch sees {len(gpus)} CUDA device(s), cuda:0 to cuda:{len(gpus) - 1}")
        gpus = [gpus[index]]
    return [WorkerDevice("cuda:0", gpus[i % len(gpus)]) for i in range(workers)]


def require_bf16(devices: list[WorkerDevice]) -> None:
    """ValueError (one line) unless every worker's device computes bfloat16 natively: a study runs one
    precision in all of its trials, so a worker may not fall back to float32 as a single run does."""
    from rig import precision

    for d in devices:
        if not precision.native(d.device):
            raise ValueError(f"--bf16: the workers' {d.device} does not compute bfloat16 natively (on a CPU: no AMX or "
                             f"AVX-512 BF16); run float32 studies here, or bf16 ones on a machine that has it")


def describe(devices: list[WorkerDevice]) -> str:
    """For the workers' start line: which GPU each worker has, and whether they share."""
    if all(d.gpu is None for d in devices):
        return "on the CPU"
    per_gpu = Counter(d.gpu for d in devices)
    shared = ", shared" if max(per_gpu.values()) > 1 else ", one each"
    return f"on CUDA_VISIBLE_DEVICES {' '.join(d.gpu for d in devices)} (worker 0 first{shared})"


def for_workers(device: str, workers: int) -> list[WorkerDevice]:
    """`assign` with the GPUs this process sees."""
    return assign(device, workers, visible_gpus(_cuda_count(device), dict(os.environ)))


def _cuda_count(device: str) -> int:
    """The CUDA devices torch sees; 0 without importing torch (2-3 CPU-s, in a study's parent that trains
    nothing) where there can be none: on --device cpu, and in a CPU build of torch (version `+cpu`)."""
    if device == "cpu" or _torch_version().endswith("+cpu"):
        return 0
    import torch

    return torch.cuda.device_count()


def _torch_version() -> str:
    try:
        return importlib.metadata.version("torch")
    except importlib.metadata.PackageNotFoundError:  # a build without its metadata: torch itself will tell
        return ""
