"""What a 2D simulator reports, and the error it raises when a scene blows up."""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch

DIVERGENCE_REASONS = {
    1: "non-finite particle state",
    2: "particle speed above dx/dt (a particle crossed a cell in one substep)",
    3: "particle volume ratio J fell below 0.05 (extreme compression)",
    4: "non-finite or runaway ball velocity",
}


class SimulationDiverged(RuntimeError):
    """A scene's state went non-finite or ran away; names the scene and its parameters."""

    def __init__(self, scene: int, reason: str, parameters: dict):
        self.scene = scene
        self.reason = reason
        self.parameters = parameters
        super().__init__(
            f"scene {scene} diverged: {reason}. Parameters: {parameters}. "
            "Lower the stiffness or gravity, raise the resolution, or build the simulator with a "
            "smaller cfl; with on_divergence='flag' the scene is frozen and flagged instead."
        )


@dataclass
class SimState2D:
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

    def sanitized(self, rows: torch.Tensor) -> "SimState2D":
        """Zero the float entries of flagged scenes so no NaN leaves the simulator."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, torch.Tensor) and v.is_floating_point():
                v = v.clone()
                v[rows] = 0.0
            out[f.name] = v
        return replace(self, **out)

    def to_dict(self) -> dict[str, torch.Tensor]:
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}
