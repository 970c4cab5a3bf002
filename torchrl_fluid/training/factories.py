"""``make_*`` factories the recipes compose: env, encoder, agent and its updater, buffer, collector, policies.

Each takes a plain mapping (a hydra config section turned into a container)
so the recipes stay short and a user can call the same factories from their
own script. Each factory parses its section with the typed configs of
:mod:`torchrl_fluid.training.config`, so an unknown key or a bad value
raises a ValueError that names the key, says what is valid and what it got.
"""
from __future__ import annotations

import functools
import logging
import os
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

import torch
from torchrl.envs import Compose, InitTracker, TransformedEnv

from ..data import TrajectoryHER, TrajectoryReplayBuffer
from ..envs import DEFAULT_BALL_KEYS, ENVS, ENVS_3D, ScriptedScoopPolicy, make_env as make_benchmark_env
from ..envs.scripted import TARGET_CHOICE_KEY
from ..envs.scripted3d import SCRIPTED_3D
from ..modules import VelocityAEConfig, VelocityAutoencoder, load_autoencoder, save_autoencoder
from ..modules.prefill import PrefillPolicy, ZeroAction, noisy_policy
from ..modules.pretrain import pretrain_autoencoder
from ..transforms import ResidualAction, TaskReorder, VelocityEncoding
from .agent import DEFAULT_OBS_KEYS, MetaSACAgent, make_meta_sac
from .config import (EVALUATION_RANGES, BufferConfig, CollectorConfig, EncoderConfig, EnvConfig, PrefillConfig,
                     ResidualConfig, as_plain, demonstration_problem, parse, to_plain)
from .config.recipes import mirror_problem
from .updates import MetaSACUpdater
from .velocity_fields import env_velocity_fields

log = logging.getLogger("torchrl_fluid.training")

#: Per-ball entries the task representation permutes (the drawn per-ball
#: parameters too, so the metric's radius stays with its ball).
REORDER_KEYS = (*DEFAULT_BALL_KEYS, ("sim_params", "ball_radius"), ("sim_params", "density_ratio"))
BASE_ACTION_KEY = "base_action"  # the observation of env.residual.observe_base


def _plain(cfg) -> dict:
    """A config section (hydra DictConfig, parsed config dataclass or mapping) as plain python containers."""
    cfg = to_plain(cfg)
    return as_plain(cfg) if not isinstance(cfg, Mapping) else dict(cfg)


def make_base_env(env_cfg: Mapping | EnvConfig, batch_size: int, seed: int | None = None, **overrides):
    """The benchmark env of an env config (``name`` plus :func:`torchrl_fluid.make_env` options)."""
    env = parse(EnvConfig, env_cfg, "env")
    options = env.benchmark_options() | overrides
    return make_benchmark_env(env.name, batch_size=batch_size, seed=seed, **options)


def evaluation_env_config(env_cfg: Mapping, ranges: str = "train", options: Mapping | None = None) -> dict:
    """The env config the final evaluation (and the checks) draw their unseen simulators from.

    ``ranges="train"``: the training distribution itself. ``ranges="paper"``: the
    env config's own ranges without its ``fixed`` parameters, so a controller trained
    on one fixed simulator (``experiment=sac_fixed``) is evaluated on the randomised
    simulators the other methods meet, with the env's density draw (``density_per``
    and its ranges stay as the env config gives them). ``options``
    (``evaluation.options``) replace entries of the env's ``options``, e.g.
    ``{"cuboid_enabled": False}``: Balance3D tested without the region's faces, as the paper does.
    """
    if ranges not in EVALUATION_RANGES:
        raise ValueError(f"evaluation.ranges must be one of {EVALUATION_RANGES}; got {ranges!r}")
    env_cfg = as_plain(parse(EnvConfig, env_cfg, "env"))  # new containers: the caller may change them freely
    if ranges == "paper":
        env_cfg["distribution"] = {**env_cfg.get("distribution", {}), "fixed": {}}
    if options:
        env_cfg["options"] = {**env_cfg.get("options", {}), **dict(options)}
        as_plain(parse(EnvConfig, env_cfg, "evaluation env"))  # an unknown option is named here
    return env_cfg


def make_training_env(env_cfg: Mapping, batch_size: int, seed: int | None,
                      encoder_path: str | Path | VelocityAutoencoder, task_representation: bool = True,
                      simulator_set: int | None = None, base_env=None,
                      **overrides) -> TransformedEnv:
    """The env an agent trains and is evaluated on: benchmark env, velocity encoding, task reordering,
    init tracking (the benchmark env alone is :func:`make_base_env`, by name :func:`torchrl_fluid.make_env`).

    Observations the agent reads: ``velocity_features`` (the frozen encoder's
    features; the raw field is dropped), ``spoon``, ``balls``, ``task``
    (good balls first when ``task_representation``); in 3D ``spouts``,
    ``balls`` and the benchmark's task entries (``algo.agent.obs_keys`` of its
    config), with the same encoding (Table 4's encoder). ``is_init`` marks each
    episode's first step, where :class:`~torchrl_fluid.modules.AdaptivePolicy`
    starts a fresh context (every episode is a new simulator).

    ``env_cfg["residual"]`` (``{"base": "scripted", "scale": s}``; None or
    absent: off) makes the agent's action a correction of the scripted
    controller's, :class:`~torchrl_fluid.transforms.ResidualAction`.
    ``simulator_set`` (``train.simulator_set``): each episode's simulator is
    one of that many drawn once with ``seed`` (the paper's 20), not a fresh draw.

    ``base_env``: a benchmark env of this config (:func:`make_base_env`, or the ``base_env`` of
    another env of this function) to wrap instead of building one, e.g. the scripted baseline's
    env without ``env.residual`` on the evaluation env's own simulators: Taichi compiles every
    simulator instance anew (seconds on a CPU), so two envs used one after the other can share one.
    Its simulator set and seed stay as they are; ``seed`` and ``simulator_set`` apply to a new one.
    A base env of another benchmark, batch size, distribution, ``max_steps`` or ``obs_grid`` than the
    config's is refused (ValueError naming what differs).
    """
    env = parse(EnvConfig, env_cfg, "env")
    if task_representation and env.three_d:
        raise ValueError(f"the task representation orders the scooping tasks' good balls first; {env.name} has no "
                         "such labels: set algo.task_representation=false")
    if base_env is None:
        base = make_base_env(env, batch_size, seed, **overrides)
        base.use_simulator_set(simulator_set, seed=0 if seed is None else seed)
    else:
        base = _checked_base_env(base_env, env, batch_size, simulator_set, overrides)
    encoder = encoder_path if isinstance(encoder_path, VelocityAutoencoder) else str(encoder_path)
    transforms = [VelocityEncoding(encoder, drop_input=True)]
    if task_representation:
        transforms.append(TaskReorder(REORDER_KEYS))
    transforms.append(InitTracker())
    residual = residual_transform(env.residual, base)
    if residual is not None:
        transforms.append(residual)
    return TransformedEnv(base, Compose(*transforms))


def _checked_base_env(base_env, env: EnvConfig, batch_size: int, simulator_set, overrides) -> object:
    """``base_env`` when it is a benchmark env of ``env``'s name with ``batch_size`` scenes, else a ValueError."""
    if isinstance(base_env, TransformedEnv):
        raise ValueError("base_env must be a benchmark env (a training env's .base_env), not a TransformedEnv")
    want = ENVS.get(env.name)
    if want is None or type(base_env) is not want:
        raise ValueError(f"base_env is a {type(base_env).__name__}; the config's env is {env.name}")
    if tuple(base_env.batch_size) != (batch_size,):
        raise ValueError(f"base_env has batch size {tuple(base_env.batch_size)}; asked for {batch_size} scenes")
    if overrides or simulator_set is not None:
        raise ValueError("base_env is built already: make_env options and simulator_set apply to a new env only; "
                         f"got {sorted(overrides) + (['simulator_set'] if simulator_set is not None else [])}")
    options = env.benchmark_options()
    differs = [name for name, same in (
        ("distribution", base_env.distribution == type(base_env.distribution).from_config(options.get("distribution"))),
        ("max_steps", "max_steps" not in options or base_env.max_steps == options["max_steps"]),
        ("obs_grid", "obs_grid" not in options or tuple(base_env.pool.obs_grid) == tuple(options["obs_grid"])),
    ) if not same]
    if differs:
        raise ValueError(f"base_env was built with another {', '.join(differs)} than the config's")
    return base_env


def residual_transform(residual_cfg: Mapping | ResidualConfig | None, base_env) -> ResidualAction | None:
    """The :class:`ResidualAction` of ``env.residual`` for ``base_env`` (None when the config is off)."""
    if not residual_cfg:
        return None
    cfg = parse(ResidualConfig, residual_cfg, "env.residual")
    # observe_base: the base's action is an observation the agent reads (absent in configs older than it: off)
    base_key = BASE_ACTION_KEY if cfg.observe_base else None
    # choose_target: one more action component, which ball the scripted scoop goes for (absent: off);
    # true or "rank": a rank among the good balls; "position": a place in the pool (task-blind, HER-exact)
    choose = cfg.choose_target
    choice_key = TARGET_CHOICE_KEY if choose else None
    mode = choose if isinstance(choose, str) else "rank"
    return ResidualAction(ScriptedScoopPolicy.from_env(base_env, choice_mode=mode), cfg.scale,
                          base_key=base_key, choice_key=choice_key)


def uses_residual(env) -> bool:
    """Whether ``env`` (a :func:`make_training_env` env) acts through a :class:`ResidualAction`."""
    transform = getattr(env, "transform", None)
    transforms = transform if isinstance(transform, Compose) else [transform]
    return any(isinstance(t, ResidualAction) for t in transforms)


def env_factory(env_cfg: Mapping, batch_size: int, seed: int | None, encoder_path, task_representation: bool = True,
                *, arch: str = "cpu", num_threads: int = 1, carry_encoder: bool = False,
                simulator_set: int | None = None):
    """A picklable zero-argument constructor of :func:`make_training_env` (for multi-process and Ray collectors).

    The worker starts its own Taichi runtime on ``arch`` with ``num_threads``
    threads. ``carry_encoder`` puts the velocity encoder's weights in the
    constructor itself, for workers on other machines, where the run folder's
    encoder file does not exist.
    """
    encoder = load_autoencoder(encoder_path) if carry_encoder else str(encoder_path)
    return functools.partial(_build_in_worker, _plain(env_cfg), batch_size, seed, encoder, task_representation,
                             arch, int(num_threads), simulator_set)


def _build_in_worker(env_cfg, batch_size, seed, encoder, task_representation, arch="cpu", num_threads=1,
                     simulator_set=None):
    from ..sim import init_taichi

    init_taichi(arch, num_threads=num_threads)  # a worker process starts its own Taichi runtime
    return make_training_env(env_cfg, batch_size, seed, encoder, task_representation, simulator_set=simulator_set)


# ------------------------------------------------------------------ encoder
def pretrain_encoder(env_cfg: Mapping, encoder_cfg: Mapping, out_path: str | Path, seed: int = 0) -> tuple[Path, dict]:
    """Pretrain the velocity autoencoder on random-action fields of the env, save it, return (path, history).

    ``encoder_cfg``: ``num_fields``, ``epochs``, ``env_batch_size`` (of the field
    collection env), ``lr``, ``lr_milestones``, ``mirror``, ``episode_steps``,
    ``negative_slope``. The architecture is Table 3's for the env's observation
    grid with that LeakyReLU slope. The held-out fields (a tenth as many, at
    least 8) come from other simulators than the training ones (the env
    reseeded), so ``history["val_explained"]`` measures what the encoder
    carries of fields it has not seen.
    """
    cfg = parse(EncoderConfig, encoder_cfg, "encoder")
    why = mirror_problem(parse(EnvConfig, env_cfg, "env"), cfg)
    if why:
        raise ValueError(why)
    env = make_base_env(env_cfg, cfg.env_batch_size, seed)
    gen = torch.Generator().manual_seed(int(seed))
    torch.manual_seed(int(seed))
    fields = env_velocity_fields(env, cfg.num_fields, episode_steps=cfg.episode_steps)
    env.set_seed(int(seed) + HELD_OUT_SEED_OFFSET)  # unseen simulators for the held-out fields
    held_out = env_velocity_fields(env, max(8, cfg.num_fields // 10), episode_steps=cfg.episode_steps)
    env.close()
    table = VelocityAEConfig.table4 if len(env.obs_grid) == 3 else VelocityAEConfig.table3
    arch = replace(table(env.obs_grid), negative_slope=cfg.negative_slope)
    model, history = pretrain_autoencoder(fields, arch, epochs=cfg.epochs, lr=cfg.lr, generator=gen,
                                          val_fields=held_out, lr_milestones=tuple(cfg.lr_milestones),
                                          mirror=cfg.mirror)
    history["num_fields"] = int(fields.shape[0])
    history["num_held_out"] = int(held_out.shape[0])
    return save_autoencoder(model, out_path), history


#: The held-out fields' simulators are drawn with the run's seed plus this (never the training draw's).
HELD_OUT_SEED_OFFSET = 7919


def resolve_encoder(encoder_cfg: Mapping, env_cfg: Mapping, run_dir: str | Path, seed: int = 0) -> Path:
    """The encoder file to use: ``encoder_cfg.path`` if given, else one pretrained now into the run folder.

    A given path must exist and match the env's observation grid (a clear
    error otherwise); a pretrained one is reused when the run is resumed.
    """
    cfg = parse(EncoderConfig, encoder_cfg, "encoder")  # a given path must exist
    env = parse(EnvConfig, env_cfg, "env")
    if cfg.path:
        path = Path(cfg.path)
    else:
        path = Path(run_dir) / "velocity_encoder.pt"
        if not path.is_file():
            log.info("pretraining a velocity encoder into %s", path)
            _, history = pretrain_encoder(env_cfg, cfg, path, seed)
            log.info("encoder: held-out MSE %.4g (zero-field %.4g): explains %.2f of unseen simulators' fields",
                     history.get("val_loss", float("nan")), history.get("val_zero_baseline", float("nan")),
                     history.get("val_explained", float("nan")))
    grid = env.observation_grid()
    model_grid = tuple(load_autoencoder(path).config.grid)
    if model_grid != grid:
        raise ValueError(f"the encoder at {path} maps a {model_grid} field but the env observes {grid}; "
                         f"pretrain one for this grid (recipes/pretrain_encoder.py env.obs_grid=...)")
    return path


# -------------------------------------------------------------------- agent
def make_agent(algo_cfg: Mapping, env) -> MetaSACAgent:
    """The SAC agent (with z when ``algo.use_context``) for ``env``'s specs (Table 5 widths by default):
    networks and loss; :func:`make_updater` builds what trains it."""
    cfg = _plain(algo_cfg)
    agent_cfg = dict(cfg.get("agent", {}))
    agent_cfg["use_context"] = bool(cfg.get("use_context", True))
    if "obs_keys" not in agent_cfg and BASE_ACTION_KEY in env.observation_spec.keys():
        agent_cfg["obs_keys"] = (*DEFAULT_OBS_KEYS, BASE_ACTION_KEY)  # env.residual.observe_base
    return make_meta_sac(agent_cfg, env.observation_spec, env.action_spec)


def make_updater(agent: MetaSACAgent, compile: bool = False) -> MetaSACUpdater:
    """The agent's optimiser (Adam at ``algo.agent.lr`` / ``encoder_lr``), soft target updater and update step;
    ``compile`` (``train.compile``): the losses' forward and backward by ``torch.compile``."""
    return MetaSACUpdater(agent, compile=compile)


def make_buffer(buffer_cfg: Mapping, env, agent, task_representation: bool = True, seed: int = 0) -> TrajectoryReplayBuffer:
    """The trajectory replay buffer, with trajectory HER when ``buffer.her``."""
    cfg = parse(BufferConfig, buffer_cfg, "buffer")
    her = None
    if cfg.her:
        base = env.base_env if hasattr(env, "base_env") else env
        her = TrajectoryHER(base.reward_fn, num_relabels=cfg.num_relabels,
                            ball_keys=REORDER_KEYS if task_representation else None,
                            generator=torch.Generator().manual_seed(int(seed)))
    return TrajectoryReplayBuffer(cfg.capacity, env.max_steps, agent.config.context_length, her=her,
                                  exclude_keys=agent.transient_keys)


def make_collector(collector_cfg: Mapping, env_fn, policy, frames_per_batch: int, total_frames: int, env=None,
                   **kwargs):
    """A TorchRL collector yielding whole episodes, one per scene: batch (B, max_steps) per iteration.

    ``collector.kind``: ``"single"`` (one process, the default; ``env`` is
    used as is), ``"multi"`` (``MultiSyncCollector`` over ``num_workers``
    processes, each building its env with ``env_fn``) or ``"ray"``
    (:func:`make_ray_collector`: ``RayCollector`` over ``num_workers`` Ray
    workers; needs ``ray``). The workers' batches are stacked: (workers, B,
    max_steps). Every batch starts from a reset (``reset_at_each_iter``), so
    batches are complete trajectories and a resumed run can reseed the next batch.
    The workers of ``"multi"`` hold their own copy of the policy's weights
    and buffers and take the learner's only at ``update_policy_weights_()``
    (TorchRL's atomic shared-memory scheme), so an episode is never acted by
    a network half-way through an optimiser step; Ray workers, too, take them
    only then. The collector leaves the env's transforms as they are (the env
    factory adds the InitTracker). ``kwargs`` go to the TorchRL collector
    (e.g. ``init_random_frames``).
    """
    from torchrl.collectors import Collector, MultiSyncCollector
    from torchrl.weight_update import SharedMemWeightSyncScheme

    cfg = parse(CollectorConfig, collector_cfg, "collector")
    kind = cfg.kind
    common = dict(frames_per_batch=int(frames_per_batch), total_frames=int(total_frames), reset_at_each_iter=True,
                  auto_register_policy_transforms=False) | kwargs
    if kind == "single":
        return Collector(env if env is not None else env_fn(), policy, **common)
    workers = cfg.num_workers
    if kind == "multi":
        atomic = {"weight_sync_schemes": {"policy": SharedMemWeightSyncScheme(atomic=True)}}
        return MultiSyncCollector([env_fn] * workers, policy, **(atomic | common))
    return make_ray_collector(cfg, env_fn, policy, **common)


def make_ray_collector(cfg: CollectorConfig, env_fn, policy, *, auto_register_policy_transforms: bool = False,
                       **common):
    """TorchRL's ``RayCollector`` over ``cfg.num_workers`` Ray workers, synchronous (one batch from each).

    Joins the cluster at ``cfg.address`` or starts Ray on this machine (with at
    least the CPUs the workers ask for, so that they are scheduled on a small
    machine too); each worker is a Ray actor with ``cpus_per_worker`` CPUs and
    ``gpus_per_worker`` GPUs. ``cfg.ray_options`` adds RayCollector keyword
    arguments; its ``ray_init_config``, ``remote_configs`` and
    ``collector_kwargs`` are merged over the ones made here. (TorchRL's
    ``Collector(backend="ray")`` hands single-collector options such as
    ``auto_register_policy_transforms`` to RayCollector, which takes them only
    inside ``collector_kwargs``; this builds RayCollector directly.)
    """
    try:
        import ray  # noqa: F401
    except ImportError as exc:
        raise ValueError("collector.kind=ray needs the 'ray' package (pip install -e '.[distributed]'); "
                         "use collector=single or collector=multi on one machine") from exc
    from torchrl.collectors.distributed import RayCollector

    workers = cfg.num_workers
    extra = dict(cfg.ray_options or {})
    ray_init = {"address": cfg.address}
    if cfg.address is None:  # a Ray started here: enough CPUs for every worker, no dashboard
        ray_init |= {"num_cpus": max(os.cpu_count() or 1, workers * cfg.cpus_per_worker), "include_dashboard": False}
    ray_init |= dict(extra.pop("ray_init_config", None) or {})
    remote = ({"num_cpus": cfg.cpus_per_worker, "num_gpus": cfg.gpus_per_worker}
              | dict(extra.pop("remote_configs", None) or {}))
    collector_kwargs = ({"auto_register_policy_transforms": auto_register_policy_transforms}
                        | dict(extra.pop("collector_kwargs", None) or {}))
    collector = RayCollector([env_fn] * workers, policy, num_collectors=workers, sync=True, ray_init_config=ray_init,
                             remote_configs=remote, collector_kwargs=collector_kwargs, **(common | extra))
    collector.update_policy_weights_()  # starts the weight sync from the learner's policy before the first batch
    return collector


def whole_episodes(batch) -> int:
    """How many rows of a collected (N, T) batch are one whole episode, done at its last step only.

    A row is whole when its ``("next", "step_count")`` runs 1 to T (the
    benchmark envs), or, for envs without a step count, when it carries one
    trajectory id (the collector's ``("collector", "traj_ids")``) throughout.
    """
    n, horizon = batch.shape[0], batch.shape[1]
    done = batch.get(("next", "done")).reshape(n, horizon)
    whole = done[:, -1] & ~done[:, :-1].any(-1)
    count = batch.get(("next", "step_count"), None)
    if count is not None:
        whole &= (count.reshape(n, horizon) == torch.arange(1, horizon + 1, dtype=count.dtype)).all(-1)
    else:
        ids = batch.get(("collector", "traj_ids")).reshape(n, horizon)
        whole &= (ids == ids[:, :1]).all(-1)
    return int(whole.sum())


def remote_weights_in_sync(collector, policy) -> float | None:
    """The fraction of a Ray collector's workers whose policy holds ``policy``'s weights now (None: not Ray).

    Reads each worker's policy state over Ray: a check that
    ``update_policy_weights_()`` reached every worker.
    """
    from torchrl.collectors.distributed import RayCollector

    if not isinstance(collector, RayCollector):
        return None
    mine = {k: v for k, v in policy.state_dict().items() if isinstance(v, torch.Tensor)}
    synced = 0
    states = collector.state_dict()
    for state in states:
        theirs = state.get("policy_state_dict", {})
        synced += all(k in theirs and torch.equal(theirs[k].cpu(), v.cpu()) for k, v in mine.items())
    return synced / len(states)


def make_behaviour_policy(prefill_cfg: Mapping, env, policy, prefill_frames: int, bc_weight: float = 0.0):
    """The collector's policy and its ``init_random_frames`` for ``train.prefill``.

    ``prefill.policy``: ``"random"`` (the paper: uniform actions for the first
    ``prefill_frames``, through the collector's ``init_random_frames``) or
    ``"scripted"`` (the scripted controller plus ``prefill.noise`` Gaussian
    action noise, a :class:`~torchrl_fluid.modules.prefill.PrefillPolicy`
    that the training loop switches to ``policy`` with ``finish()`` once
    ``prefill_frames`` are collected; the demonstrator goes on acting in
    ``prefill.demo_scenes`` of the batch's scenes; on a residual env, ``env.residual``, the
    scripted controller is the zero residual). ``prefill_frames`` is what is left of
    the prefill (0 on a resumed run past it). ``bc_weight`` is the agent's
    behaviour-cloning weight: it needs demonstrations to imitate.

    Returns:
        (policy for the collector, init_random_frames).
    """
    cfg = parse(PrefillConfig, prefill_cfg, "train.prefill")
    why = demonstration_problem(cfg, bc_weight)
    if why:
        raise ValueError(why)
    if cfg.policy == "random":
        return policy, int(prefill_frames)
    # on a residual env the scripted controller is the zero action (the transform adds it)
    shown = ZeroAction(env.action_spec) if uses_residual(env) else make_scripted_policy(env)
    demonstrator = noisy_policy(shown, env.action_spec, cfg.noise)
    rows = cfg.demo_scenes
    if rows > env.batch_size[0]:
        raise ValueError(f"train.prefill.demo_scenes must be in [0, env_batch_size={env.batch_size[0]}]; got {rows}")
    return PrefillPolicy(policy, demonstrator, active=prefill_frames > 0, demo_rows=rows), 0


def make_scripted_policy(env):
    """The benchmark's scripted baseline: the scripted scoop (privileged: reads ball radii, spoon shape and
    pool box from ``sim_params``), or the 3D benchmark's controller of :mod:`torchrl_fluid.envs.scripted3d`.

    ``env`` must take absolute actions: on a residual env (``env.residual``)
    the scripted action would be added to the scripted action.
    """
    if uses_residual(env):
        raise ValueError("the scripted baseline needs an env without env.residual (its actions are absolute; a "
                         "residual env already adds the scripted action): build one with residual=None")
    base = env.base_env if hasattr(env, "base_env") else env
    name = type(base).__name__
    if name in ENVS_3D:
        return SCRIPTED_3D[name].from_env(base)
    return ScriptedScoopPolicy.from_env(base)


def refuse_other_ball_counts(checkpoints: Mapping[str, str], settings: Mapping[str, tuple]) -> None:
    """ValueError if a setting changes the number of balls a checkpoint's controller was trained with.

    ``settings``: ``{name: (distribution overrides, env overrides)}``. A
    trained controller observes its own number of balls, so a setting that
    changes it (the Table 7 sweep's ``num_bad``) is for the scripted
    controller only; refused before anything runs.
    """
    from .checkpoint import load_checkpoint

    for label, path in checkpoints.items():
        trained = load_checkpoint(path)["config"]["env"]
        for name, (_, env_over) in settings.items():
            changed = {k: v for k, v in env_over.items() if trained.get(k) != v}
            if changed:
                raise ValueError(f"setting {name!r} changes {changed} but {label!r} was trained with "
                                 f"{ {k: trained.get(k) for k in changed} }: a trained controller observes its own "
                                 "number of balls; evaluate it on its own settings, the sweep with scripted=true")


def load_trained(checkpoint, batch_size: int, distribution: Mapping | None = None, seed: int | None = 0,
                 env_overrides: Mapping | None = None, options: Mapping | None = None):
    """Rebuild a trained run from its checkpoint: ``(env, agent, config)``.

    The env is the run's own (same observation grid, encoder and task
    representation) with ``distribution`` entries replaced, e.g.
    ``{"resolutions": [512]}`` or ``{"solvers": ["sph"]}`` for the transfer
    settings, and ``options`` over its ``env.options`` (``{"cuboid_enabled":
    False}``: Balance3D as the paper tests it); the agent carries the trained weights.
    """
    from .checkpoint import load_checkpoint

    ckpt = load_checkpoint(checkpoint)
    cfg = ckpt["config"]
    env_cfg = dict(cfg["env"])
    env_cfg["distribution"] = {**env_cfg.get("distribution", {}), **dict(distribution or {})}
    env_cfg.update(dict(env_overrides or {}))
    if options:
        env_cfg["options"] = {**env_cfg.get("options", {}), **dict(options)}
    encoder = Path(ckpt["encoder_path"])
    if not encoder.is_file():
        encoder = Path(checkpoint).parent / encoder.name
    if not encoder.is_file():
        raise FileNotFoundError(f"the checkpoint's velocity encoder {ckpt['encoder_path']} is gone (also not beside "
                                f"the checkpoint); it is needed to rebuild the observations")
    task_repr = bool(cfg["algo"].get("task_representation", True))
    env = make_training_env(env_cfg, batch_size, seed, encoder, task_repr)
    agent = make_agent(cfg["algo"], env)
    agent.load_state_dict(ckpt["agent"])
    agent.eval()
    return env, agent, cfg
