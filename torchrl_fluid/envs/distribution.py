"""The distribution of simulators an env draws from at every episode: the paper's z.

Physical parameters (gravity, stiffness, density ratio, ball radius, spoon
shape) are drawn uniformly from ranges; the resolution and solver are drawn
uniformly from finite sets (each (solver, resolution) pair is a simulator
built once, see :class:`torchrl_fluid.sim.pool.SimulatorPool2D`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import torch

from ..sim import PAPER_TRAIN_RANGES, RESOLUTION_RANGE, SPOON_SHAPE_KEYS, VALID_RANGES, SceneParams2D, check_density_draw

# Fixed (non-drawn) values SceneParams2D.default accepts.
FIXED_KEYS = ("gravity", "stiffness", "density_ratio", "ball_radius", "spoon_shape")


@dataclass
class SimulatorDistribution:
    """Where each episode's simulator comes from.

    Attributes:
        ranges: ``{name: (low, high)}`` drawn uniformly per episode (per ball
            for density_ratio and ball_radius). Valid names: gravity,
            stiffness, density_ratio, ball_radius and the spoon shape keys
            spoon_width, spoon_height, spoon_shear, spoon_flare,
            spoon_thickness. Default: the paper's Table 6 training ranges
            (gravity 10-70, stiffness 500-1000, ball/water density ratio
            0.625-1.25, i.e. the paper's fluid-to-solid 0.8-1.6,
            parallelogram spoons with shear -0.5..0.5).
        fixed: values for parameters not drawn (see SceneParams2D.default); a
            parameter named here is not drawn even where ``ranges`` names it.
        resolutions: grid resolutions drawn per episode (paper: 128-192 for
            training, 512 for test).
        solvers: solver names drawn per episode ("mpm"; "sph" once registered).
        density_per: ``"ball"`` (default) draws one density ratio per ball;
            ``"simulator"`` one per episode, shared by its balls. With
            ``ranges`` giving ``fluid_solid_density: [0.8, 1.6]`` in place of
            ``density_ratio``, it is the literal reading of the paper's Table 6
            (see :meth:`SceneParams2D.sample`).
    """

    ranges: dict = field(default_factory=lambda: dict(PAPER_TRAIN_RANGES))
    fixed: dict = field(default_factory=dict)
    resolutions: tuple = (128,)
    solvers: tuple = ("mpm",)
    density_per: str = "ball"

    def __post_init__(self):
        self.ranges = {k: (float(v[0]), float(v[1])) for k, v in dict(self.ranges).items()}
        self.fixed = dict(self.fixed)
        if isinstance(self.resolutions, int):
            self.resolutions = (self.resolutions,)
        if isinstance(self.solvers, str):
            self.solvers = (self.solvers,)
        self.resolutions = tuple(self.resolutions)
        self.solvers = tuple(str(s) for s in self.solvers)
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the bad key, its value and what is valid."""
        for key, (lo, hi) in self.ranges.items():
            if key not in VALID_RANGES:
                raise ValueError(f"unknown range {key!r}; valid keys: {sorted(VALID_RANGES)}")
            vlo, vhi = VALID_RANGES[key]
            if not (lo <= hi):
                raise ValueError(f"range {key} must have low <= high; got ({lo}, {hi})")
            if lo < vlo or hi > vhi:
                raise ValueError(f"range {key}=({lo}, {hi}) must lie within the valid range [{vlo}, {vhi}]")
        check_density_draw(self.ranges, self.density_per)
        for key in self.fixed:
            if key not in FIXED_KEYS:
                raise ValueError(f"unknown fixed parameter {key!r}; valid keys: {list(FIXED_KEYS)}")
        if not self.resolutions:
            raise ValueError("resolutions must name at least one resolution")
        lo, hi = RESOLUTION_RANGE
        for r in self.resolutions:
            if not isinstance(r, int) or isinstance(r, bool) or not lo <= r <= hi:
                raise ValueError(f"resolutions must be ints in [{lo}, {hi}]; got {r!r}")
        if len(set(self.resolutions)) != len(self.resolutions):
            raise ValueError(f"resolutions must not repeat; got {self.resolutions}")
        if not self.solvers:
            raise ValueError("solvers must name at least one solver")
        if len(set(self.solvers)) != len(self.solvers):
            raise ValueError(f"solvers must not repeat; got {self.solvers}")

    @property
    def variants(self) -> list[tuple[str, int]]:
        """Every (solver, resolution) pair an episode may draw."""
        return [(s, r) for s in self.solvers for r in self.resolutions]

    def sample(self, n: int, num_balls: int, max_balls: int, generator: torch.Generator | None = None
               ) -> tuple[SceneParams2D, torch.Tensor]:
        """Draw ``n`` scenes' parameters and their variant indices (into :attr:`variants`)."""
        params = SceneParams2D.sample(n, generator=generator, max_balls=max_balls, num_balls=num_balls,
                                      ranges=self.ranges, density_per=self.density_per, **self.fixed)
        variant = torch.randint(len(self.variants), (n,), generator=generator)
        return params, variant

    @classmethod
    def from_config(cls, cfg: Mapping | "SimulatorDistribution" | None) -> "SimulatorDistribution":
        """Build from a mapping (e.g. a hydra config) or pass an instance through."""
        if cfg is None:
            return cls()
        if isinstance(cfg, SimulatorDistribution):
            return cfg
        cfg = {k: v for k, v in dict(cfg).items() if v is not None}  # null (hydra): the default
        unknown = set(cfg) - {"ranges", "fixed", "resolutions", "solvers", "density_per"}
        if unknown:
            raise ValueError(f"unknown simulator-distribution keys {sorted(unknown)}; "
                             "valid: ranges, fixed, resolutions, solvers, density_per")
        return cls(**cfg)


PARAM_KEYS = ("gravity", "stiffness", "density_ratio", "ball_radius", "spoon_shape")
SHAPE_COLUMNS = SPOON_SHAPE_KEYS
