"""`rig-autotune`: train one run, or run the studies of the harness.

Bad input exits with code 2 and one line on stderr; a loss that turns NaN exits with code 1.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rig.config import PROFILES, describe, make_config


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not argparse's usage block
        print(f"{self.prog}: error: {message} (see --help)", file=sys.stderr)
        sys.exit(2)


def fail(message: str, code: int = 2):
    print(f"rig-autotune: error: {message}", file=sys.stderr)
    sys.exit(code)


def _add_train(subparsers) -> None:
    p = subparsers.add_parser(
        "train", help="train one RIG-SAC run and write its folder",
        description="Train RIG-SAC once. Writes OUT/config.json, OUT/epochs.csv (a row per epoch) and "
                    "OUT/trajectories.npz (evaluation positions per epoch, episode and step).")
    p.add_argument("--env", default="nowall",
                   help="nowall, multiwall, multicolor, reach, push, multipush, nav-curriculum, robot-curriculum, "
                        "or a registered gymnasium id with the goal-image interface (default: nowall)")
    p.add_argument("--mode", choices=("autotune", "fixed"), default="autotune",
                   help="autotune: N_e, N_b, N_theta from xi * (-beta-ELBO); fixed: plain RIG (default: autotune)")
    p.add_argument("--xi", type=float, help="autotune scale xi (> 0; default 1.0)")
    p.add_argument("--n-e", type=int, help="fixed: exploration steps per epoch (>= 1)")
    p.add_argument("--n-b", type=int, help="fixed: replay-buffer capacity in transitions")
    p.add_argument("--n-theta", type=int, help="fixed: gradient updates per epoch (>= 1)")
    p.add_argument("--profile", default="quick", help=f"sizes and counts: {', '.join(PROFILES)} (default: quick)")
    p.add_argument("--epochs", type=int, help="override the profile's epoch count")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1; 0: torch's default)")
    p.add_argument("--out", type=Path, help="run folder (default: runs/ENV-MODE-PROFILE-sSEED)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_train)


def _train(args) -> None:
    # Imported here so that `--help` stays instant.
    from rig.envs import env_schedule
    from rig.run_dir import RunWriter
    from rig.trainer import NonFiniteLossError, train

    fixed_counts = {"n_e": args.n_e, "n_b": args.n_b, "n_theta": args.n_theta}
    if args.mode == "autotune" and any(v is not None for v in fixed_counts.values()):
        fail("--n-e, --n-b and --n-theta apply to --mode fixed; autotune sets them from --xi")
    if args.mode == "fixed" and args.xi is not None:
        fail("--xi applies to --mode autotune")
    try:
        env_schedule(args.env)
        config = make_config(args.profile, env=args.env, mode=args.mode, xi=args.xi, seed=args.seed,
                             epochs=args.epochs, threads=args.threads, **fixed_counts)
        out = args.out or Path("runs") / f"{args.env}-{args.mode}-{args.profile}-s{args.seed}"
        writer = RunWriter(out, config)
    except ValueError as error:
        fail(str(error))
    print(describe(config), file=sys.stderr)
    progress = _Progress(config.epochs, disable=args.quiet)

    def callback(stats):
        writer(stats)
        progress(stats)

    try:
        train(config, callback)
    except NonFiniteLossError as error:
        progress.close()
        fail(f"{error}; epochs done are in {writer.out}", code=1)
    except KeyboardInterrupt:
        progress.close()
        fail(f"interrupted; epochs done are in {writer.out}", code=130)
    progress.close()
    print(f"wrote {writer.out}", file=sys.stderr)


class _Progress:
    """A bar over epochs showing the latest metrics."""

    def __init__(self, epochs: int, disable: bool):
        from tqdm import tqdm

        self.bar = tqdm(total=epochs, unit="epoch", disable=disable, dynamic_ncols=True)

    def __call__(self, stats) -> None:
        self.bar.set_postfix(img_dist=f"{stats.image_distance:.2f}", goal_dist=f"{stats.goal_distance:.2f}",
                             neg_elbo=f"{stats.neg_elbo:.1f}", n_e=stats.n_e, n_b=stats.n_b, refresh=False)
        self.bar.update()

    def close(self) -> None:
        self.bar.close()


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rig-autotune", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_train(subparsers)
    return parser


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    args.run(args)


if __name__ == "__main__":
    main()
