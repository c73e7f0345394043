"""The epoch loop of Algorithm 1: `train(config, callback)` -> `TrainResult`.

Before the first epoch: VAE pretraining on goal images, then warm-up steps by the initial policy.
Each epoch: counts (auto-tuned from the previous epoch's -beta-ELBO, or fixed), exploration (N_e
steps), N_theta SAC updates, deterministic evaluation (recorded at the config's video epochs), VAE fine-tuning,
re-encoding of every stored frame and the held-out -beta-ELBO. The callback sees every epoch; it may raise to stop
the run.
After each epoch the run's whole state may be saved (rig.checkpoint); a run resumed from it gives the
epochs the uninterrupted run gives, in every quantity but the timings.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import gymnasium as gym
import numpy as np
import torch

from rig.autotune import EpochCounts, epoch_counts
from rig.buffer import LatentReplayBuffer
from rig.checkpoint import CheckpointError, RunWeights, TrainerState, save, save_weights
from rig.config import TrainConfig
from rig.conventions import image_distance
from rig.device import frames_device
from rig.envs import FRAME_SHAPE, env_schedule, make_env
from rig.errors import one_line
from rig.pretrain_cache import Pretrained, PretrainCache, key
from rig.sac import SAC
from rig.memory import keep_freed_memory
from rig.vae import ConvVAE, ElboTerms, VAETrainer
from rig.video import Rollouts


class NonFiniteLossError(RuntimeError):
    """A loss became NaN or infinite; the message names the epoch and the loss."""


@dataclass(frozen=True)
class EpochStats:
    epoch: int
    env: str
    """the env this epoch ran in (curricula switch it)"""
    n_e: int
    n_b: int
    n_theta: int
    neg_elbo: float
    """L: held-out -beta-ELBO at the end of this epoch in the config's convention (drives the next epoch's counts)"""
    kl: float
    """KL term of L in nats (mean over test images)"""
    recon: float
    """reconstruction term of L in the config's convention"""
    sse: float
    """squared error summed over an image's 6912 values, mean over test images (the per-image reconstruction)"""
    neg_elbo_reference: float
    """L in the reference's units (128 * sse + beta * kl), whichever convention drove the run"""
    neg_elbo_per_image: float
    """L in per-image units (sse + beta * kl), whichever convention drove the run"""
    image_distance: float
    """mean over eval episodes of ||x_T - x_g||_2 over the 6912 values in [0, 1] (the paper's measure)"""
    latent_distance: float
    """mean over eval episodes of ||z(x_T) - z_g||_2"""
    goal_distance: float
    """mean over eval episodes of the env's final state distance to the goal"""
    hand_distance: float
    """its hand part (info["hand_distance"]); the whole of it in envs without objects (navigation)"""
    puck_distance: float
    """its objects' part (info["puck_distance"]; push tasks); 0 in envs without objects"""
    success: float
    """fraction of eval episodes that ended in success"""
    env_steps: int
    """exploration env steps so far (warm-up and evaluation not counted)"""
    grad_updates: int
    """SAC gradient updates so far"""
    buffer_size: int
    """transitions stored after exploration"""
    buffer_bytes: int
    """bytes those transitions hold (frames, latents, actions, goals, indices)"""
    q_loss: float
    policy_loss: float
    alpha: float
    explore_s: float
    """wall seconds of exploration"""
    update_s: float
    """wall seconds of the SAC updates"""
    eval_s: float
    """wall seconds of the evaluation (its recording included)"""
    vae_s: float
    """wall seconds of the VAE's fine-tuning, re-encoding and L"""
    wall_s: float
    """wall time of this epoch"""
    explore_cpu_s: float
    """CPU seconds of the process (all its threads) in exploration"""
    update_cpu_s: float
    """CPU seconds in the SAC updates"""
    eval_cpu_s: float
    """CPU seconds in the evaluation"""
    vae_cpu_s: float
    """CPU seconds in the VAE's fine-tuning, re-encoding and L"""
    cpu_s: float
    """CPU seconds of this epoch"""
    positions: np.ndarray = field(repr=False, compare=False)
    """(eval episodes, l + 1, d): info["position"] at every eval step (the point's or the end effector's xy in
    the built-in envs; a user's env keeps its d)"""
    goal_positions: np.ndarray = field(repr=False, compare=False)
    """(eval episodes, d): info["goal_position"]"""
    rollouts: Rollouts | None = field(default=None, repr=False, compare=False)
    """at a video epoch (TrainConfig.records_video) its evaluation's frames, else None (and in a resumed run's
    earlier epochs: a checkpoint keeps no frames)"""

    def row(self) -> dict:
        """The scalar fields, one CSV row."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.compare}


@dataclass(frozen=True)
class TrainResult:
    config: TrainConfig
    pretrain: ElboTerms
    """held-out -beta-ELBO of the pretrained VAE on its 10% of goal images (see `pretrain`)"""
    epochs: tuple[EpochStats, ...]


Callback = Callable[[EpochStats], None]


@dataclass(frozen=True)
class _Start:
    """What every run begins with: seeded streams, the first stage's envs, the pretrained VAE."""

    buffer_rng: np.random.Generator
    goal_rng: np.random.Generator
    env: gym.Env
    eval_env: gym.Env
    vae_trainer: VAETrainer
    pretrain: ElboTerms


def _start(config: TrainConfig, env_name: str, cache: PretrainCache | None = None) -> _Start:
    vae_trainer, terms = _pretrained(config, env_name, cache)
    # The run's own streams start here, whatever pretraining drew: runs that share a pretrained VAE
    # (config.vae_seed) differ only by their seed and parameters.
    torch.manual_seed(config.seed)
    buffer_rng, goal_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(config.seed).spawn(2))
    env, eval_env = _make_envs(env_name, config, stage=0)
    return _Start(buffer_rng, goal_rng, env, eval_env, vae_trainer, terms)


def _pretrained(config: TrainConfig, env_name: str, cache: PretrainCache | None) -> tuple[VAETrainer, ElboTerms]:
    """The VAE pretrained on goal images of `env_name`, from config.pretrain_seed's streams alone, or the
    same VAE from the cache."""
    _set_up_process(config)
    torch_seed, images_seed, batches_seed = np.random.SeedSequence([config.pretrain_seed, 1]).spawn(3)
    torch.manual_seed(int(torch_seed.generate_state(1)[0]))
    # Built on the CPU and then moved: the same weights on every device.
    vae = ConvVAE(config.latent_dim, config.vae_bf16, config.vae_fast).to(config.device)
    trainer = VAETrainer(vae, config.beta, config.vae_lr, config.elbo_convention)

    def pretrained() -> ElboTerms:
        env = make_env(env_name, config.max_path_length)
        env.reset(seed=int(images_seed.generate_state(1)[0]))
        images = _goal_images(env, config.vae_pretrain_images)
        env.close()
        return _pretrain_vae(trainer, images, config, np.random.default_rng(batches_seed))

    if cache is None:
        return trainer, pretrained()
    entry = key(config, env_name)
    with cache.lock(entry):
        found = cache.load(entry)
        if found is None:
            terms = pretrained()
            cache.store(entry, Pretrained(trainer=trainer.state_dict(), terms=terms))
            return trainer, terms
    trainer.load_state_dict(found.trainer)
    return trainer, found.terms


def _set_up_process(config: TrainConfig) -> None:
    if config.threads:  # the number of threads can change a sum's order and so the last bits (the cache key has it)
        torch.set_num_threads(config.threads)
    keep_freed_memory()


def pretrain(config: TrainConfig, cache: PretrainCache | None = None) -> ElboTerms:
    """The held-out L of the VAE pretrained as `train(config)` pretrains it (the same numbers), without
    the run: what the auto-tune rule will see, for a calibration before spending hours. With `cache`,
    the runs that follow find it there."""
    return _pretrained(config, env_schedule(config.env, config.curriculum_scale)[0][1], cache)[1]


_DEFAULTS = dataclasses.asdict(TrainConfig())
"""what a field added since a checkpoint was saved meant before it existed"""

RESUMABLE = frozenset({"epochs", "threads", "n_e", "n_b", "n_theta", "xi", "video_epochs", "video_episodes"})
"""the config fields in which a resumed run may differ from the one that saved the state: its length,
its threads, the counts from the next epoch on (population-based training changes them) and what it records"""
_UNRECORDED = {name: math.nan for name in ("explore_cpu_s", "update_cpu_s", "eval_cpu_s", "vae_cpu_s", "cpu_s")}
"""the epoch quantities that a checkpoint saved before they were recorded lacks"""


def train(config: TrainConfig, callback: Callback | None = None, pretrain_cache: PretrainCache | None = None,
          checkpoint: Path | None = None, resume: TrainerState | None = None,
          weights: Path | None = None) -> TrainResult:
    """The run of `config`. `pretrain_cache` (optional) keeps pretrained VAEs for the next run that needs the
    same one. `checkpoint`: a file that the whole state is saved to after every epoch (before the callback
    sees it, so an epoch done is never lost). `resume`: such a state to continue from, with the same streams,
    as if the run had not stopped: its epochs open the result; the callback sees the epochs run now.
    `weights`: a file that the networks are saved to after the last epoch (rig.checkpoint.RunWeights)."""
    schedule = env_schedule(config.env, config.curriculum_scale)
    run = _resumed(config, schedule, resume) if resume is not None else _fresh(config, schedule, pretrain_cache)
    stage_of = dict(schedule)
    for epoch in range(len(run.history), config.epochs):
        start, start_cpu = time.perf_counter(), time.process_time()
        if epoch in stage_of and stage_of[epoch] != run.env_name:  # a curriculum switch, unannounced
            run.switch(stage_of[epoch], list(stage_of).index(epoch))
        neg_elbo = run.history[-1].neg_elbo if run.history else None
        env_steps, grad_updates = (run.history[-1].env_steps, run.history[-1].grad_updates) if run.history else (0, 0)
        counts = epoch_counts(config, epoch, neg_elbo)
        run.buffer.set_capacity(counts.n_b)
        _explore(run.env, run.vae, run.sac, run.buffer, counts.n_e, run.goal_rng)
        env_steps += counts.n_e
        explored, explored_cpu = time.perf_counter(), time.process_time()

        losses = _update_policy(run.sac, run.buffer, counts, config, epoch)
        grad_updates += counts.n_theta
        updated, updated_cpu = time.perf_counter(), time.process_time()

        evaluation = evaluate(run.eval_env, run.vae, run.sac, config.eval_episodes, config.max_path_length,
                              config.video_episodes if config.records_video(epoch) else 0)
        evaluated, evaluated_cpu = time.perf_counter(), time.process_time()

        elbo = _finetune_vae(run.vae_trainer, run.buffer, config, epoch)
        done, done_cpu = time.perf_counter(), time.process_time()

        stats = EpochStats(
            epoch=epoch, env=run.env_name, n_e=counts.n_e, n_b=counts.n_b, n_theta=counts.n_theta,
            neg_elbo=elbo.neg_elbo, kl=elbo.kl, recon=elbo.recon, sse=elbo.sse,
            neg_elbo_reference=elbo.neg_elbo_in("reference"), neg_elbo_per_image=elbo.neg_elbo_in("per-image"),
            **evaluation.summary(),
            env_steps=env_steps, grad_updates=grad_updates, buffer_size=len(run.buffer),
            buffer_bytes=run.buffer.nbytes,
            **losses, explore_s=explored - start, update_s=updated - explored, eval_s=evaluated - updated,
            vae_s=done - evaluated, wall_s=done - start, explore_cpu_s=explored_cpu - start_cpu,
            update_cpu_s=updated_cpu - explored_cpu, eval_cpu_s=evaluated_cpu - updated_cpu,
            vae_cpu_s=done_cpu - evaluated_cpu, cpu_s=done_cpu - start_cpu,
            positions=evaluation.positions, goal_positions=evaluation.goal_positions, rollouts=evaluation.rollouts,
        )
        run.history.append(stats)
        if checkpoint is not None:
            save(run.state(), checkpoint)
        if callback is not None:
            callback(stats)
    run.close()
    if weights is not None:
        save_weights(run.weights(), weights)
    return TrainResult(config=config, pretrain=run.pretrain, epochs=tuple(run.history))


@dataclass
class _Run:
    """A run between epochs: what its next epoch changes, and the epochs it has done."""

    config: TrainConfig
    action_dim: int
    env_name: str
    env: gym.Env
    eval_env: gym.Env
    vae_trainer: VAETrainer
    sac: SAC
    buffer: LatentReplayBuffer
    goal_rng: np.random.Generator
    pretrain: ElboTerms
    history: list[EpochStats]

    @property
    def vae(self) -> ConvVAE:
        return self.vae_trainer.vae

    def switch(self, env_name: str, stage: int) -> None:
        self.close()
        self.env_name = env_name
        self.env, self.eval_env = _make_envs(env_name, self.config, stage)
        if self.env.action_space.shape != (self.action_dim,):
            raise ValueError(f"curriculum stage {env_name} has actions {self.env.action_space.shape}, "
                             f"not ({self.action_dim},)")

    def close(self) -> None:
        self.env.close()
        self.eval_env.close()

    def state(self) -> TrainerState:
        # Every epoch begins with env.reset(), so an env's generator is all of its state that carries over.
        rng = {"torch": torch.get_rng_state(), "goal": _generator_state(self.goal_rng),
               "env": _generator_state(self.env.unwrapped.np_random),
               "eval_env": _generator_state(self.eval_env.unwrapped.np_random)}
        if self.sac.device.type == "cuda":
            rng["cuda"] = torch.cuda.get_rng_state(self.sac.device)
        history = [{**stats.row(), "positions": torch.from_numpy(stats.positions.copy()),
                    "goal_positions": torch.from_numpy(stats.goal_positions.copy())} for stats in self.history]
        return TrainerState(config=dataclasses.asdict(self.config), pretrain=dataclasses.asdict(self.pretrain),
                            history=history, vae=self.vae_trainer.state_dict(), sac=self.sac.state_dict(),
                            buffer=self.buffer.state_dict(), rng=rng)

    def weights(self) -> RunWeights:
        return RunWeights(config=dataclasses.asdict(self.config), epochs_done=len(self.history),
                          vae=self.vae.state_dict(), policy=self.sac.policy.state_dict(), q=self.sac.q.state_dict(),
                          q_target=self.sac.q_target.state_dict())


def new_sac(config: TrainConfig, action_dim: int) -> SAC:
    return SAC(config.latent_dim, action_dim, config.hidden_sizes, policy_lr=config.policy_lr, q_lr=config.q_lr,
               alpha_lr=config.alpha_lr, gamma=config.gamma, tau=config.tau, bf16=config.sac_bf16,
               device=config.device)


def _new_buffer(config: TrainConfig, action_dim: int, rng: np.random.Generator) -> LatentReplayBuffer:
    return LatentReplayBuffer(epoch_counts(config, 0, None).n_b, FRAME_SHAPE, action_dim,
                              config.latent_dim, rng, config.device, frames_device(config))


def _fresh(config: TrainConfig, schedule: tuple[tuple[int, str], ...], cache: PretrainCache | None) -> _Run:
    """Pretraining (or its cached result) and warm-up: the run before its first epoch."""
    env_name = schedule[0][1]
    setup = _start(config, env_name, cache)
    action_dim = int(np.prod(setup.env.action_space.shape))
    run = _Run(config=config, action_dim=action_dim, env_name=env_name, env=setup.env, eval_env=setup.eval_env,
               vae_trainer=setup.vae_trainer, sac=new_sac(config, action_dim),
               buffer=_new_buffer(config, action_dim, setup.buffer_rng), goal_rng=setup.goal_rng,
               pretrain=setup.pretrain, history=[])
    _explore(run.env, run.vae, run.sac, run.buffer, config.warmup_steps, run.goal_rng)
    return run


def check_resumable(config: TrainConfig, state: TrainerState) -> None:
    """CheckpointError with one line if the run of `config` cannot continue from `state`: another run's settings
    (but RESUMABLE's), or as many epochs as it has, or more."""
    saved = {**_DEFAULTS, **state.config}
    differences = [f"{name} {saved[name]!r}, not {value!r}" for name, value in dataclasses.asdict(config).items()
                   if name not in RESUMABLE and saved[name] != value]
    if differences:
        raise CheckpointError(f"the checkpoint was saved by a run with other settings: {'; '.join(differences)}")
    if not 1 <= state.epochs_done <= config.epochs:
        raise CheckpointError(f"the checkpoint holds {state.epochs_done} epochs; this run has {config.epochs}")


def _resumed(config: TrainConfig, schedule: tuple[tuple[int, str], ...], state: TrainerState) -> _Run:
    """The run that saved `state`, rebuilt; CheckpointError with one line if `state` does not fit `config`."""
    check_resumable(config, state)
    _set_up_process(config)
    last = state.epochs_done - 1
    stage = max(i for i, (first, _) in enumerate(schedule) if first <= last)
    env_name = schedule[stage][1]
    env, eval_env = _make_envs(env_name, config, stage)
    try:
        action_dim = int(np.prod(env.action_space.shape))
        vae_trainer = VAETrainer(ConvVAE(config.latent_dim, config.vae_bf16, config.vae_fast).to(config.device),
                                 config.beta, config.vae_lr, config.elbo_convention)
        vae_trainer.load_state_dict(state.vae)
        sac = new_sac(config, action_dim)
        sac.load_state_dict(state.sac)
        buffer = _new_buffer(config, action_dim, np.random.default_rng())
        buffer.load_state_dict(state.buffer)
        goal_rng = np.random.default_rng()
        for generator, name in ((goal_rng, "goal"), (env.unwrapped.np_random, "env"),
                                (eval_env.unwrapped.np_random, "eval_env")):
            generator.bit_generator.state = json.loads(state.rng[name])
        history = epochs_of(state)
        pretrain_terms = ElboTerms(**state.pretrain)
        # Last: building the networks above drew from torch's generator.
        torch.set_rng_state(state.rng["torch"])
        if sac.device.type == "cuda":
            torch.cuda.set_rng_state(state.rng["cuda"], sac.device)
    except (KeyError, TypeError, ValueError, RuntimeError) as error:  # RuntimeError: a state dict of other shapes
        env.close()
        eval_env.close()
        raise CheckpointError(f"the checkpoint does not fit this run: {one_line(error)}") from None
    return _Run(config=config, action_dim=action_dim, env_name=env_name, env=env, eval_env=eval_env, vae_trainer=vae_trainer, sac=sac,
                buffer=buffer, goal_rng=goal_rng, pretrain=pretrain_terms, history=history)


def epochs_of(state: TrainerState) -> list[EpochStats]:
    """The epochs a state holds, as the run that saved it saw them."""
    return [EpochStats(**{**_UNRECORDED, **row, "positions": row["positions"].numpy(),
                          "goal_positions": row["goal_positions"].numpy()}) for row in state.history]


def _generator_state(generator: np.random.Generator) -> str:
    return json.dumps(generator.bit_generator.state)


def _make_envs(name: str, config: TrainConfig, stage: int) -> tuple[gym.Env, gym.Env]:
    """The exploration env and a separately seeded evaluation env, so evaluating never shifts
    the exploration's random stream."""
    env, eval_env = (make_env(name, config.max_path_length) for _ in range(2))
    env.reset(seed=config.seed + 7919 * stage)
    eval_env.reset(seed=config.seed + 7919 * stage + 1_000_003)
    return env, eval_env


def _goal_images(env: gym.Env, count: int) -> np.ndarray:
    """Goal images of uniformly sampled goal states: the env renders one at every reset."""
    return np.stack([env.reset()[1]["goal_image"] for _ in range(count)])


def _pretrain_vae(trainer: VAETrainer, images: np.ndarray, config: TrainConfig, rng: np.random.Generator) -> ElboTerms:
    order = rng.permutation(len(images))
    n_test = max(1, len(images) // 10)
    test, train_set = images[order[:n_test]], images[order[n_test:]]
    size = config.vae_pretrain_batch_size
    for epoch in range(config.vae_pretrain_epochs):
        shuffled = train_set[rng.permutation(len(train_set))]
        for start in range(0, len(shuffled), size):
            _check_finite(trainer.train_step(shuffled[start:start + size], pretraining=True),
                          f"VAE pretraining epoch {epoch}", "VAE")
    return trainer.evaluate([test[start:start + size] for start in range(0, len(test), size)])


def _explore(env: gym.Env, vae: ConvVAE, sac: SAC, buffer: LatentReplayBuffer, steps: int,
             rng: np.random.Generator) -> None:
    """`steps` env steps by the stochastic policy, one prior goal z_g ~ N(0, I) per episode; the
    last episode is cut short when the steps run out. An episode the env terminates ends there, and
    its last transition is stored as terminal (SAC does not bootstrap through it)."""
    vae.eval()
    while steps > 0:
        obs, _ = env.reset()
        goal = rng.standard_normal(vae.latent_dim).astype(np.float32)
        # Latents stay on the VAE's device; only the action comes back to the host, once a step.
        frames, latents, actions = [obs], [_encode(vae, obs)], []
        z_g = torch.from_numpy(goal)[None].to(vae.device)
        terminated = truncated = False
        while not (terminated or truncated) and steps > 0:
            action = sac.act(latents[-1][None], z_g)[0].cpu().numpy()
            obs, _, terminated, truncated, _ = env.step(action)
            frames.append(obs)
            latents.append(_encode(vae, obs))
            actions.append(action)
            steps -= 1
        buffer.add_trajectory(np.stack(frames), torch.stack(latents), np.stack(actions), goal, terminated=terminated)


def _encode(vae: ConvVAE, frame: np.ndarray) -> torch.Tensor:
    """z = mu(x) of one env frame, on the VAE's device."""
    return vae.encode_mean(torch.from_numpy(frame[None]))[0]


def _update_policy(sac: SAC, buffer: LatentReplayBuffer, counts: EpochCounts, config: TrainConfig, epoch: int) -> dict:
    totals = torch.zeros(3, device=sac.device)  # summed where the losses are: no host sync per update
    for _ in range(counts.n_theta):
        batch = buffer.sample(config.batch_size, config.relabel_rollout, config.relabel_prior, config.reward_scale)
        losses = sac.update(batch)
        totals += torch.stack([losses.q, losses.policy, losses.alpha])
    # NaNs propagate into the sums, so one check per epoch catches any of them.
    for name, value in zip(("Q", "policy", "alpha"), totals.tolist()):
        _check_finite(value, f"epoch {epoch}", name)
    mean_q, mean_policy, _ = (totals / max(1, counts.n_theta)).tolist()
    return {"q_loss": mean_q, "policy_loss": mean_policy, "alpha": sac.log_alpha.exp().item()}


@dataclass(frozen=True)
class Evaluation:
    """Each evaluation episode's measures at its final step, its positions, and what was recorded of it."""

    image_distance: np.ndarray
    latent_distance: np.ndarray
    goal_distance: np.ndarray
    hand_distance: np.ndarray
    puck_distance: np.ndarray
    success: np.ndarray
    positions: np.ndarray
    """(episodes, path_length + 1, d) float32: the stored trajectories need a plot's precision, and float32 cuts a
    quick trial's trajectories file (50 epochs x 5 episodes x 51 steps) from ~115 KB in float64 to ~71 KB"""
    goal_positions: np.ndarray
    rollouts: Rollouts | None
    """the frames of the first `record` episodes and every episode's final images; None where none was recorded"""

    def summary(self) -> dict:
        return {name: float(getattr(self, name).mean()) for name in
                ("image_distance", "latent_distance", "goal_distance", "hand_distance", "puck_distance", "success")}


def evaluate(env: gym.Env, vae: ConvVAE, sac: SAC, episodes: int, path_length: int, record: int = 0) -> Evaluation:
    """Deterministic policy towards env-sampled goals; metrics at each episode's final step. An episode
    the env terminates early keeps its final position (and frame) for the remaining steps. `record` > 0: the
    first `record` episodes' frames, with the VAE's reconstructions, and every episode's final images; recording
    draws from no random stream, so it changes no number of the run."""
    vae.eval()
    metrics: dict[str, list] = {name: [] for name in Evaluation.__dataclass_fields__ if name != "rollouts"}
    frames, finals = [], []
    for episode in range(episodes):
        obs, info = env.reset()
        goal_image = info["goal_image"]
        z_g = _encode(vae, goal_image)[None]
        positions, observations = [info["position"]], [obs]
        terminated = truncated = False
        while not (terminated or truncated):
            z_s = _encode(vae, obs)[None]
            obs, _, terminated, truncated, info = env.step(sac.act(z_s, z_g, deterministic=True)[0].cpu().numpy())
            positions.append(info["position"])
            observations.append(obs)
        metrics["image_distance"].append(image_distance(obs, goal_image))
        metrics["latent_distance"].append(np.linalg.norm(vae.encode_mean(obs[None])[0] - z_g[0].cpu().numpy()))
        metrics["goal_distance"].append(info["goal_distance"])
        metrics["hand_distance"].append(info.get("hand_distance", info["goal_distance"]))
        metrics["puck_distance"].append(info.get("puck_distance", 0.0))
        metrics["success"].append(float(info["success"]))
        positions += [positions[-1]] * (path_length + 1 - len(positions))
        metrics["positions"].append(np.stack(positions).astype(np.float32))
        metrics["goal_positions"].append(np.asarray(info["goal_position"], dtype=np.float32))
        if episode < record:
            seen = np.stack(observations + [obs] * (path_length + 1 - len(observations)))
            frames.append(np.stack([seen, np.broadcast_to(goal_image, seen.shape), vae.reconstruct(seen)], axis=1))
        if record:
            finals.append(np.stack([obs, goal_image]))
    rollouts = Rollouts(np.stack(frames), np.stack(finals)) if record else None
    return Evaluation(**{name: np.asarray(values) for name, values in metrics.items()}, rollouts=rollouts)


def _finetune_vae(trainer: VAETrainer, buffer: LatentReplayBuffer, config: TrainConfig, epoch: int) -> ElboTerms:
    """k batches of next observations from the buffer's train half, re-encoding of every frame, then L
    on the other half."""
    for _ in range(config.vae_batches):
        _check_finite(trainer.train_step(buffer.sample_frames(config.vae_batch_size, half=0)), f"epoch {epoch}", "VAE")
    trainer.vae.eval()
    buffer.refresh_latents(trainer.vae.encode_mean)
    elbo = trainer.evaluate([buffer.sample_frames(config.elbo_batch_size, half=1) for _ in range(config.elbo_batches)])
    _check_finite(elbo.neg_elbo, f"epoch {epoch}", "test -ELBO")
    return elbo


def _check_finite(value: float, where: str, name: str) -> None:
    if not math.isfinite(value):
        raise NonFiniteLossError(f"{where}: the {name} loss is {value}; stopping (what was written is kept)")
