"""TorchRL environments on the simulators of :mod:`torchrl_fluid.sim`.

``make_env("Scoop2D" | "TargetedScoop2D" | "Balance3D" | "Juggle3D" | "MusicPlayer3D", batch_size=B, seed=...)``
builds a benchmark; :mod:`.common` holds what the 2D (:mod:`.base`) and 3D
(:mod:`.base3d`) env bases share; :mod:`.rewards` and :mod:`.rewards3d` hold the pure reward functions, :mod:`.tasks` the
task representation (ball rows ordered by their labels), :mod:`.distribution`
the per-episode simulator draw (:mod:`.distribution3d` in 3D), :mod:`.scripted` the hand-designed baseline
policy. The evaluation protocol over these envs is :mod:`torchrl_fluid.evaluation`.
"""
from .balance import Balance3D
from .base import FluidScoopEnv2D
from .base3d import FluidSpoutEnv3D
from .common import FluidEnvBase
from .distribution import SimulatorDistribution
from .distribution3d import SimulatorDistribution3D
from .gym import FluidGymEnv
from .gym_vector import FluidVectorEnv
from .juggle import Juggle3D
from .music import MELODIES, MusicScript, load_melody
from .music_player import MusicPlayer3D
from .registry import ENVS, ENVS_2D, ENVS_3D, make_env, valid_options
from .rewards3d import BALANCE_REWARD, BalanceRewardConfig, balance_reward
from .rewards3d import MUSIC_REWARD, MusicRewardConfig, music_reward
from .rewards import SCOOP_REWARD, TARGETED_SCOOP_REWARD, ScoopRewardConfig, scoop_reward, targeted_scoop_reward
from .scoop import Scoop2D, TargetedScoop2D
from .scripted import ScriptedScoopPolicy
from .tasks import DEFAULT_BALL_KEYS, reorder_by_task, task_order

__all__ = [
    "FluidEnvBase", "FluidSpoutEnv3D", "SimulatorDistribution3D", "Balance3D", "BalanceRewardConfig",
    "BALANCE_REWARD", "balance_reward",
    "MusicPlayer3D", "MusicScript", "MELODIES", "load_melody", "MusicRewardConfig", "MUSIC_REWARD", "music_reward",
    "FluidScoopEnv2D", "Scoop2D", "TargetedScoop2D", "SimulatorDistribution", "make_env", "ENVS", "ENVS_2D", "ENVS_3D",
    "valid_options",
    "ScoopRewardConfig", "SCOOP_REWARD", "TARGETED_SCOOP_REWARD", "scoop_reward", "targeted_scoop_reward",
    "ScriptedScoopPolicy", "DEFAULT_BALL_KEYS", "reorder_by_task", "task_order",
    "Juggle3D", "FluidGymEnv", "FluidVectorEnv",
]
