"""The whole config of each recipe (``configs/<recipe>.yaml`` after hydra's composition), typed and checked.

A recipe's first line is ``config = parse(TrainRecipeConfig, cfg)`` (or its own
schema): every value of the composed config is checked there, before a
simulator, a network or a file is made, and all problems are reported at
once (:class:`~.schema.ConfigError`, a ValueError).
"""
from __future__ import annotations

from pathlib import Path

from ...evaluation.protocol import PROTOCOLS
from .schema import option, section
from .sections import (AlgoConfig, BufferConfig, CollectorConfig, EncoderConfig, EnvConfig, EvaluationConfig,
                       LoggerConfig, TaichiConfig, TrainConfig, VideoConfig, demonstration_problem,
                       distribution_problem, frozen)


@frozen
class TrainRecipeConfig:
    """``recipes/train.py`` (``configs/scoop.yaml`` and ``configs/targeted_scoop.yaml``): train, then evaluate."""

    env: EnvConfig
    algo: AlgoConfig = section(AlgoConfig)
    buffer: BufferConfig
    collector: CollectorConfig = section(CollectorConfig)
    logger: LoggerConfig = section(LoggerConfig)
    encoder: EncoderConfig
    exp_name: str
    variant: str
    seed: int = option(0, ge=0)
    torch_threads: int | None = option(None, ge=1)
    taichi: TaichiConfig = section(TaichiConfig)
    resume: bool = True
    train: TrainConfig
    evaluation: EvaluationConfig
    video: VideoConfig = section(VideoConfig)

    def checks(self, at):
        if self.train.eval_seed == self.evaluation.seed:
            yield (f"train.eval_seed ({self.train.eval_seed}) must differ from evaluation.seed: the checks would "
                   "select the controller on the final protocol's own simulators")
        why = demonstration_problem(self.train.prefill, self.algo.agent.bc_weight)
        if why:
            yield why
        steps, context = self.env.max_steps, self.algo.agent.context_length
        if steps is not None and context is not None and context > steps:
            yield (f"algo.agent.context_length must be <= env.max_steps={steps} (it counts an episode's first "
                   f"tuples); got {context}")
        if self.env.three_d:
            if self.algo.task_representation:
                yield (f"algo.task_representation orders the scooping tasks' good balls first; {self.env.name} has "
                       "no such labels: set algo.task_representation=false")
            if self.buffer.her:
                yield (f"buffer.her relabels the scooping tasks' ball labels; for {self.env.name} use "
                       "buffer=trajectory (buffer.her=false)")
        why = mirror_problem(self.env, self.encoder)
        if why:
            yield why
        why = self.env.options_problem(self.evaluation.options, "evaluation.options")
        if why:
            yield why
        for i, setting in enumerate(self.evaluation.transfer):
            why = self.env.override_problem(setting)
            if not why and "env" in setting:  # the trained controller observes its own number of balls
                why = "the trained controller's transfer settings change the simulator only (no 'env' entry)"
            if why:
                yield f"evaluation.transfer[{i}] is not a valid distribution override: {why}"


@frozen
class EvaluateConfig:
    """``recipes/evaluate.py``: the protocol for checkpoints and/or the scripted baseline, per setting."""

    env: EnvConfig
    checkpoints: dict[str, str] | tuple[str, ...] | None = None
    scripted: bool = True
    num_simulators: int = option(ge=1)
    trials: int = option(ge=1)
    seed: int
    batch_size: int = option(ge=1)
    protocol: str = option("continual", choices=PROTOCOLS)
    settings: tuple[str, ...] = option(nonempty=True)
    setting_overrides: dict[str, dict]
    options: dict | None = None  # make_env options over the evaluated envs' own (Balance3D: cuboid_enabled: false)
    video: bool = True
    progress: bool = True
    taichi: TaichiConfig = section(TaichiConfig)

    def checks(self, at):
        why = self.env.options_problem(self.options, "options")
        if why:
            yield why
        if not self.checkpoints and not self.scripted:
            yield "nothing to evaluate: give checkpoints={label: path} and/or scripted=true"
        unknown = [s for s in self.settings if s not in self.setting_overrides]
        if unknown:
            yield f"settings names unknown settings {unknown}; defined in setting_overrides: {sorted(self.setting_overrides)}"
        for name, path in self.labelled_checkpoints().items():
            if not Path(path).is_file():
                yield f"checkpoints.{name} must name an existing checkpoint file; got {path!r}"
        for name in self.settings:
            why = self.env.override_problem(self.setting_overrides.get(name, {}))
            if why:
                yield f"setting_overrides.{name} is not a valid setting: {why}"

    def labelled_checkpoints(self) -> dict[str, str]:
        """``{label: path}``; a list of paths is labelled by each checkpoint's run folder."""
        if isinstance(self.checkpoints, tuple):
            return {Path(p).parent.name: p for p in self.checkpoints}
        return dict(self.checkpoints or {})


@frozen
class RenderConfig:
    """``recipes/render.py``: one high-resolution (or SPH) episode of a trained controller after adapting z."""

    checkpoint: str
    resolution: int
    solver: str
    adaptation_trajectories: int = option(2, ge=0)
    seed: int = 0
    size: int = option(512, ge=16)
    fps: int = option(30, ge=1)
    out: str = "render.mp4"
    taichi: TaichiConfig = section(TaichiConfig)

    def checks(self, at):
        if not Path(self.checkpoint).is_file():
            yield f"checkpoint must name an existing checkpoint file (a run's checkpoint.pt or best.pt); got {self.checkpoint!r}"
        why = distribution_problem({"resolutions": [self.resolution], "solvers": [self.solver]})
        if why:
            yield f"resolution={self.resolution}, solver={self.solver!r}: {why}"


@frozen
class PretrainEncoderConfig:
    """``recipes/pretrain_encoder.py``: the velocity autoencoder on random-action fields of an env."""

    env: EnvConfig
    encoder: EncoderConfig
    seed: int = option(0, ge=0)
    out: str = "velocity_encoder.pt"
    taichi: TaichiConfig = section(TaichiConfig)

    def checks(self, at):
        why = mirror_problem(self.env, self.encoder)
        if why:
            yield why


def mirror_problem(env: EnvConfig, encoder: EncoderConfig) -> str:
    """'' unless ``encoder.mirror`` is asked for a 3D env (mirroring flips 2D fields left to right), else why."""
    if encoder.mirror and env.three_d:
        return f"encoder.mirror flips 2D fields left to right; set encoder.mirror=false for {env.name}"
    return ""


@frozen
class CompareConfig:
    """``recipes/compare.py``: one table and overlaid curves over finished runs."""

    runs: dict[str, str] | None = None
    curves: tuple[str, ...] = ()
    title: str = ""
    paired_against: str | None = "scripted"
    out: str = "curves.png"

    def checks(self, at):
        if not self.runs:
            yield "give the runs to compare as runs={label: run folder, ...}"
