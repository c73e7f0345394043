"""bfloat16 where the hardware computes it natively, float32 everywhere else.

Under `bfloat16(device, enabled)` torch's autocast runs matrix products and convolutions in bfloat16
with float32 weights, gradients and optimiser state. `float32(module, x)` runs a layer in float32
inside such a region: output layers whose values must keep float32's digits (bfloat16 keeps 3).
A CPU without AMX or AVX-512 BF16 emulates bfloat16 slower than it computes float32, so a run asks
for it only where `native(device)` says so (the command line falls back to float32 with a note).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import torch
from torch import nn


def bfloat16(device: torch.device, enabled: bool) -> torch.autocast:
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=enabled)


def float32(module: nn.Module, x: torch.Tensor) -> torch.Tensor:
    with torch.autocast(x.device.type, enabled=False):
        return module(x.float())


def native(device: str) -> bool:
    """Whether `device` computes bfloat16 in hardware: a CUDA GPU that supports it, a CPU with AMX-BF16 or
    AVX-512 BF16 (read from /proc/cpuinfo's flags; False where there is none)."""
    if device.startswith("cuda"):
        return torch.cuda.is_bf16_supported()
    return bool(cpu_flags() & {"amx_bf16", "avx512_bf16"})


@cache
def cpu_flags() -> frozenset[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return frozenset()
    line = next((line for line in text.splitlines() if line.startswith("flags")), "")
    return frozenset(line.partition(":")[2].split())
