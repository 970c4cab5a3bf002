"""What fixes the 2D scenes of both solvers: the tank, the spoon's bounds (Table 9), the time step's limits.

:class:`Scene2DConfig` is the base of
:class:`~torchrl_fluid.sim.mpm2d.config.MPM2DConfig` and
:class:`~torchrl_fluid.sim.sph.config.SPH2DConfig`; each adds its solver's
settings and the substep count its stability limits give.
"""

from dataclasses import dataclass

from ..core.checks import check_batch_settings, check_bounds, check_contact_settings, check_time_step_settings, need
from .params import VALID_RANGES


# Table 9 of the paper: bounds on the spoon's pose, velocity and acceleration (x, y, angle).
TABLE9_POSITION_BOUNDS = ((0.0, 0.0, -3.0), (1.0, 1.0, 3.0))
TABLE9_VELOCITY_BOUNDS = ((-4.0, -4.0, -12.0), (4.0, 4.0, 12.0))
TABLE9_ACCELERATION_BOUNDS = ((-50.0, -50.0, -150.0), (50.0, 50.0, 150.0))

RESOLUTION_RANGE = (32, 1024)


@dataclass
class Scene2DConfig:
    """The settings every 2D solver shares: the tank, the spoon's bounds, the time step's limits.

    What these fix is fixed per simulator (field sizes, substep counts); all
    else is per scene, see SceneParams2D.

    Attributes:
        resolution: grid cells per side of the unit tank (paper: 128-192 for
            training, 512 for test; valid 32-1024).
        batch_size: number of independent scenes.
        max_balls: ball slots per scene (a scene uses ``num_balls`` of them).
        water_depth: height of the initial pool, as a fraction of the tank.
        particles_per_cell: particles per cell along each axis (2 gives 4 per
            cell); the particle count follows resolution.
        control_dt: seconds per control step (paper: 0.012).
        cfl: Courant number of the time step (see the solver's config).
        max_stiffness, max_gravity: the largest values a scene may use; the
            substep count is sized for them, so every scene's trajectory is
            independent of its batch mates.
        spoon_*_bounds: (low, high) for (x, y, angle) of the spoon's pose,
            velocity and acceleration (Table 9 of the paper).
        restitution, friction: of rigid contacts.
        arch: Taichi arch when this simulator starts the runtime.
        on_divergence: ``"raise"`` a SimulationDiverged error, or ``"flag"``
            the scene (it freezes; ``state().diverged`` says so; reset revives it).
        boundary_cells: wall thickness in cells; the tank's faces sit where
            :func:`~torchrl_fluid.sim.scene2d.layout.tank_walls` puts them, the same on both solvers.
    """

    resolution: int = 128
    batch_size: int = 1
    max_balls: int = 6
    water_depth: float = 0.3
    particles_per_cell: int = 2
    control_dt: float = 0.012
    cfl: float = 0.5
    max_stiffness: float = 1000.0
    max_gravity: float = 100.0
    spoon_position_bounds: tuple = TABLE9_POSITION_BOUNDS
    spoon_velocity_bounds: tuple = TABLE9_VELOCITY_BOUNDS
    spoon_acceleration_bounds: tuple = TABLE9_ACCELERATION_BOUNDS
    restitution: float = 0.1
    friction: float = 0.5
    arch: str = "cpu"
    on_divergence: str = "raise"
    boundary_cells: int = 3

    resolution_hint = "paper: 128-192 train, 512 test"

    def validate(self) -> "Scene2DConfig":
        """Check the shared settings (a solver's config checks its own after); returns self."""
        lo, hi = RESOLUTION_RANGE
        need(isinstance(self.resolution, int) and lo <= self.resolution <= hi,
             f"resolution must be an int in [{lo}, {hi}] ({self.resolution_hint}); got {self.resolution!r}")
        check_batch_settings(self, max_balls_limit=32)
        need(0.0 <= self.water_depth <= 0.8, f"water_depth must lie in [0, 0.8] (0 is an empty tank); got {self.water_depth}")
        check_time_step_settings(self, VALID_RANGES)
        for name in ("spoon_position_bounds", "spoon_velocity_bounds", "spoon_acceleration_bounds"):
            check_bounds(name, getattr(self, name), ("x", "y", "angle"))
        check_contact_settings(self)
        return self

    @property
    def dx(self) -> float:
        return 1.0 / self.resolution

    @property
    def reference_speed(self) -> float:
        """Largest material speed the time step allows for: the spoon's bound plus free-fall headroom."""
        vmax = max(abs(v) for v in self.spoon_velocity_bounds[0][:2] + self.spoon_velocity_bounds[1][:2])
        return vmax + 2.0

    @property
    def num_substeps(self) -> int:
        """Substeps per control step: each solver's stability limits set it (see its config)."""
        raise NotImplementedError(
            f"{type(self).__name__} has no substep count: Scene2DConfig is the shared part of a solver's config; "
            "use MPM2DConfig or SPH2DConfig (or subclass it with a num_substeps property)")

    @property
    def substep_dt(self) -> float:
        return self.control_dt / self.num_substeps
