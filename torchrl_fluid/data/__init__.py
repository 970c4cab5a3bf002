"""Replay buffers for the meta-RL method: whole trajectories, context tuples, trajectory-level HER."""
from .trajectory_buffer import TrajectoryHER, TrajectoryReplayBuffer, permuted_tasks

__all__ = ["TrajectoryHER", "TrajectoryReplayBuffer", "permuted_tasks"]
