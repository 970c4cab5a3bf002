"""Typed recipe configs: every value of a composed hydra config checked once, before anything is built.

:func:`parse` (``parse(TrainRecipeConfig, cfg)``) returns frozen dataclasses or
raises a :class:`ConfigError` (a ValueError) listing every problem: the key,
what is valid and the value given. :func:`as_plain` turns a parsed config
back into plain containers (for checkpoints, JSON, wandb).
"""
from .recipes import CompareConfig, EvaluateConfig, PretrainEncoderConfig, RenderConfig, TrainRecipeConfig
from .schema import ConfigError, as_plain, option, parse, section, to_plain
from .sections import (COLLECTORS, EVALUATION_RANGES, PREFILL_POLICIES, RESIDUAL_BASES, TAICHI_ARCHS, AgentConfig,
                       AlgoConfig, BufferConfig, CollectorConfig, EncoderConfig, EnvConfig, EvaluationConfig,
                       LoggerConfig, PrefillConfig, ResidualConfig, TaichiConfig, TrainConfig, VideoConfig,
                       demonstration_problem, distribution_problem)

__all__ = ["AgentConfig", "AlgoConfig", "BufferConfig", "COLLECTORS", "CollectorConfig", "CompareConfig",
           "ConfigError", "EVALUATION_RANGES", "EncoderConfig", "EnvConfig", "EvaluateConfig", "EvaluationConfig",
           "LoggerConfig", "PREFILL_POLICIES", "PrefillConfig", "PretrainEncoderConfig", "RESIDUAL_BASES",
           "RenderConfig", "ResidualConfig", "TrainRecipeConfig", "TAICHI_ARCHS", "TaichiConfig", "TrainConfig",
           "VideoConfig", "as_plain", "demonstration_problem", "distribution_problem", "option", "parse", "section",
           "to_plain"]
