"""What a 2D simulator reports (torch tensors on CPU)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..core.records import TensorRecord


@dataclass
class SimState2D(TensorRecord):
    """A snapshot of B scenes. Shapes use B scenes and N = max_balls ball slots.

    Attributes:
        balls: (B, N, 6) rows (x, y, angle, vx, vy, angular velocity): the
            paper's c per ball (Table 1); empty slots are zero.
        ball_mask: (B, N) bool, slots holding a ball.
        ball_radius: (B, N).
        spoon: (B, 6) (x, y, angle, vx, vy, angular velocity): the paper's q.
        spoon_shape: (B, 5) width, height, shear, flare, thickness.
        spoon_force: (B, 2) mean force of the water on the spoon over the last
            control step; spoon_torque: (B,) its torque about the spoon's origin.
        ball_fluid_force: (B, N, 2) mean force of the water on each ball.
        in_spoon: (B, N) bool, ball centre inside the spoon's bowl.
        contacts: (B, N, 3) bool, ball touched a wall / another ball / the
            spoon during the last control step.
        fluid_mass: (B,) water mass scattered to the grid in the last substep.
        particle_count: (B,) live water particles.
        time: (B,) simulated seconds since reset.
        diverged: (B,) bool, scene frozen after divergence (its values are zeroed).
        grid_velocity: (B, 2, H, W) or None.
    """

    balls: torch.Tensor
    ball_mask: torch.Tensor
    ball_radius: torch.Tensor
    spoon: torch.Tensor
    spoon_shape: torch.Tensor
    spoon_force: torch.Tensor
    spoon_torque: torch.Tensor
    ball_fluid_force: torch.Tensor
    in_spoon: torch.Tensor
    contacts: torch.Tensor
    fluid_mass: torch.Tensor
    particle_count: torch.Tensor
    time: torch.Tensor
    diverged: torch.Tensor
    grid_velocity: torch.Tensor | None = None
