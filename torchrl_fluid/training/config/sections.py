"""The config sections the recipes share (``configs/<group>/*.yaml``), as typed, checked dataclasses.

Each field's annotation and :func:`~.schema.option` bounds say what is valid;
``checks`` adds what one field cannot say alone (a key that needs another).
The factories in :mod:`torchrl_fluid.training.factories` parse their section
with these too, so a script that calls them with a plain dict gets the same
messages as a recipe.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from ...envs import ENVS, ENVS_3D, SimulatorDistribution, SimulatorDistribution3D, valid_options
from ...sim import DEFAULT_OBSERVATION_GRID, DEFAULT_OBSERVATION_GRID_3D
from ...envs.scripted import CHOICE_MODES
from ...evaluation.protocol import PROTOCOLS
from ..logger import BACKENDS, WANDB_MODES
from .schema import option, section

COLLECTORS = ("single", "multi", "ray")
PREFILL_POLICIES = ("random", "scripted")
RESIDUAL_BASES = ("scripted",)
EVALUATION_RANGES = ("train", "paper")
#: Taichi's architectures (:func:`torchrl_fluid.sim.init_taichi`).
TAICHI_ARCHS = ("cpu", "cuda", "gpu", "vulkan", "metal")
#: the benchmark options only one of the benchmarks takes
BENCHMARK_OPTIONS = {"Scoop2D": ("num_balls",), "TargetedScoop2D": ("num_bad", "num_good")}
#: the env keys of the 2D benchmarks only (the 3D ones pass simulator options as options.sim_kwargs)
OPTIONS_2D = ("residual", "solver_kwargs")

Key = str | tuple[str, ...]  # a tensordict key: "spoon" or ["next", "spoon"]


def frozen(cls):
    """The config dataclass form: frozen (a parsed config is not edited in place), keyword-only."""
    return dataclass(frozen=True, kw_only=True)(cls)


def distribution_problem(distribution: Mapping, three_d: bool = False) -> str:
    """'' when ``distribution`` is a valid :class:`SimulatorDistribution` config (``three_d``:
    :class:`SimulatorDistribution3D`), else what is wrong."""
    try:
        (SimulatorDistribution3D if three_d else SimulatorDistribution).from_config(distribution)
    except (ValueError, TypeError) as exc:
        return str(exc)
    return ""


@frozen
class TaichiConfig:
    """``taichi``: the runtime's architecture and CPU threads (null: all cores)."""

    arch: str = option("cpu", choices=TAICHI_ARCHS)
    num_threads: int | None = option(None, ge=1)


@frozen
class ResidualConfig:
    """``env.residual``: the agent corrects the scripted controller (docs/training.md)."""

    base: str = option("scripted", choices=RESIDUAL_BASES)
    scale: float = option(gt=0)  # the correction's size, a fraction of the action range's half-width
    observe_base: bool = False
    choose_target: bool | str = option(False, choices=CHOICE_MODES)


@frozen
class EnvConfig:
    """``env``: the benchmark and its options; a null option is the benchmark's default.

    ``distribution`` is checked as :class:`~torchrl_fluid.envs.SimulatorDistribution` (2D) or
    :class:`~torchrl_fluid.envs.SimulatorDistribution3D` checks it; ``options`` holds any further
    :func:`torchrl_fluid.make_env` option of the benchmark (Balance3D's ``cuboid_enabled``,
    Juggle3D's ``keep_steps``, MusicPlayer3D's ``melodies``, a 3D env's ``sim_kwargs``, ...).
    """

    name: str = option(choices=tuple(ENVS))
    max_steps: int | None = option(None, ge=1)
    obs_grid: tuple[int, ...] | None = option(None, ge=2)
    num_balls: int | None = option(None, ge=1, le=16)
    num_bad: int | None = option(None, ge=0, le=14)
    num_good: int | None = option(None, ge=1, le=4)
    distribution: dict = option({})
    residual: ResidualConfig | None = None
    solver_kwargs: dict | None = None
    options: dict = option({})

    @property
    def three_d(self) -> bool:
        return self.name in ENVS_3D

    def observation_grid(self) -> tuple[int, ...]:
        """The ``velocity`` observation's grid: ``obs_grid``, or the benchmark's default."""
        return tuple(self.obs_grid) if self.obs_grid is not None else self._default_grid()

    def checks(self, at):
        for name, keys in BENCHMARK_OPTIONS.items():
            for key in keys:
                if name != self.name and getattr(self, key) is not None:
                    yield f"{at(key)} is an option of {name}, not of {self.name}; got {getattr(self, key)!r}"
        if self.three_d:
            for key in OPTIONS_2D:
                if getattr(self, key) is not None:
                    yield (f"{at(key)} is an option of the 2D benchmarks, not of {self.name} (null it; simulator "
                           f"options of a 3D env go in {at('options')}.sim_kwargs); got {getattr(self, key)!r}")
        if self.obs_grid is not None:
            dims, low = (3, 2) if self.three_d else (2, 4)
            if len(self.obs_grid) != dims or min(self.obs_grid) < low:
                yield (f"{at('obs_grid')} must be {dims} ints >= {low} for {self.name} "
                       f"(default {list(self._default_grid())}); "
                       f"got {list(self.obs_grid)}")
        why = self.options_problem(self.options, at("options"), own=False)
        if why:
            yield why
        why = distribution_problem(self.distribution, self.three_d)
        if why:
            yield f"{at('distribution')} is invalid: {why}"

    def options_problem(self, options: Mapping | None, where: str, own: bool = True) -> str:
        """'' when every key of ``options`` (at config path ``where``) is a make_env option of this
        benchmark, else what is wrong; ``own=False`` also refuses the keys this config has fields for."""
        valid = set(valid_options(self.name)) - (set() if own else set(_OWN_KEYS))
        unknown = sorted(set(options or {}) - valid)
        if unknown:
            return f"{where} has unknown options {unknown} for {self.name}; valid: {sorted(valid)}"
        return ""

    def _default_grid(self) -> tuple[int, ...]:
        return tuple(DEFAULT_OBSERVATION_GRID_3D if self.three_d else DEFAULT_OBSERVATION_GRID)

    def benchmark_options(self) -> dict:
        """The options of :func:`torchrl_fluid.make_env` (given ones only; ``name`` and ``residual`` are not)."""
        keys = ("max_steps", "obs_grid", "num_balls", "num_bad", "num_good", "solver_kwargs")
        out = {k: getattr(self, k) for k in keys if getattr(self, k) is not None}
        distribution = {k: v for k, v in self.distribution.items() if v is not None}  # null: the default
        if distribution:
            out["distribution"] = distribution
        return out | dict(self.options)

    def override_problem(self, overrides: Mapping) -> str:
        """'' when this env with ``overrides`` (a transfer setting) is valid, else why not.

        A setting overrides distribution keys (``resolutions``, ``solvers``,
        ``ranges``, ...) and, under ``env``, the env's ball counts
        (``num_bad``, ``num_good``, ``num_balls``; the Table 7 sweep).
        """
        distribution, env = split_setting(overrides)
        unknown = sorted(set(env) - set(SETTING_ENV_KEYS))
        if unknown:
            return f"its env overrides {unknown} are not ball counts {SETTING_ENV_KEYS}"
        for key, value in env.items():
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                return f"env.{key} must be an int >= 0; got {value!r}"
        return distribution_problem({**self.distribution, **distribution}, self.three_d)


#: The env config's own keys, which ``options`` must not repeat.
_OWN_KEYS = ("max_steps", "obs_grid", "num_balls", "num_bad", "num_good", "distribution", "solver_kwargs")


#: The env options a transfer setting may change beside the distribution (``{env: {num_bad: 6}}``).
SETTING_ENV_KEYS = ("num_bad", "num_good", "num_balls")


def split_setting(setting: Mapping) -> tuple[dict, dict]:
    """A transfer setting's (distribution overrides, env overrides): its ``env`` entry apart from the rest."""
    setting = dict(setting or {})
    return setting, dict(setting.pop("env", None) or {})


@frozen
class AgentConfig:
    """``algo.agent``: the agent's hyper-parameters (``MetaSACConfig``); a null one is the agent's default."""

    obs_keys: tuple[Key, ...] | None = option(None, nonempty=True)
    context_keys: tuple[Key, ...] | None = None
    latent_dim: int | None = option(None, ge=1)
    context_length: int | None = option(None, ge=1)
    actor_cells: tuple[int, ...] | None = option(None, ge=1, nonempty=True)
    critic_cells: tuple[int, ...] | None = option(None, ge=1, nonempty=True)
    encoder_cells: tuple[int, ...] | None = option(None, ge=1, nonempty=True)
    kl_weight: float | None = option(None, ge=0)
    gamma: float | None = option(None, gt=0, le=1)
    tau: float | None = option(None, gt=0, le=1)
    lr: float | None = option(None, gt=0)
    encoder_lr: float | None = option(None, gt=0)
    alpha_init: float | None = option(None, gt=0)
    bc_weight: float | None = option(None, ge=0)
    bc_filter: bool | None = None
    zero_mean_init: bool | None = None
    actor_delay: int | None = option(None, ge=0)
    z_key: str | None = None
    action_key: str | None = None


@frozen
class AlgoConfig:
    """``algo``: SAC with (``use_context``) or without z, the task representation, the agent."""

    name: str = "meta_sac"
    use_context: bool = True
    task_representation: bool = True
    agent: AgentConfig = section(AgentConfig)


@frozen
class BufferConfig:
    """``buffer``: whole-trajectory replay (``capacity`` trajectories) and trajectory HER."""

    capacity: int = option(ge=1)
    her: bool = False
    num_relabels: int = option(4, ge=1)


@frozen
class CollectorConfig:
    """``collector``: one process, TorchRL's MultiSyncCollector or a Ray cluster.

    The Ray keys (``kind: ray``): ``address`` of the cluster to join (None
    starts Ray on this machine), the CPUs and GPUs Ray gives each worker (its
    Taichi runtime runs ``cpus_per_worker`` threads) and ``ray_options``,
    further keyword arguments of TorchRL's ``RayCollector`` (its
    ``ray_init_config`` and ``remote_configs`` are merged over the ones the
    other keys make).
    """

    kind: str = option("single", choices=COLLECTORS)
    num_workers: int = option(2, ge=1)
    address: str | None = None
    cpus_per_worker: int = option(1, ge=1)
    gpus_per_worker: float = option(0.0, ge=0)
    ray_options: dict | None = None


@frozen
class LoggerConfig:
    """``logger``: wandb (offline by default) beside the CSV log, or the CSV log alone."""

    backend: str = option("wandb", choices=BACKENDS)
    mode: str = option("offline", choices=WANDB_MODES)
    project: str = "torchrl_fluid"


@frozen
class EncoderConfig:
    """``encoder``: a pretrained velocity encoder (``path``), or how to pretrain one into the run folder."""

    path: str | None = None
    num_fields: int = option(ge=1)
    epochs: int = option(ge=1)
    lr: float = option(1e-3, gt=0)
    env_batch_size: int = option(8, ge=1)
    episode_steps: int = option(50, ge=1)
    negative_slope: float = option(0.2, ge=0, le=1)  # of the LeakyReLU (Table 3 gives none)
    lr_milestones: tuple[float, ...] = option((), gt=0, lt=1)  # the rate drops tenfold after these fractions
    mirror: bool = False  # train on mirrored fields too (the tank's left-right symmetry)

    def checks(self, at):
        if list(self.lr_milestones) != sorted(self.lr_milestones):
            yield f"{at('lr_milestones')} must be increasing; got {list(self.lr_milestones)}"
        if self.path and not Path(self.path).is_file():
            yield (f"{at('path')} must name an existing encoder file (recipes/pretrain_encoder.py writes one), "
                   f"or be null to pretrain one into the run folder; got {self.path!r}")


@frozen
class PrefillConfig:
    """``train.prefill``: what acts in the first iterations (demonstrations or random actions)."""

    policy: str = option("random", choices=PREFILL_POLICIES)
    iterations: int = option(0, ge=0)
    noise: float = option(0.0, ge=0)
    demo_scenes: int = option(0, ge=0)

    def checks(self, at):
        if self.demo_scenes and self.policy == "random":
            yield f"{at('demo_scenes')} needs a demonstrator: use {at('policy')}=scripted or {at('demo_scenes')}=0"


def demonstration_problem(prefill: PrefillConfig, bc_weight: float | None, prefill_path: str = "train.prefill") -> str:
    """'' unless behaviour cloning (``bc_weight`` > 0) is asked for with no demonstrations to imitate, else why."""
    if (bc_weight or 0.0) > 0 and prefill.policy == "random":
        return (f"algo.agent.bc_weight={bc_weight} imitates demonstrations, and {prefill_path}.policy=random records "
                f"none: use {prefill_path}.policy=scripted or algo.agent.bc_weight=0")
    return ""


@frozen
class TrainConfig:
    """``train``: the loop's sizes, the checks on validation simulators, checkpoints and the time limit."""

    env_batch_size: int = option(ge=1)
    total_frames: int = option(ge=1)
    simulator_set: int | None = option(None, ge=1)  # None: a fresh simulator every episode
    prefill: PrefillConfig = section(PrefillConfig)
    updates_per_iteration: int = option(ge=0)
    num_trajectories: int = option(ge=1)
    steps_per_trajectory: int = option(ge=1)
    eval_every: int = option(ge=0)
    eval_simulators: int = option(ge=1)
    eval_seed: int = 2024
    keep_best: bool = False
    check_start: bool = False
    checkpoint_every: int = option(1, ge=1)
    max_wall_hours: float = option(gt=0)
    compile: bool = False  # the updates' losses by torch.compile (MetaSACUpdater)

    def checks(self, at):
        if self.compile:
            from ..updates import compile_problem  # the networks train on the CPU
            problem = compile_problem("cpu")
            if problem:
                yield f"{at('compile')}=true: {problem}, or set {at('compile')}=false"
        if self.prefill.demo_scenes > self.env_batch_size:
            yield (f"{at('prefill.demo_scenes')} must be in [0, {at('env_batch_size')}={self.env_batch_size}]; "
                   f"got {self.prefill.demo_scenes}")


@frozen
class EvaluationConfig:
    """``evaluation``: the final protocol (unseen simulators x trials) and its transfer settings."""

    num_simulators: int = option(ge=1)
    trials: int = option(ge=1)
    seed: int
    batch_size: int = option(ge=1)
    protocol: str = option("continual", choices=PROTOCOLS)
    scripted: bool = True
    ranges: str = option("train", choices=EVALUATION_RANGES)
    options: dict | None = None  # make_env options of the evaluation envs over env.options (cuboid_enabled: false)
    transfer: tuple[dict, ...] = ()


@frozen
class VideoConfig:
    """``video``: an episode of the trained controller (and the scripted one) as an mp4."""

    enabled: bool = True
    size: int = option(320, ge=16)
    fps: int = option(30, ge=1)

