"""What fixes a 2D SPH simulator's fields and kernels: the scene's settings plus SPH's own, and the paper's ranges."""

from dataclasses import dataclass

import torch

from ..core.checks import need
from ..scene2d.config import Scene2DConfig
from ..scene2d.params import VALID_RANGES

# The paper's ranges for its SPH test scenes (Table 6).
PAPER_SPH_RANGES = {"gravity": (30.0, 50.0), "density_ratio": (0.5, 1.0)}


@dataclass
class SPH2DConfig(Scene2DConfig):
    """What fixes a 2D SPH simulator's fields and kernels (all else is per-scene, see SceneParams2D).

    Attributes (beside :class:`~torchrl_fluid.sim.scene2d.config.Scene2DConfig`'s):
        resolution: cells per side of the unit tank, as for MPM: the particle
            spacing is ``1 / (2 resolution)`` (the same lattice, so the same
            particle count, as MPM at this resolution), the smoothing length
            one spacing, and the neighbour grid and ``grid_velocity`` have
            ``resolution`` cells per side. 216 gives the paper's ~54K particles.
        particles_per_cell: fixed at 2 (the kernel support is one cell).
        cfl: Courant number: ``dt = cfl * h / (c + v_ref)``, ``c = sqrt(stiffness)``.
        max_viscosity: the largest viscosity a scene may use; the substep
            count is sized for it, as for ``max_stiffness`` and ``max_gravity``.
        viscosity, vorticity: defaults for scenes whose SceneParams2D leave
            ``viscosity`` / ``vorticity`` at None.
        artificial_viscosity: alpha of the viscosity floor ``alpha h c / 8``
            added to every scene's viscosity (keeps WCSPH stable at nu = 0).
        boundary_layers: boundary-particle layers per surface.
        per_scene_substeps: size each scene's time step by its own stiffness,
            gravity and viscosity (the largest step that scene's stability limits
            allow), rather than every scene's by the config's maxima. Either way a
            control step lasts ``control_dt`` in every scene.
        neighbour_skin: Verlet skin, in smoothing lengths: neighbour lists hold every
            particle within ``2 h + skin`` and are rebuilt once particles have moved
            far enough for a pair outside them to come within ``2 h``. Larger means
            fewer rebuilds and longer lists; the physics does not depend on it.
    """

    cfl: float = 0.6
    max_viscosity: float = 0.02
    viscosity: float = 0.004
    vorticity: float = 0.0
    artificial_viscosity: float = 0.05
    boundary_layers: int = 2
    per_scene_substeps: bool = True
    neighbour_skin: float = 0.5

    resolution_hint = "216 gives ~54K particles"

    def validate(self) -> "SPH2DConfig":
        super().validate()
        need(self.particles_per_cell == 2, f"particles_per_cell must be 2 for SPH (kernel support = one cell); got {self.particles_per_cell!r}")
        need(0.05 <= self.cfl <= 0.8, f"cfl must lie in [0.05, 0.8]; got {self.cfl}")
        v_lo, v_hi = VALID_RANGES["viscosity"]
        need(v_lo <= self.max_viscosity <= v_hi, f"max_viscosity must lie in [{v_lo}, {v_hi}]; got {self.max_viscosity}")
        need(v_lo <= self.viscosity <= self.max_viscosity, f"viscosity must lie in [0, max_viscosity={self.max_viscosity}]; got {self.viscosity}")
        o_lo, o_hi = VALID_RANGES["vorticity"]
        need(o_lo <= self.vorticity <= o_hi, f"vorticity must lie in [{o_lo}, {o_hi}]; got {self.vorticity}")
        need(0.0 <= self.artificial_viscosity <= 1.0, f"artificial_viscosity must lie in [0, 1]; got {self.artificial_viscosity}")
        need(isinstance(self.boundary_layers, int) and 1 <= self.boundary_layers <= 3,
             f"boundary_layers must be an int in [1, 3]; got {self.boundary_layers!r}")
        need(isinstance(self.per_scene_substeps, bool),
             f"per_scene_substeps must be True or False; got {self.per_scene_substeps!r}")
        need(0.05 <= self.neighbour_skin <= 1.0,
             f"neighbour_skin must lie in [0.05, 1] smoothing lengths; got {self.neighbour_skin}")
        return self

    @property
    def spacing(self) -> float:
        """Particle spacing = smoothing length h."""
        return 1.0 / (self.resolution * self.particles_per_cell)

    def effective_viscosity(self, viscosity: torch.Tensor, stiffness: torch.Tensor) -> torch.Tensor:
        """nu + alpha h c / 8 (float64, per scene): the kinematic viscosity the kernels apply."""
        c = torch.as_tensor(stiffness, dtype=torch.float64).sqrt()
        return torch.as_tensor(viscosity, dtype=torch.float64) + self.artificial_viscosity * self.spacing * c / 8.0

    @property
    def num_substeps(self) -> int:
        """Substeps per control step at the config's maxima: the most any scene takes."""
        one = torch.ones(1, dtype=torch.float64)
        return int(self.scene_substeps(one * self.max_stiffness, one * self.max_gravity, one * self.max_viscosity)[0])

    def scene_substeps(self, stiffness: torch.Tensor, gravity: torch.Tensor, viscosity: torch.Tensor) -> torch.Tensor:
        """(n,) substeps per control step for scenes of these parameters: the sound (CFL), force (gravity) and
        viscous limits, each at the scene's own value, or at the config's maxima without ``per_scene_substeps``."""
        if not self.per_scene_substeps:
            n = torch.ones_like(torch.as_tensor(stiffness, dtype=torch.float64))
            stiffness, gravity, viscosity = n * self.max_stiffness, n * self.max_gravity, n * self.max_viscosity
        h = self.spacing
        c = torch.as_tensor(stiffness, dtype=torch.float64).sqrt()
        dt_sound = self.cfl * h / (c + self.reference_speed)
        dt_force = 0.25 * (h / torch.as_tensor(gravity, dtype=torch.float64).clamp_min(1e-12)).sqrt()
        dt_visc = 0.125 * h * h / self.effective_viscosity(viscosity, stiffness).clamp_min(1e-12)
        dt = torch.minimum(torch.minimum(dt_sound, dt_force), dt_visc)
        return torch.ceil(self.control_dt / dt - 1e-9).clamp_min(1).long()
