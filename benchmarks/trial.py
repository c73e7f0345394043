"""One trial's CPU seconds, in a process of its own (so that each path gets its own allocator): nowall in fixed
mode at the profile's reference counts, run twice with one pretrained-VAE cache, so that the first run pretrains
its VAE and the second finds it there (the same run, bit for bit). Prints one JSON line.

    python -m benchmarks.trial --cache DIR [--profile quick] [--earlier] [--bf16]

--earlier: the path before the faster VAE (ConvVAE's earlier path, glibc's allocator as it comes); the parent
sets RIG_AUTOTUNE_MALLOC=default for it."""

from __future__ import annotations

import argparse
import json
import time


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.trial", description=__doc__.splitlines()[0])
    parser.add_argument("--cache", required=True, help="the pretrained-VAE cache folder")
    parser.add_argument("--earlier", action="store_true", help="the VAE's earlier path")
    parser.add_argument("--bf16", action="store_true", help="the VAE in bfloat16")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--profile", default="quick")
    args = parser.parse_args()

    from rig.config import make_config
    from rig.pretrain_cache import PretrainCache
    from rig.trainer import train

    config = make_config(args.profile, mode="fixed", threads=args.threads, vae_fast=not args.earlier, vae_bf16=args.bf16)
    cache, cpu, results = PretrainCache(args.cache), [], []
    for _ in range(2):
        start = time.process_time()
        results.append(train(config, pretrain_cache=cache))
        cpu.append(time.process_time() - start)
    epochs = results[1].epochs
    print(json.dumps({
        "pretraining_cpu_s": cpu[0], "cached_cpu_s": cpu[1], "neg_elbo": results[0].pretrain.neg_elbo,
        "phases_s": {p[:-2]: sum(getattr(e, p) for e in epochs) for p in ("explore_s", "update_s", "eval_s", "vae_s")},
        "final_distance": sum(e.image_distance for e in epochs[-3:]) / 3,
    }))


if __name__ == "__main__":
    main()
