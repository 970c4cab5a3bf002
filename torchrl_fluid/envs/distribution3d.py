"""The distribution of 3D simulators an env draws from at every episode: the paper's z in 3D.

Physical parameters (gravity, stiffness, jet speed, ball/water density ratio,
ball radius) are drawn uniformly from ranges, per ball for the last two; the
resolution is drawn uniformly from a finite set, each a simulator built once
(see :class:`torchrl_fluid.sim.SimulatorPool3D`), so nothing recompiles per
episode.

Our readings (the paper's Table 10 gives only the spouts' bounds, Table 2 the
resolutions):

* **Resolution** (cells along x of the 5:3:2 box): the paper trains on
  80x48x32 ... 120x72x48. A pool holds one simulator per resolution (one
  compile each, and B scenes' fields each), so we draw from the discrete set
  (80, 100, 120): both ends of the paper's range and its middle; resolutions
  must be multiples of 5 for whole cells on every axis of the 5:3:2 box, and
  three cover the range at 25% steps without a fourth build. Test
  resolutions 320 (320x192x128) and 400 (400x240x160) are valid choices, as
  is anything from 20 to 400 in steps of 5 (coarse ones for cheap checks).
* **Gravity** 6-14 m/s^2 and **stiffness** 300-500: the simulator's
  ``TRAIN_RANGES_3D`` (about g +- 40%; stiffness up to the default
  ``max_stiffness`` that sizes the time step).
* **Density ratio** 0.5-1.0 (ball / water): ``TRAIN_RANGES_3D``; lighter
  balls than water, which two thin jets can hold in the air.
* **Jet speed** 3.5-5.0 m/s: around the simulator's default of 4 m/s, below
  the default ``max_jet_speed`` of 6; a 2.5 cm nozzle at full flux then
  pushes with 3-7x the weight of a 5 cm ball of the heaviest draw, so every
  drawn simulator can hold the balls, with different margins.
* **Ball radius**: fixed at 5 cm (not drawn); a coarse grid needs at least
  1.5 cells (6 cm at resolution 40), so cheap checks fix a larger radius.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import torch

from ..sim import TRAIN_RANGES_3D, VALID_RANGES_3D, SceneParams3D

TRAIN_RESOLUTIONS_3D = (80, 100, 120)
TEST_RESOLUTIONS_3D = (320, 400)
RESOLUTION_RANGE_3D_ENV = (20, 400)
DEFAULT_RANGES_3D = {**TRAIN_RANGES_3D, "jet_speed": (3.5, 5.0)}
FIXED_KEYS_3D = ("gravity", "stiffness", "jet_speed", "density_ratio", "ball_radius")
_TIME_STEP_BOUNDS = {"gravity": "max_gravity", "stiffness": "max_stiffness", "jet_speed": "max_jet_speed"}


@dataclass
class SimulatorDistribution3D:
    """Where each episode's 3D simulator comes from.

    Attributes:
        ranges: ``{name: (low, high)}`` drawn uniformly per episode; valid
            names: gravity, stiffness, jet_speed, density_ratio, ball_radius
            (each within ``VALID_RANGES_3D``). Default: see the module's
            docstring.
        fixed: values of parameters not drawn (see ``SceneParams3D.default``);
            a parameter named here is not drawn even where ``ranges`` names it.
        resolutions: cells along x drawn per episode, ints in [20, 400] that
            are multiples of 5 (default (80, 100, 120); test: 320 or 400).
    """

    ranges: dict = field(default_factory=lambda: dict(DEFAULT_RANGES_3D))
    fixed: dict = field(default_factory=dict)
    resolutions: tuple = TRAIN_RESOLUTIONS_3D

    def __post_init__(self):
        if not isinstance(self.ranges, Mapping):
            raise ValueError(f"ranges must be a mapping {{name: (low, high)}}; got {self.ranges!r}")
        ranges = {}
        for k, v in dict(self.ranges).items():
            if len(tuple(v)) != 2:
                raise ValueError(f"range {k} must be (low, high); got {v!r}")
            ranges[k] = (float(v[0]), float(v[1]))
        self.ranges = ranges
        self.fixed = dict(self.fixed)
        if isinstance(self.resolutions, int):
            self.resolutions = (self.resolutions,)
        self.resolutions = tuple(self.resolutions)
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the bad key, its value and what is valid."""
        for key, (lo, hi) in self.ranges.items():
            if key not in VALID_RANGES_3D:
                raise ValueError(f"unknown range {key!r}; valid keys: {sorted(VALID_RANGES_3D)}")
            vlo, vhi = VALID_RANGES_3D[key]
            if not lo <= hi:
                raise ValueError(f"range {key} must have low <= high; got ({lo}, {hi})")
            if lo < vlo or hi > vhi:
                raise ValueError(f"range {key}=({lo}, {hi}) must lie within the valid range [{vlo}, {vhi}]")
        for key, value in self.fixed.items():
            if key not in FIXED_KEYS_3D:
                raise ValueError(f"unknown fixed parameter {key!r}; valid keys: {list(FIXED_KEYS_3D)}")
            vlo, vhi = VALID_RANGES_3D[key]
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not vlo <= float(value) <= vhi:
                raise ValueError(f"fixed {key}={value!r} must be a number in the valid range [{vlo}, {vhi}]")
        if not self.resolutions:
            raise ValueError("resolutions must name at least one resolution")
        lo, hi = RESOLUTION_RANGE_3D_ENV
        for r in self.resolutions:
            if not isinstance(r, int) or isinstance(r, bool) or not lo <= r <= hi or r % 5:
                raise ValueError(f"resolutions must be ints in [{lo}, {hi}] divisible by 5 (cells along x of the 5:3:2 box; "
                                 f"train {TRAIN_RESOLUTIONS_3D}, test {TEST_RESOLUTIONS_3D}); got {r!r}")
        if len(set(self.resolutions)) != len(self.resolutions):
            raise ValueError(f"resolutions must not repeat; got {self.resolutions}")

    def check_time_step_bounds(self, cfg) -> None:
        """ValueError when a range or fixed value exceeds what ``cfg`` (an MPM3DConfig) sized its time step for."""
        for key, attr in _TIME_STEP_BOUNDS.items():
            bound = float(getattr(cfg, attr))
            top = float(self.fixed[key]) if key in self.fixed else self.ranges.get(key, (None, None))[1]
            if top is not None and top > bound:
                raise ValueError(f"{key} up to {top} exceeds the simulator's {attr}={bound} (its time step is sized "
                                 f"for it); lower the range or pass sim_kwargs={{'{attr}': {top}}}")

    @property
    def variants(self) -> list[int]:
        """Every resolution an episode may draw."""
        return list(self.resolutions)

    def sample(self, n: int, num_balls: int, max_balls: int, generator: torch.Generator | None = None
               ) -> tuple[SceneParams3D, torch.Tensor]:
        """Draw ``n`` scenes' parameters and their resolution indices (into :attr:`variants`)."""
        params = SceneParams3D.sample(n, generator=generator, max_balls=max_balls, num_balls=num_balls,
                                      ranges=self.ranges, **self.fixed)
        variant = torch.randint(len(self.resolutions), (n,), generator=generator)
        return params, variant

    @classmethod
    def from_config(cls, cfg: Mapping | "SimulatorDistribution3D" | None) -> "SimulatorDistribution3D":
        """Build from a mapping (e.g. a hydra config) or pass an instance through."""
        if cfg is None:
            return cls()
        if isinstance(cfg, SimulatorDistribution3D):
            return cfg
        if not isinstance(cfg, Mapping):
            raise ValueError(f"distribution must be a mapping or a SimulatorDistribution3D; got {type(cfg).__name__}")
        cfg = {k: v for k, v in dict(cfg).items() if v is not None}
        unknown = set(cfg) - {"ranges", "fixed", "resolutions"}
        if unknown:
            raise ValueError(f"unknown 3D simulator-distribution keys {sorted(unknown)}; valid: ranges, fixed, resolutions")
        return cls(**cfg)
