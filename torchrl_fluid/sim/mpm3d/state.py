"""What a 3D simulator reports (torch tensors on CPU)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..core.records import TensorRecord

CONTACT_KINDS_3D = ("wall", "ball", "cuboid", "strainer", "key")


@dataclass
class SimState3D(TensorRecord):
    """A snapshot of B scenes; N = max_balls, S = num_spouts, K = num_keys (0 without keys).

    Attributes:
        balls: (B, N, 13) rows (x, y, z, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz):
            position, orientation quaternion, velocity, angular velocity
            (the paper's c per ball, Table 1); empty slots are zero.
        ball_mask: (B, N) bool; ball_radius: (B, N).
        spouts: (B, S, 7) (x_X, x_Z, w_XY, their velocities, out-flux): the paper's q.
        spout_position: (B, S, 3) world nozzle positions; spout_direction: (B, S, 3).
        ball_fluid_force: (B, N, 3) mean force of the water on each ball over
            the last control step.
        contacts: (B, N, 5) bool, touched a wall / ball / cuboid face /
            strainer / key during the last control step (CONTACT_KINDS_3D).
        in_cuboid: (B, N) bool, centre inside the enabled cuboid.
        key_hits: (B, K, N) int, hits of key k by ball n that began during the
            last control step; key_hit_time: (B, K, N) simulated time of the
            first such hit (0 where none).
        fluid_mass: (B,) water mass on the grid in the last substep.
        particle_count: (B,) live water particles; emitted / recycled: (B,)
            particles emitted by the spouts and drained since reset.
        time: (B,) seconds since reset; diverged: (B,) bool.
        grid_velocity: (B, 3, X, Y, Z) or None.
    """

    balls: torch.Tensor
    ball_mask: torch.Tensor
    ball_radius: torch.Tensor
    spouts: torch.Tensor
    spout_position: torch.Tensor
    spout_direction: torch.Tensor
    ball_fluid_force: torch.Tensor
    contacts: torch.Tensor
    in_cuboid: torch.Tensor
    key_hits: torch.Tensor
    key_hit_time: torch.Tensor
    fluid_mass: torch.Tensor
    particle_count: torch.Tensor
    emitted: torch.Tensor
    recycled: torch.Tensor
    time: torch.Tensor
    diverged: torch.Tensor
    grid_velocity: torch.Tensor | None = None
