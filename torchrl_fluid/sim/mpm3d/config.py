"""What fixes a 3D simulator's fields and kernels: grid, batch, scene elements, bounds.

Everything that may change per episode is in :class:`~torchrl_fluid.sim.mpm3d.params.SceneParams3D`.
Units: metres and seconds; y is up; the default domain is 1.6 x 0.96 x 0.64
(x:y:z = 5:3:2, the paper's grids 80x48x32 ... 400x240x160 with cubic cells).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..core.checks import check_batch_settings, check_bounds, check_contact_settings, check_time_step_settings, need
from ..core.mpm import check_mpm_settings
from .params import VALID_RANGES_3D

DEFAULT_DOMAIN = (1.6, 0.96, 0.64)

# Table 10 of the paper: bounds on a spout's q = (x_X, x_Z, w_XY), its velocity and acceleration.
# We read positions as metres in the default domain (x in [0.2, 1.4] of 1.6, z in [0.1, 0.54] of
# 0.64: both centred), the angle as radians in the vertical X-Y plane (pi/2 points up), velocities
# in m/s and rad/s, accelerations in m/s^2 and rad/s^2.
TABLE10_POSITION_BOUNDS = ((0.2, 0.1, 1.0), (1.4, 0.54, 2.2))
TABLE10_VELOCITY_BOUNDS = ((-20.0, -10.0, -20.0), (20.0, 10.0, 20.0))
TABLE10_ACCELERATION_BOUNDS = ((-1500.0, -1000.0, -1500.0), (1500.0, 1000.0, 1500.0))

RESOLUTION_RANGE_3D = (8, 512)


@dataclass
class MPM3DConfig:
    """Configuration of an :class:`~torchrl_fluid.sim.mpm3d.simulator.MPMSimulator3D`.

    Attributes:
        resolution: cells along x (paper: 80-120 train, 320-400 test); the
            other axes follow from ``domain`` with cubic cells.
        domain: (Lx, Ly, Lz) in metres; each side must be a whole number of cells.
        batch_size, max_balls, num_spouts: field sizes.
        particles_per_cell: per axis (2 gives 8 per cell).
        max_particles: particle slots per scene; ``None``: the initial water
            plus ``jet_budget_seconds`` of full-flux emission from every spout.
        pool_depth: depth of an initial pool filling the floor (0: none).
        water_box: optional ((x0, y0, z0), (x1, y1, z1)) block of water at rest
            at the start (instead of, or with, the pool).
        control_dt: seconds per control step (paper: 0.004).
        cfl: Courant number of the time step.
        max_stiffness, max_gravity, max_jet_speed: the largest values a scene
            may use; the substep count is sized for them.
        spout_height: y of the nozzles (``None``: max(5 cm, 2 cells) above the
            floor, 8 cm in the default box at 80 cells); nozzle_radius: radius of the emitted
            column at out-flux 1 (area scales with the flux).
        spout_*_bounds: ((lo), (hi)) for (x_X, x_Z, w_XY); ``None`` for the
            position: Table 10 scaled to ``domain`` (Table 10 itself for the default).
        drain: the floor is open to water (not to balls): water that reaches
            it leaves and its particles are re-emitted by the spouts (a closed
            tank when False).
        strainer_height: y of a horizontal mesh that stops balls and lets
            water through (``None``: no strainer).
        keys: seven note keys (``num_keys``) along x, below the ceiling at
            ``key_height`` (bottom face; ``None``: 0.12 m under the top wall).
        restitution, friction: of rigid contacts.
        arch, layout, on_divergence: as for the 2D simulator.
    """

    resolution: int = 80
    domain: tuple = DEFAULT_DOMAIN
    batch_size: int = 1
    max_balls: int = 3
    num_spouts: int = 2
    particles_per_cell: int = 2
    max_particles: int | None = None
    jet_budget_seconds: float = 1.0
    pool_depth: float = 0.0
    water_box: tuple | None = None
    control_dt: float = 0.004
    cfl: float = 0.5
    max_stiffness: float = 500.0
    max_gravity: float = 20.0
    max_jet_speed: float = 6.0
    spout_height: float | None = None
    nozzle_radius: float = 0.025
    spout_position_bounds: tuple | None = None
    spout_velocity_bounds: tuple = TABLE10_VELOCITY_BOUNDS
    spout_acceleration_bounds: tuple = TABLE10_ACCELERATION_BOUNDS
    drain: bool = True
    strainer_height: float | None = None
    keys: bool = False
    num_keys: int = 7
    key_height: float | None = None
    key_thickness: float = 0.04
    restitution: float = 0.3
    friction: float = 0.3
    arch: str = "cpu"
    layout: str = "auto"
    on_divergence: str = "raise"
    boundary_cells: int = 3
    coupling_band: float = 0.5

    # ----------------------------------------------------------- derived
    @property
    def dx(self) -> float:
        return float(self.domain[0]) / self.resolution

    @property
    def grid_shape(self) -> tuple[int, int, int]:
        return tuple(int(round(float(L) / self.dx)) for L in self.domain)

    def walls(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(lo, hi) faces of the box per axis: 1.5 cells past the last wall node (as in 2D)."""
        dx = self.dx
        lo = tuple((self.boundary_cells - 1.5) * dx for _ in range(3))
        hi = tuple((n - self.boundary_cells + 0.5) * dx for n in self.grid_shape)
        return lo, hi

    @property
    def nozzle_height(self) -> float:
        if self.spout_height is not None:
            return float(self.spout_height)
        return self.walls()[0][1] + max(0.05, 2.0 * self.dx)

    @property
    def drain_height(self) -> float:
        """Water below this (the floor's face, open to water when draining) leaves; -1 in a closed tank."""
        return self.walls()[0][1] if self.drain else -1.0

    @property
    def position_bounds(self) -> tuple:
        if self.spout_position_bounds is not None:
            return tuple(tuple(float(v) for v in b) for b in self.spout_position_bounds)
        sx, sz = float(self.domain[0]) / DEFAULT_DOMAIN[0], float(self.domain[2]) / DEFAULT_DOMAIN[2]
        lo, hi = TABLE10_POSITION_BOUNDS
        wlo, whi = self.walls()
        m = self.nozzle_radius
        # scaled to the domain, and kept a nozzle radius inside the walls (a no-op for the default domain)
        return ((max(lo[0] * sx, wlo[0] + m), max(lo[1] * sz, wlo[2] + m), lo[2]),
                (min(hi[0] * sx, whi[0] - m), min(hi[1] * sz, whi[2] - m), hi[2]))

    @property
    def reference_speed(self) -> float:
        """Largest water speed the time step allows for: the jet, or a fall through the domain."""
        fall = math.sqrt(2.0 * self.max_gravity * float(self.domain[1]))
        return max(self.max_jet_speed, fall) + 1.0

    @property
    def num_substeps(self) -> int:
        c = math.sqrt(self.max_stiffness)
        dt_sound = self.cfl * self.dx / (c + self.reference_speed)
        dt_gravity = self.cfl * math.sqrt(self.dx / self.max_gravity)
        return max(1, math.ceil(self.control_dt / min(dt_sound, dt_gravity) - 1e-9))

    @property
    def substep_dt(self) -> float:
        return self.control_dt / self.num_substeps

    @property
    def key_boxes(self) -> list[tuple[float, float, float, float, float, float]]:
        """(x0, y0, z0, x1, y1, z1) of each note key, left to right along x."""
        if not self.keys:
            return []
        lo, hi = self.walls()
        y0 = self.key_height if self.key_height is not None else hi[1] - 0.12
        pitch = (hi[0] - lo[0]) / self.num_keys
        gap = 0.1 * pitch
        return [(lo[0] + k * pitch + 0.5 * gap, y0, lo[2], lo[0] + (k + 1) * pitch - 0.5 * gap,
                 y0 + self.key_thickness, hi[2]) for k in range(self.num_keys)]

    # ----------------------------------------------------------- checks
    def validate(self) -> "MPM3DConfig":
        lo_r, hi_r = RESOLUTION_RANGE_3D
        need(isinstance(self.resolution, int) and lo_r <= self.resolution <= hi_r,
             f"resolution (cells along x) must be an int in [{lo_r}, {hi_r}] (paper: 80-120 train, 400 test); got {self.resolution!r}")
        need(len(self.domain) == 3 and all(float(L) > 0 for L in self.domain),
             f"domain must be (Lx, Ly, Lz) > 0 in metres; got {self.domain!r}")
        for axis, L in zip("xyz", self.domain):
            cells = float(L) / self.dx
            need(abs(cells - round(cells)) < 1e-4 and round(cells) >= 8,
                 f"domain side {axis}={L} must be a whole number (>= 8) of cells of dx={self.dx:.5g} "
                 f"(domain[0] / resolution); got {cells:.4f} cells. At the default 5:3:2 domain use a resolution divisible by 5.")
        check_batch_settings(self, max_balls_limit=16)
        need(isinstance(self.num_spouts, int) and 0 <= self.num_spouts <= 4, f"num_spouts must be an int in [0, 4]; got {self.num_spouts!r}")
        need(isinstance(self.particles_per_cell, int) and 1 <= self.particles_per_cell <= 3,
             f"particles_per_cell must be an int in [1, 3] (per axis); got {self.particles_per_cell!r}")
        need(self.max_particles is None or (isinstance(self.max_particles, int) and self.max_particles >= 1),
             f"max_particles must be None or an int >= 1; got {self.max_particles!r}")
        need(0.0 <= self.jet_budget_seconds <= 10.0, f"jet_budget_seconds must lie in [0, 10]; got {self.jet_budget_seconds}")
        lo, hi = self.walls()
        need(0.0 <= self.pool_depth <= 0.8 * (hi[1] - lo[1]), f"pool_depth must lie in [0, {0.8 * (hi[1] - lo[1]):.3f}] m; got {self.pool_depth}")
        if self.water_box is not None:
            ok = len(self.water_box) == 2 and all(len(c) == 3 for c in self.water_box)
            need(ok, f"water_box must be ((x0, y0, z0), (x1, y1, z1)); got {self.water_box!r}")
            a, b = self.water_box
            need(all(lo[d] <= a[d] < b[d] <= hi[d] for d in range(3)),
                 f"water_box must lie inside the walls {lo} - {hi} with x0 < x1 etc.; got {self.water_box!r}")
        check_time_step_settings(self, VALID_RANGES_3D)
        check_mpm_settings(self)
        j_lo, j_hi = VALID_RANGES_3D["jet_speed"]
        need(j_lo <= self.max_jet_speed <= j_hi, f"max_jet_speed must lie in [{j_lo}, {j_hi}]; got {self.max_jet_speed}")
        y_min = max(lo[1], self.drain_height + self.dx)
        need(y_min < self.nozzle_height < hi[1],
             f"spout_height must lie in ({y_min:.3f}, {hi[1]:.3f}) (inside the walls, a cell above the drain); got {self.spout_height}")
        need(0.5 * self.dx / self.particles_per_cell <= self.nozzle_radius <= 0.25 * float(self.domain[2]),
             f"nozzle_radius must lie in [{0.5 * self.dx / self.particles_per_cell:.4f}, {0.25 * float(self.domain[2]):.4f}] m; got {self.nozzle_radius}")
        for name in ("spout_velocity_bounds", "spout_acceleration_bounds", "spout_position_bounds"):
            if getattr(self, name) is not None:
                check_bounds(name, getattr(self, name), ("x", "z", "angle"))
        (px0, pz0, _), (px1, pz1, _) = self.position_bounds
        m = self.nozzle_radius
        need(lo[0] + m <= px0 and px1 <= hi[0] - m and lo[2] + m <= pz0 and pz1 <= hi[2] - m,
             f"spout_position_bounds must keep the nozzles inside the walls x in [{lo[0] + m:.3f}, {hi[0] - m:.3f}], "
             f"z in [{lo[2] + m:.3f}, {hi[2] - m:.3f}]; got {self.position_bounds}")
        if self.strainer_height is not None:
            need(lo[1] < self.strainer_height < hi[1], f"strainer_height must lie inside the walls ({lo[1]:.3f}, {hi[1]:.3f}); got {self.strainer_height}")
        need(isinstance(self.num_keys, int) and 1 <= self.num_keys <= 16, f"num_keys must be an int in [1, 16]; got {self.num_keys!r}")
        need(0.5 * self.dx <= self.key_thickness <= 0.2, f"key_thickness must lie in [{0.5 * self.dx:.4f}, 0.2]; got {self.key_thickness}")
        if self.keys:
            y0 = self.key_boxes[0][1]
            need(lo[1] < y0 and y0 + self.key_thickness <= hi[1], f"key_height must keep the keys inside the walls ({lo[1]:.3f}, {hi[1]:.3f}); got {y0}")
        check_contact_settings(self)
        return self
