"""What fixes a 2D MLS-MPM simulator's fields and kernels: the scene's settings plus MPM's own."""

import math
from dataclasses import dataclass

from ..core.checks import need
from ..core.mpm import check_mpm_settings
from ..scene2d.config import Scene2DConfig


@dataclass
class MPM2DConfig(Scene2DConfig):
    """What fixes a 2D MPM simulator's fields and kernels (all else is per-scene, see SceneParams2D).

    Attributes (beside :class:`~torchrl_fluid.sim.scene2d.config.Scene2DConfig`'s):
        particles_per_cell: 1-4 (2 gives 4 per cell, the MLS-MPM default).
        cfl: Courant number for the time step: ``dt = cfl * dx / (c + v_ref)``
            with sound speed ``c = sqrt(max_stiffness)``.
        layout: ``"owned"``, ``"atomic"`` or ``"auto"`` (owned on CPU).
        coupling_band: how far past a ball's surface, in cells, grid nodes exchange
            normal momentum with it.
        crowd_relax: how fast, per substep, a particle's J relaxes towards the
            volume ratio that the water mass on its stencil implies where that is
            smaller (crowded particles; see ``MPMBase._next_J``). 0 lets J follow
            the velocity's divergence alone.
        crowd_tolerance: how far below J that implied ratio must be before J
            follows it (the stencil's sampling noise in settled water).
    """

    layout: str = "auto"
    coupling_band: float = 0.5
    crowd_relax: float = 0.05
    crowd_tolerance: float = 0.1

    def validate(self) -> "MPM2DConfig":
        super().validate()
        need(isinstance(self.particles_per_cell, int) and 1 <= self.particles_per_cell <= 4,
             f"particles_per_cell must be an int in [1, 4]; got {self.particles_per_cell!r}")
        check_mpm_settings(self)
        need(0.0 <= self.crowd_relax <= 1.0, f"crowd_relax must lie in [0, 1]; got {self.crowd_relax}")
        need(0.0 <= self.crowd_tolerance <= 1.0, f"crowd_tolerance must lie in [0, 1]; got {self.crowd_tolerance}")
        return self

    @property
    def num_substeps(self) -> int:
        """Substeps per control step from the CFL condition for the stiffest, heaviest allowed scene."""
        c = math.sqrt(self.max_stiffness)  # sound speed of p = E (1 - J) at unit density
        dt_sound = self.cfl * self.dx / (c + self.reference_speed)
        dt_gravity = self.cfl * math.sqrt(self.dx / self.max_gravity)
        return max(1, math.ceil(self.control_dt / min(dt_sound, dt_gravity) - 1e-9))
