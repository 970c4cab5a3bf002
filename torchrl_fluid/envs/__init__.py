"""TorchRL environments on the simulators of :mod:`torchrl_fluid.sim`.

``make_env("Scoop2D" | "TargetedScoop2D", batch_size=B, seed=...)`` builds a
benchmark; :mod:`.rewards` holds the pure reward functions,
:mod:`.distribution` the per-episode simulator draw, :mod:`.scripted` the
hand-designed baseline policy, :mod:`.evaluation` the paper's protocol,
:mod:`.layouts` what the protocol's targeted-scooping start layouts allow.
"""
from .base import FluidScoopEnv2D
from .distribution import SimulatorDistribution
from .evaluation import (EvaluationResult, can_pair, comparison_table, evaluate, paired_difference, paired_table,
                         protocol_resets, record_episode, without_episodes)
from .layouts import protocol_start_layouts, start_layouts, successes_by_layout, targeted_layout_statistics
from .registry import ENVS, make_env
from .rewards import SCOOP_REWARD, TARGETED_SCOOP_REWARD, ScoopRewardConfig, scoop_reward, targeted_scoop_reward
from .scoop import Scoop2D, TargetedScoop2D
from .scripted import ScriptedScoopPolicy

__all__ = [
    "FluidScoopEnv2D", "Scoop2D", "TargetedScoop2D", "SimulatorDistribution", "make_env", "ENVS",
    "ScoopRewardConfig", "SCOOP_REWARD", "TARGETED_SCOOP_REWARD", "scoop_reward", "targeted_scoop_reward",
    "ScriptedScoopPolicy", "evaluate", "record_episode", "EvaluationResult", "comparison_table",
    "can_pair", "paired_difference", "paired_table", "without_episodes", "protocol_resets",
    "start_layouts", "protocol_start_layouts", "targeted_layout_statistics", "successes_by_layout",
]
