"""Per-scene physical parameters of the 2D scenes, their valid ranges and checks.

Everything that the paper varies per episode (gravity, stiffness, density
ratio, spoon shape, ball count and layout) lives here as per-scene tensors, so
a simulator can take new values at reset without recompiling a kernel.
Resolution is not here: it fixes field sizes and belongs to the simulator's
config.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import torch

from ..core.checks import check_range
from ..core.params import (SceneParams, check_balls, check_below_bounds, check_finite, check_shapes, checked_num_balls,
                           cpu_copies, draw_uniform, ranges_to_draw, to_float)

# Valid ranges, wider than the paper's (its values in the comments).
VALID_RANGES: dict[str, tuple[float, float]] = {
    "gravity": (0.0, 100.0),  # paper: 10-70 (MPM), 30-50 (SPH)
    "stiffness": (50.0, 5000.0),  # paper's "Young's modulus": 500-1000
    "density_ratio": (0.2, 3.0),  # ball density / water density (paper, as fluid/solid: 0.5-1.6)
    # the paper's own quantity, water over ball density: a range of it is drawn uniformly
    # in fluid/solid and stored as density_ratio = 1 / value (so the same bounds, inverted)
    "fluid_solid_density": (1.0 / 3.0, 5.0),
    "ball_radius": (0.005, 0.1),  # in domain units (the tank is the unit square)
    "spoon_width": (0.06, 0.5),
    "spoon_height": (0.02, 0.25),
    "spoon_shear": (-1.0, 1.0),  # both walls lean the same way: a parallelogram
    "spoon_flare": (-0.5, 1.0),  # walls lean apart (>0, a bowl) or together (<0)
    "spoon_thickness": (0.005, 0.06),
    # optional, used by the SPH solver (None elsewhere): kinematic viscosity (domain units^2/s)
    # and vorticity-confinement strength (domain units/s)
    "viscosity": (0.0, 0.05),
    "vorticity": (0.0, 1.0),
}

# The ranges the paper trains on (Table 6), used by the default sampler.
# Table 6's column reads "Density Ratio 0.8-1.6" and its caption calls it the
# "fluid-to-solid density"; our density_ratio is ball over water, so the
# paper's range becomes 1/1.6-1/0.8 = 0.625-1.25 (most balls float, some rest
# on the floor), which matches the text's balls "placed statically in water".
PAPER_TRAIN_RANGES: dict[str, tuple[float, float]] = {
    "gravity": (10.0, 70.0),
    "stiffness": (500.0, 1000.0),
    "density_ratio": (0.625, 1.25),
    "spoon_shear": (-0.5, 0.5),
}

# How many density draws a scene gets: one per ball, or one per simulator (shared by its balls).
DENSITY_PER = ("ball", "simulator")

DEFAULT_BALL_RADIUS = 0.03
DEFAULT_SPOON_SHAPE = (0.2, 0.08, 0.0, 0.15, 0.025)  # width, height, shear, flare, thickness
SPOON_SHAPE_KEYS = ("spoon_width", "spoon_height", "spoon_shear", "spoon_flare", "spoon_thickness")
# the ranges that draw a parameter :meth:`SceneParams2D.default` can fix (others: their own name)
RANGES_OF_FIXED = {"density_ratio": ("density_ratio", "fluid_solid_density"), "spoon_shape": SPOON_SHAPE_KEYS}


def check_density_draw(ranges: Mapping[str, tuple[float, float]], density_per: str) -> None:
    """Raise ValueError unless ``ranges`` and ``density_per`` describe one valid density draw.

    ``density_ratio`` (ball/water) and ``fluid_solid_density`` (water/ball) draw the same
    parameter, so at most one may be given; the latter is inverted, so it must be positive;
    ``density_per`` must name one of :data:`DENSITY_PER`.
    """
    if "density_ratio" in ranges and "fluid_solid_density" in ranges:
        raise ValueError("give a range for density_ratio (ball/water) or for fluid_solid_density "
                         "(water/ball), not both; they draw the same parameter")
    if "fluid_solid_density" in ranges and ranges["fluid_solid_density"][0] <= 0:
        raise ValueError(f"range for fluid_solid_density must be positive; got {tuple(ranges['fluid_solid_density'])}")
    if density_per not in DENSITY_PER:
        raise ValueError(f"density_per must be one of {DENSITY_PER}; got {density_per!r}")


@dataclass
class SceneParams2D(SceneParams):
    """Physical parameters for ``n`` scenes (first dim of every tensor).

    Attributes:
        gravity: (n,) magnitude of gravity, pointing to -y.
        stiffness: (n,) bulk stiffness of the weakly compressible water
            (the paper's Young's modulus): pressure = stiffness * (1 - J).
        num_balls: (n,) int, balls present, at most the simulator's ``max_balls``.
        density_ratio: (n, max_balls) ball density over water density.
        ball_radius: (n, max_balls) radii.
        spoon_shape: (n, 5) width, wall height, shear, flare, thickness
            (see :mod:`torchrl_fluid.sim.scene2d.spoon`).
        ball_position: optional (n, max_balls, 2) initial centres; ``None``
            draws a non-overlapping layout at the water surface.
        spoon_pose: optional (n, 3) initial (x, y, angle); ``None`` puts the
            spoon above the water at the tank's centre.
        viscosity: optional (n,) kinematic viscosity of the water; ``None``
            keeps the simulator's default (the SPH solver reads it, MPM ignores it).
        vorticity: optional (n,) vorticity-confinement strength; ``None``
            keeps the simulator's default (SPH only).
    """

    gravity: torch.Tensor
    stiffness: torch.Tensor
    num_balls: torch.Tensor
    density_ratio: torch.Tensor
    ball_radius: torch.Tensor
    spoon_shape: torch.Tensor
    ball_position: torch.Tensor | None = None
    spoon_pose: torch.Tensor | None = None
    viscosity: torch.Tensor | None = None
    vorticity: torch.Tensor | None = None

    @classmethod
    def default(
        cls,
        n: int,
        max_balls: int = 6,
        num_balls: int = 5,
        gravity: float = 40.0,
        stiffness: float = 800.0,
        density_ratio: float = 1.2,
        ball_radius: float = DEFAULT_BALL_RADIUS,
        spoon_shape: tuple[float, ...] = DEFAULT_SPOON_SHAPE,
    ) -> "SceneParams2D":
        """The same values in every scene (defaults: middle of the paper's ranges)."""
        return cls(
            gravity=torch.full((n,), float(gravity)),
            stiffness=torch.full((n,), float(stiffness)),
            num_balls=torch.full((n,), int(num_balls), dtype=torch.int64),
            density_ratio=torch.full((n, max_balls), float(density_ratio)),
            ball_radius=torch.full((n, max_balls), float(ball_radius)),
            spoon_shape=torch.tensor(spoon_shape, dtype=torch.float32).expand(n, 5).clone(),
        )

    @classmethod
    def sample(
        cls,
        n: int,
        generator: torch.Generator | None = None,
        max_balls: int = 6,
        num_balls: int = 5,
        ranges: Mapping[str, tuple[float, float]] | None = None,
        density_per: str = "ball",
        **fixed,
    ) -> "SceneParams2D":
        """Draw each parameter uniformly from ``ranges`` (default: the paper's training ranges).

        Keys of ``ranges``: gravity, stiffness, density_ratio, ball_radius and
        the ``spoon_*`` shape keys; a key that is absent keeps its default.
        ``fluid_solid_density`` instead of ``density_ratio`` draws the paper's
        quantity (water over ball density) uniformly and stores its inverse:
        the paper's 0.8-1.6 so makes 25% of draws sink, against 40% for
        ``density_ratio`` drawn uniformly in 0.625-1.25.
        ``density_per``: ``"ball"`` (the default) draws one density per ball;
        ``"simulator"`` one per scene, shared by all its balls (the paper lists
        the density ratio among a simulator's parameters).
        ``fixed`` overrides :meth:`default`'s values, and a parameter it names
        is not drawn, even where ``ranges`` (or the default ranges) give it a
        range: a fixed ``density_ratio`` also stops a ``fluid_solid_density``
        draw, a fixed ``spoon_shape`` every ``spoon_*`` draw.
        """
        ranges = ranges_to_draw(ranges, PAPER_TRAIN_RANGES, VALID_RANGES, fixed, drawn_by=RANGES_OF_FIXED)
        check_density_draw(ranges, density_per)
        p = cls.default(n, max_balls=max_balls, num_balls=num_balls, **fixed)

        def draw(key, shape):
            return draw_uniform(ranges, key, shape, generator)

        if "gravity" in ranges:
            p.gravity = draw("gravity", (n,))
        if "stiffness" in ranges:
            p.stiffness = draw("stiffness", (n,))
        density_shape = (n, max_balls) if density_per == "ball" else (n, 1)
        if "density_ratio" in ranges:
            p.density_ratio = draw("density_ratio", density_shape).expand(n, max_balls).clone()
        elif "fluid_solid_density" in ranges:
            p.density_ratio = (1.0 / draw("fluid_solid_density", density_shape)).expand(n, max_balls).clone()
        if "ball_radius" in ranges:
            p.ball_radius = draw("ball_radius", (n, max_balls))
        for col, key in enumerate(SPOON_SHAPE_KEYS):
            if key in ranges:
                p.spoon_shape[:, col] = draw(key, (n,))
        for key in ("viscosity", "vorticity"):
            if key in ranges:
                setattr(p, key, draw(key, (n,)))
        return p

    def validate(self, max_balls: int, min_thickness: float = 0.0, max_stiffness: float | None = None,
                 max_gravity: float | None = None, min_radius: float = 0.0) -> "SceneParams2D":
        """Check shapes, dtypes and ranges; return a float32/int64 copy on CPU.

        Raises ValueError naming the parameter, what it was and what is valid.
        ``max_stiffness``/``max_gravity`` are the simulator's time-step bounds;
        ``min_thickness``/``min_radius`` its resolution limits.
        """
        n = self.n
        out = cpu_copies(self)
        check_shapes(out, {
            "gravity": (n,), "stiffness": (n,), "num_balls": (n,),
            "density_ratio": (n, max_balls), "ball_radius": (n, max_balls), "spoon_shape": (n, 5),
            "ball_position": (n, max_balls, 2), "spoon_pose": (n, 3),
            "viscosity": (n,), "vorticity": (n,),
        }, f"scenes={n}, max_balls={max_balls}")
        out["num_balls"] = checked_num_balls(out["num_balls"], max_balls)
        to_float(out, ("gravity", "stiffness", "density_ratio", "ball_radius", "spoon_shape", "ball_position",
                       "spoon_pose", "viscosity", "vorticity"))
        for key in ("gravity", "stiffness", "viscosity", "vorticity"):
            if out[key] is not None:
                check_range(key, out[key], *VALID_RANGES[key])
        check_balls(out, VALID_RANGES, max_balls, min_radius)
        for col, key in enumerate(SPOON_SHAPE_KEYS):
            lo, hi = VALID_RANGES[key]
            if key == "spoon_thickness":
                lo = max(lo, min_thickness)
            check_range(key, out["spoon_shape"][:, col], lo, hi)
        check_below_bounds(out, {"stiffness": max_stiffness, "gravity": max_gravity})
        check_finite(out, ("ball_position", "spoon_pose"))
        return SceneParams2D(**out)
