"""Per-scene physical parameters of the 3D spout scenes, their valid ranges and checks.

Like :mod:`torchrl_fluid.sim.scene2d.params` for 2D: everything that may change per
episode (gravity, stiffness, jet speed, balls, initial spout poses, the
confining cuboid) is a per-scene tensor, so a simulator takes new values at
reset without recompiling. Lengths are metres in the simulator's domain
(default 1.6 x 0.96 x 0.64, x:y:z = 5:3:2), y is up, water density is 1.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import torch

from ..core.checks import check_range
from ..core.params import (SceneParams, check_balls, check_below_bounds, check_finite, check_shapes, checked_num_balls,
                           cpu_copies, draw_uniform, ranges_to_draw, to_float)

# Valid ranges (ours: the paper gives no physical ranges for its 3D scenes).
VALID_RANGES_3D: dict[str, tuple[float, float]] = {
    "gravity": (0.0, 50.0),
    "stiffness": (50.0, 5000.0),  # pressure = stiffness * (1 - J)
    "jet_speed": (0.5, 12.0),  # speed of the water leaving a spout, m/s
    "density_ratio": (0.1, 3.0),  # ball density / water density
    "ball_radius": (0.01, 0.2),
}

# What the default sampler draws from (10 simulators per the paper's Table 10 setup).
TRAIN_RANGES_3D: dict[str, tuple[float, float]] = {
    "gravity": (6.0, 14.0),
    "stiffness": (300.0, 500.0),
    "density_ratio": (0.5, 1.0),
}

DEFAULT_BALL_RADIUS_3D = 0.05


@dataclass
class SceneParams3D(SceneParams):
    """Physical parameters for ``n`` scenes (first dim of every tensor).

    Attributes:
        gravity: (n,) magnitude of gravity, pointing to -y.
        stiffness: (n,) bulk stiffness of the weakly compressible water.
        jet_speed: (n,) speed of the emitted water column (the out-flux sets
            its cross-section, this its speed).
        num_balls: (n,) int, balls present (<= the simulator's ``max_balls``).
        density_ratio: (n, max_balls); ball_radius: (n, max_balls).
        ball_position: optional (n, max_balls, 3) initial centres; ``None``
            floats them on the pool, or spreads them in the cuboid (or the
            middle of the domain) when there is no pool.
        ball_velocity: optional (n, max_balls, 3) initial velocities (default 0).
        spout_pose: optional (n, num_spouts, 3) initial (x_X, x_Z, w_XY);
            ``None`` spreads the spouts along x, pointing up.
        cuboid: optional (n, 6) (x0, y0, z0, x1, y1, z1) of the region whose
            faces bounce the balls that are inside it (training aid).
        cuboid_enabled: optional (n,) bool; default: enabled where ``cuboid``
            is given.
    """

    gravity: torch.Tensor
    stiffness: torch.Tensor
    jet_speed: torch.Tensor
    num_balls: torch.Tensor
    density_ratio: torch.Tensor
    ball_radius: torch.Tensor
    ball_position: torch.Tensor | None = None
    ball_velocity: torch.Tensor | None = None
    spout_pose: torch.Tensor | None = None
    cuboid: torch.Tensor | None = None
    cuboid_enabled: torch.Tensor | None = None

    @classmethod
    def default(
        cls,
        n: int,
        max_balls: int = 3,
        num_balls: int = 3,
        gravity: float = 10.0,
        stiffness: float = 400.0,
        jet_speed: float = 4.0,
        density_ratio: float = 0.8,
        ball_radius: float = DEFAULT_BALL_RADIUS_3D,
    ) -> "SceneParams3D":
        """The same values in every scene."""
        return cls(
            gravity=torch.full((n,), float(gravity)),
            stiffness=torch.full((n,), float(stiffness)),
            jet_speed=torch.full((n,), float(jet_speed)),
            num_balls=torch.full((n,), int(num_balls), dtype=torch.int64),
            density_ratio=torch.full((n, max_balls), float(density_ratio)),
            ball_radius=torch.full((n, max_balls), float(ball_radius)),
        )

    @classmethod
    def sample(
        cls,
        n: int,
        generator: torch.Generator | None = None,
        max_balls: int = 3,
        num_balls: int = 3,
        ranges: Mapping[str, tuple[float, float]] | None = None,
        **fixed,
    ) -> "SceneParams3D":
        """Draw gravity, stiffness, jet_speed, density_ratio, ball_radius uniformly from ``ranges``.

        ``fixed`` overrides :meth:`default`'s values, and a parameter it names
        is not drawn, even where ``ranges`` (or the default ranges) name it.
        """
        ranges = ranges_to_draw(ranges, TRAIN_RANGES_3D, VALID_RANGES_3D, fixed)
        p = cls.default(n, max_balls=max_balls, num_balls=num_balls, **fixed)
        shapes = {"gravity": (n,), "stiffness": (n,), "jet_speed": (n,),
                  "density_ratio": (n, max_balls), "ball_radius": (n, max_balls)}
        for key in ranges:
            setattr(p, key, draw_uniform(ranges, key, shapes[key], generator))
        return p

    def validate(self, max_balls: int, num_spouts: int, min_radius: float = 0.0,
                 max_stiffness: float | None = None, max_gravity: float | None = None,
                 max_jet_speed: float | None = None) -> "SceneParams3D":
        """Check shapes, dtypes and ranges; return a float32/int64/bool copy on CPU.

        Raises ValueError naming the parameter, what it was and what is valid.
        The ``max_*`` bounds are the simulator's time-step bounds.
        """
        n = self.n
        out = cpu_copies(self)
        check_shapes(out, {
            "gravity": (n,), "stiffness": (n,), "jet_speed": (n,), "num_balls": (n,),
            "density_ratio": (n, max_balls), "ball_radius": (n, max_balls),
            "ball_position": (n, max_balls, 3), "ball_velocity": (n, max_balls, 3),
            "spout_pose": (n, num_spouts, 3), "cuboid": (n, 6), "cuboid_enabled": (n,),
        }, f"scenes={n}, max_balls={max_balls}, spouts={num_spouts}")
        out["num_balls"] = checked_num_balls(out["num_balls"], max_balls)
        to_float(out, ("gravity", "stiffness", "jet_speed", "density_ratio", "ball_radius",
                       "ball_position", "ball_velocity", "spout_pose", "cuboid"))
        for key in ("gravity", "stiffness", "jet_speed"):
            check_range(key, out[key], *VALID_RANGES_3D[key])
        check_balls(out, VALID_RANGES_3D, max_balls, min_radius)
        check_below_bounds(out, {"stiffness": max_stiffness, "gravity": max_gravity, "jet_speed": max_jet_speed})
        check_finite(out, ("ball_position", "ball_velocity", "spout_pose", "cuboid"))
        if out["cuboid"] is not None:
            c = out["cuboid"]
            if (c[:, 3:] <= c[:, :3]).any():
                raise ValueError(f"cuboid rows must be (x0, y0, z0, x1, y1, z1) with x0 < x1, y0 < y1, z0 < z1; got {c.tolist()}")
        if out["cuboid_enabled"] is not None:
            if out["cuboid"] is None and out["cuboid_enabled"].bool().any():
                raise ValueError("cuboid_enabled is set but no cuboid is given")
            out["cuboid_enabled"] = out["cuboid_enabled"].bool()
        elif out["cuboid"] is not None:
            out["cuboid_enabled"] = torch.ones(n, dtype=torch.bool)
        return SceneParams3D(**out)
