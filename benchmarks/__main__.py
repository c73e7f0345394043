"""`make bench`: each measurement's lines as soon as it is measured, with the time the whole has left.

    python -m benchmarks [--quick] [--threads N]

--quick (`make bench QUICK=1`, about a minute): SAC at quick sizes, the navigation envs and the VAE only; no
trials, no epochs, no robot envs."""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import timedelta
from itertools import chain

import torch

from benchmarks import robot_render, trainer_speed
from benchmarks.trainer_speed import PAPER_SAC, QUICK_SAC
from rig.device import cpu_name
from rig.memory import keep_freed_memory
from rig.precision import cpu_flags


@dataclass(frozen=True)
class Measurement:
    name: str
    lines: Callable[[], Iterator[str]]
    """yields each line as it is measured"""
    expected_s: float
    """its wall time on an idle 2-core AMD EPYC, for the time left"""
    quick: bool = False
    """part of --quick"""


MEASUREMENTS = (
    Measurement("SAC at quick sizes", lambda: trainer_speed.sac_lines(QUICK_SAC, bf16=(False,)), 15, quick=True),
    Measurement("navigation envs", trainer_speed.navigation_lines, 5, quick=True),
    Measurement("VAE", trainer_speed.vae_lines, 20, quick=True),
    Measurement("SAC in bfloat16, and at paper sizes", lambda: chain(trainer_speed.sac_lines(QUICK_SAC, bf16=(True,)),
                                                                     trainer_speed.sac_lines(PAPER_SAC)), 50),
    Measurement("robot envs", robot_render.run, 60),
    Measurement("quick epochs' phases", trainer_speed.epoch_share_lines, 200),
    Measurement("quick trials, earlier and faster VAE", trainer_speed.trial_lines, 450),
    Measurement("GPU", trainer_speed.gpu_lines, 1),
)


def header(threads: int) -> str:
    flags = cpu_flags()
    simd = ", ".join(f"{name} {'yes' if any(f in flags for f in names) else 'no'}"
                     for name, names in (("AVX2", ("avx2",)), ("AVX-512", ("avx512f",)),
                                         ("AVX-512 BF16", ("avx512_bf16",)), ("AMX", ("amx_bf16", "amx_tile"))))
    return (f"{os.cpu_count()} x {cpu_name()}: {simd}; torch {torch.__version__}, {threads} thread(s), "
            f"load {os.getloadavg()[0]:.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="about a minute: no trials, epochs or robot envs")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: 1, as a study's worker)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    keep_freed_memory()  # as every run does (rig.memory); the trials' earlier path runs without it
    chosen = [m for m in MEASUREMENTS if m.quick or not args.quick]
    print(header(args.threads), flush=True)
    start, expected_done = time.perf_counter(), 0.0
    for index, measurement in enumerate(chosen):
        for line in measurement.lines():
            print(line, flush=True)
        expected_done += measurement.expected_s
        elapsed = time.perf_counter() - start
        left = sum(m.expected_s for m in chosen[index + 1:]) * elapsed / expected_done
        if index + 1 < len(chosen):
            print(f"  [{index + 1}/{len(chosen)} done in {timedelta(seconds=round(elapsed))}, about "
                  f"{timedelta(seconds=round(left))} left: {chosen[index + 1].name}]", flush=True)
    print(f"  [done in {timedelta(seconds=round(time.perf_counter() - start))}]", flush=True)


if __name__ == "__main__":
    main()
