"""The trainer's configuration and the three profiles (`paper`, `quick`, `smoke`).

`TrainConfig()` holds the paper's reference values; a profile is a set of overrides of sizes and
counts, never of the algorithm. `make_config(profile, **overrides)` applies one and validates.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass
from typing import Literal, get_args

Mode = Literal["autotune", "fixed"]
Convention = Literal["reference", "per-image"]
DEVICE_CHOICES = "auto, cpu, cuda or cuda:N"
"""what --device takes; rig.device.resolve turns it into a TrainConfig.device (here, so that a study's parent
checks it without importing torch)"""


def check_device_name(name: str) -> None:
    """ValueError (one line) unless `name` is one of DEVICE_CHOICES."""
    if not re.fullmatch(r"auto|cpu|cuda(:\d+)?", name):
        raise ValueError(f"--device must be {DEVICE_CHOICES}, got {name!r}")


@dataclass(frozen=True)
class TrainConfig:
    # --- run ---
    env: str = "nowall"
    """a short env name or a curriculum of rig.envs, or a gymnasium id with the goal-image interface (module:Id imports module first)"""
    mode: Mode = "autotune"
    """autotune: N_e, N_b, N_theta from xi * (-beta-ELBO); fixed: plain RIG with n_e, n_b, n_theta"""
    seed: int = 0
    """seeds numpy, torch and the envs of the run, and the VAE's pretraining unless vae_seed is set"""
    vae_seed: int | None = None
    """seeds the VAE's weights, pretraining images and batches (None: `seed`); a search's trials share one"""
    profile: str = "paper"
    """the profile these values came from (recorded, not used)"""
    epochs: int = 50
    """training epochs (authors' configs: 50 for the static envs)"""
    max_path_length: int = 50
    """l: episode length; episodes never terminate early"""
    threads: int = 0
    """torch intra-op threads; 0 leaves torch's default"""
    device: str = "cpu"
    """torch device: cpu or cuda:N (rig.device.resolve turns the command line's auto into one of them)"""
    curriculum_scale: float = 1.0
    """multiplies a curriculum's switch epochs (navigation: 50, 100; robot: 100, 200): the profile's epoch scale"""

    # --- the three counts and the auto-tune rule (SPEC section 1) ---
    xi: float = 1.0
    """scale of -beta-ELBO in the auto-tune rule: N = clip(xi * L * count_scale)"""
    count_scale: float = 1.0
    """s: the profile's scale of every count (N_e, N_b, N_theta and their bounds), so one xi means the same at every profile"""
    n_e: int = 3000
    """exploration env steps per epoch (fixed mode; autotune's value before the first -ELBO)"""
    n_b: int = 300_000
    """replay-buffer capacity in transitions (fixed mode; autotune's value before the first -ELBO)"""
    n_theta: int = 3000
    """SAC gradient updates per epoch (fixed mode; autotune's value before the first -ELBO)"""
    schedule: tuple[tuple[int, int, int], ...] | None = None
    """fixed mode: the (N_e, N_b, N_theta) of every epoch, e.g. a PBT lineage replayed; None: n_e, n_b, n_theta each"""
    n_min: int = 100
    """lower clip of N_e and N_theta in autotune mode"""
    n_max: int = 6000
    """upper clip of N_e and N_theta in autotune mode"""
    n_b_min: int = 100
    """lower clip of N_b in autotune mode"""
    n_b_max: int = 300_000
    """upper clip of N_b in autotune mode"""

    # --- data collection ---
    warmup_steps: int = 10_000
    """env steps collected by the initial stochastic policy before the first epoch"""
    eval_episodes: int = 10
    """deterministic evaluation episodes per epoch, goals from the env"""

    # --- beta-VAE (SPEC section 3) ---
    latent_dim: int = 4
    """size of z"""
    beta: float = 20.0
    """weight of the KL term (the reference's 20 in every experiment)"""
    elbo_convention: Convention = "reference"
    """units of L: `reference` (batch-summed squared error, rig.vae) or `per-image` (this project's earlier, with beta 5)"""
    vae_lr: float = 1e-3
    """Adam learning rate of the VAE"""
    vae_pretrain_images: int = 10_000
    """goal images rendered for pretraining (90/10 train/test split)"""
    vae_pretrain_epochs: int = 50
    """passes over the pretraining images"""
    vae_pretrain_batch_size: int = 64
    """batch size of pretraining"""
    vae_batches: int = 1000
    """k: VAE fine-tuning batches per epoch on the buffer's train half"""
    vae_batch_size: int = 128
    """batch size of online fine-tuning"""
    elbo_batches: int = 1000
    """test batches of the -ELBO measurement on the buffer's held-out half"""
    elbo_batch_size: int = 128
    """batch size of the -ELBO measurement"""

    # --- SAC (SPEC section 3) ---
    hidden_sizes: tuple[int, ...] = (400, 300)
    """hidden layers of the policy and of each Q-network"""
    batch_size: int = 1024
    """SAC batch size"""
    policy_lr: float = 1e-3
    """Adam learning rate of the policy"""
    q_lr: float = 1e-3
    """Adam learning rate of the twin Q-networks"""
    alpha_lr: float = 1e-3
    """Adam learning rate of the entropy temperature (target entropy -|A|)"""
    gamma: float = 0.99
    """discount"""
    tau: float = 1e-3
    """Polyak rate of the target Q-networks, every update"""
    reward_scale: float = 1.0
    """multiplies r = -||z(s') - z_g||"""
    sac_bf16: bool = False
    """SAC's matrix products in bfloat16 (several times faster on CPUs with AMX; float32 weights)"""
    vae_bf16: bool = False
    """the VAE's convolutions and hidden layers in bfloat16 (faster on CPUs with AMX; float32 weights, heads and L)"""
    vae_fast: bool = True
    """the VAE's faster path (rig.vae.ConvVAE): the same network and L; False: the earlier one, for `make bench`"""

    # --- goal relabelling (SPEC section 3) ---
    relabel_rollout: float = 0.2
    """fraction of each batch that keeps its rollout goal"""
    relabel_prior: float = 0.5
    """fraction relabelled with a fresh prior sample z ~ N(0, I)"""
    # the rest (0.3) are relabelled with a future next-observation of the same episode

    # --- what a run shows (rig.video); no number of the run depends on it ---
    video_epochs: tuple[int, ...] = (-1,)
    """epochs whose evaluation is recorded as a video and a goal strip (negative: from the end, -1 the last; () none)"""
    video_episodes: int = 1
    """evaluation episodes in each video (the first ones); the goal strip shows every one"""

    def __post_init__(self):
        _check(self.mode in ("autotune", "fixed"), f"mode must be 'autotune' or 'fixed', got {self.mode!r}")
        _check(math.isfinite(self.xi) and self.xi > 0, f"xi must be finite and > 0, got {self.xi}")
        _check(self.seed >= 0, f"seed must be >= 0, got {self.seed}")  # numpy's SeedSequence takes no negative seed
        _check(self.vae_seed is None or self.vae_seed >= 0, f"vae_seed must be >= 0, got {self.vae_seed}")
        _check(self.count_scale > 0, f"count_scale must be > 0, got {self.count_scale}")
        _check(self.beta >= 0, f"beta must be >= 0, got {self.beta}")
        _check(self.elbo_convention in get_args(Convention),
               f"elbo_convention must be one of {', '.join(get_args(Convention))}, got {self.elbo_convention!r}")
        for name in ("n_e", "n_b", "n_theta", "n_min", "n_b_min", "epochs", "max_path_length", "eval_episodes",
                     "latent_dim", "batch_size", "vae_batch_size", "elbo_batches", "elbo_batch_size",
                     "vae_pretrain_batch_size", "video_episodes"):
            _check(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("warmup_steps", "vae_pretrain_epochs", "vae_batches", "threads"):
            _check(getattr(self, name) >= 0, f"{name} must be >= 0, got {getattr(self, name)}")
        _check(self.n_min <= self.n_max, f"n_min ({self.n_min}) must be <= n_max ({self.n_max})")
        _check(self.n_b_min <= self.n_b_max, f"n_b_min ({self.n_b_min}) must be <= n_b_max ({self.n_b_max})")
        _check(self.vae_pretrain_images >= 10, f"vae_pretrain_images must be >= 10, got {self.vae_pretrain_images}")
        _check(self.n_b >= self.max_path_length,
               f"n_b ({self.n_b}) must hold at least one episode of {self.max_path_length} steps")
        if self.schedule is not None:
            _check(self.mode == "fixed", "schedule is for fixed mode only (autotune's rule sets the counts)")
            _check(len(self.schedule) == self.epochs,
                   f"schedule must have one (N_e, N_b, N_theta) per epoch, {len(self.schedule)} for {self.epochs}")
            for epoch, counts in enumerate(self.schedule):
                _check(len(counts) == 3 and min(counts) >= 1 and counts[1] >= self.max_path_length,
                       f"schedule: epoch {epoch} has {tuple(counts)}; each (N_e, N_b, N_theta) must be >= 1, "
                       f"N_b at least one episode of {self.max_path_length} steps")
        fractions = (self.relabel_rollout, self.relabel_prior)
        _check(all(0 <= f <= 1 for f in fractions) and sum(fractions) <= 1,
               "relabel_rollout and relabel_prior must be in [0, 1] and sum to at most 1")
        _check(re.fullmatch(r"cpu|cuda:\d+", self.device) is not None,
               f"device must be cpu or cuda:N, got {self.device!r}")
        _check(self.curriculum_scale > 0, f"curriculum_scale must be > 0, got {self.curriculum_scale}")
        _check(0 < self.gamma <= 1 and 0 < self.tau <= 1, "gamma and tau must be in (0, 1]")
        _check(len(self.hidden_sizes) >= 1 and min(self.hidden_sizes) >= 1, "hidden_sizes must be positive")
        _check(self.video_episodes <= self.eval_episodes,
               f"video_episodes ({self.video_episodes}) must be <= eval_episodes ({self.eval_episodes})")
        _check(all(-self.epochs <= e < self.epochs for e in self.video_epochs),
               f"video_epochs must be epochs of the run, -{self.epochs} to {self.epochs - 1}, got {self.video_epochs}")

    def records_video(self, epoch: int) -> bool:
        """Whether epoch `epoch`'s evaluation is recorded (video_epochs)."""
        return epoch in {e % self.epochs for e in self.video_epochs}

    @property
    def pretrain_seed(self) -> int:
        """the seed of the VAE's pretraining: vae_seed, or the run's seed"""
        return self.seed if self.vae_seed is None else self.vae_seed

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2)

    @classmethod
    def from_dict(cls, values: dict) -> TrainConfig:
        values = dict(values)
        if "hidden_sizes" in values:
            values["hidden_sizes"] = tuple(values["hidden_sizes"])
        if values.get("schedule") is not None:  # JSON gives lists back
            values["schedule"] = tuple(map(tuple, values["schedule"]))
        if "video_epochs" in values:
            values["video_epochs"] = tuple(values["video_epochs"])
        return cls(**values)


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


def _scaled_counts(scale: float) -> dict:
    """The paper's counts, their bounds, warm-up and the VAE's fine-tuning batches times `scale`, with it as
    count_scale."""
    paper = TrainConfig()
    names = ("n_e", "n_b", "n_theta", "n_min", "n_max", "n_b_min", "n_b_max", "warmup_steps", "vae_batches")
    return {"count_scale": scale, **{name: round(getattr(paper, name) * scale) for name in names}}


# A profile changes sizes and counts only. `quick` keeps every share of the paper's data budget: its 50 epochs
# (the curricula's 150 and 300) are the paper's, and one scale s = 0.05 multiplies every count, their bounds,
# the warm-up and the VAE's fine-tuning batches (and through count_scale the auto-tuned counts), so that warm-up
# against exploration, buffer against data and updates per transition are the paper's and xi means what it
# means there. Its networks and SAC batch are smaller, and its VAE pretrains long enough that L stays within 2x
# of the paper profile's, so that the clips do not decide the rule (SPEC 6). `quick-v2` is the earlier quick
# (s = 0.1 at 15 epochs: its random warm-up was most of the buffer, so N_e hardly mattered), kept so that its
# results can be rerun and compared (docs/method.md#profiles). `smoke` is a few seconds, for tests: its counts
# are the smallest that exercise every path, so only N_e's default follows its count_scale exactly.
_QUICK_SIZES = dict(
    eval_episodes=5,
    vae_pretrain_images=3_000, vae_pretrain_epochs=100,
    elbo_batches=10,
    hidden_sizes=(128, 128), batch_size=256,
)
PROFILES: dict[str, dict] = {
    "paper": {},
    "quick": dict(_scaled_counts(0.05), **_QUICK_SIZES),
    "quick-v2": dict(_scaled_counts(0.1), epochs=15, curriculum_scale=0.3, **_QUICK_SIZES),
    "smoke": dict(
        epochs=3, curriculum_scale=0.06, count_scale=50 / 3000,
        n_e=50, n_b=2_000, n_theta=50,
        n_min=5, n_max=100, n_b_min=50, n_b_max=5_000,
        warmup_steps=100,
        eval_episodes=2,
        vae_pretrain_images=100, vae_pretrain_epochs=2,
        vae_batches=5, vae_batch_size=32, elbo_batches=2, elbo_batch_size=32,
        hidden_sizes=(32, 32), batch_size=64,
    ),
}

REGIME_PROFILES = frozenset({"paper", "quick", "quick-v2"})
"""the profiles whose L must be the paper's (SPEC 6), so that the clips never decide a search over xi at them;
smoke's L is what two passes over 90 images leave, and its studies take seconds"""

FIELD_NAMES = frozenset(f.name for f in dataclasses.fields(TrainConfig))


def make_config(profile: str = "quick", **overrides) -> TrainConfig:
    """The profile's values with `overrides` on top (None values are ignored); validated."""
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; choose one of {', '.join(PROFILES)}")
    overrides = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(overrides) - FIELD_NAMES
    if unknown:
        raise ValueError(f"unknown config field(s): {', '.join(sorted(unknown))}")
    return TrainConfig(**{**PROFILES[profile], **overrides, "profile": profile})


def describe(config: TrainConfig) -> str:
    """The values that differ from the reference's (TrainConfig's defaults), for the start of every run."""
    reference = TrainConfig()
    changed = [f"{f.name}={value:.4g}" if isinstance(value, float) else f"{f.name}={value}"
               for f in dataclasses.fields(TrainConfig)
               if (value := getattr(config, f.name)) != getattr(reference, f.name)]
    # The reference code's values, not the paper's text: its -ELBO units and bounds come from the code (SPEC 2).
    return f"profile {config.profile}: " + (", ".join(changed) if changed else "the reference code's values")
