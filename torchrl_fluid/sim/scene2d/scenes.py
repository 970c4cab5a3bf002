"""What the 2D solvers share outside their fluid: body fields and their reset, the spoon command, the state.

:class:`Scenes2D` is the base of :class:`~torchrl_fluid.sim.mpm2d.simulator.MPMSimulator2D`
and :class:`~torchrl_fluid.sim.sph.simulator.SPHSimulator2D` (their configs
derive from :class:`~.config.Scene2DConfig`). The tank, the balls and the
spoon are the same on both (the rigid funcs are in :mod:`.rigid`), so their
Taichi fields, reset, the spoon command and the :class:`SimState2D` read out
of them are written once, here. A solver adds its fluid's settings, fields
and kernels and fills in four hooks:

* ``_advance(n_steps)``: run the control steps (see :class:`~torchrl_fluid.sim.core.batching.BatchedScenes`);
* ``_reset_scenes(ids, params, init)``: write its fluid and the bodies (calling :meth:`Scenes2D._reset_bodies`);
* ``_fluid_mass()``: (B,) water mass in the tank, for :class:`SimState2D`;
* ``_solver_parameters(b)``: the solver's own entries of ``scene_parameters``.
"""

import taichi as ti
import torch

from ..core.batching import BatchedScenes
from ..core.commands import check_command
from . import layout as _layout
from .config import Scene2DConfig
from .params import SceneParams2D
from .rigid import RigidBodies2D
from .spoon import balls_in_spoon
from .state import SimState2D


@ti.data_oriented
class Scenes2D(RigidBodies2D, BatchedScenes):
    """Batched 2D scenes of balls and one spoon: the host side both 2D solvers share.

    A solver's ``__init__`` calls :meth:`_init_scenes` first, then sets
    ``min_thickness``, ``min_radius`` and ``speed_limit`` (its resolution
    limits) and allocates its fields, calling :meth:`_alloc_bodies`.
    """

    params_type = SceneParams2D
    state_type = SimState2D

    def _init_scenes(self, config_cls: type, config: Scene2DConfig | None, overrides: dict) -> None:
        """The validated config (``config`` or the defaults, with keyword overrides), the Taichi
        runtime, and the sizes every 2D solver derives from it."""
        self._init_batch(config_cls, config, overrides)
        cfg = self.cfg
        self.B, self.N, self.n = cfg.batch_size, cfg.max_balls, cfg.resolution
        self._nb = max(self.N, 1)  # ball fields keep one slot when a scene has none
        self.dx = 1.0 / cfg.resolution
        # the tank's faces, the same on both solvers (see layout.tank_walls)
        self.wall_lo, self.wall_hi = _layout.tank_walls(cfg)
        self._ball_hi = [1.0, 1.0]  # ball centres stay in the unit square
        self.P = _layout.max_particles(cfg)
        self.n_substeps = cfg.num_substeps
        self.dt = cfg.substep_dt
        self._set_spoon_bounds()

    def _set_spoon_bounds(self) -> None:
        """The spoon's velocity and position bounds (Table 9), as the rigid funcs read them."""
        cfg = self.cfg
        self._vel_lo = [float(v) for v in cfg.spoon_velocity_bounds[0]]
        self._vel_hi = [float(v) for v in cfg.spoon_velocity_bounds[1]]
        self._pos_lo = [float(v) for v in cfg.spoon_position_bounds[0]]
        self._pos_hi = [float(v) for v in cfg.spoon_position_bounds[1]]

    def _alloc_bodies(self) -> None:
        """Per-scene bookkeeping, ball and spoon fields."""
        B, Nb, f32 = self.B, self._nb, ti.f32
        self._alloc_scene_fields()
        self._alloc_balls(contact_kinds=3)  # wall, ball, spoon contact this control step
        self.btheta = ti.field(f32, shape=(B, Nb))
        # spoon
        self.s_pose = ti.Vector.field(3, f32, shape=B)
        self.s_vel = ti.Vector.field(3, f32, shape=B)
        self.s_cmd = ti.Vector.field(3, f32, shape=B)
        self.s_shape = ti.Vector.field(5, f32, shape=B)
        self.s_aabb = ti.Vector.field(4, f32, shape=B)
        self.s_impulse = ti.Vector.field(3, f32, shape=B)  # water impulse on the spoon (x, y, angular)

    @ti.func
    def _reset_bodies(self, b, q, npart: ti.template(), gravity, balls: ti.template(), spoon: ti.template()):
        """Scene ``b`` from row ``q`` of a reset's arrays: live, not diverged, time 0, bodies at rest.

        ``balls`` rows are (x, y, radius, mass, active) per slot, ``spoon`` rows
        the pose (x, y, angle) and the shape (5 numbers, see SceneParams2D).
        """
        self.n_part[b] = npart[q]
        self.gravity[b] = gravity
        self.time[b] = 0.0
        self.active[b] = 1
        self.diverged[b] = 0
        for k in range(self._nb):
            self.bx[b, k] = ti.Vector([balls[q, k, 0], balls[q, k, 1]])
            self.br[b, k] = balls[q, k, 2]
            self.bmass[b, k] = balls[q, k, 3]
            self.bactive[b, k] = ti.cast(balls[q, k, 4], ti.i32)
            self.bv[b, k] = ti.Vector([0.0, 0.0])
            self.btheta[b, k] = 0.0
            self.bomega[b, k] = 0.0
        self.s_pose[b] = ti.Vector([spoon[q, 0], spoon[q, 1], spoon[q, 2]])
        self.s_vel[b] = ti.Vector([0.0, 0.0, 0.0])
        self.s_cmd[b] = ti.Vector([0.0, 0.0, 0.0])
        self.s_shape[b] = ti.Vector([spoon[q, 3], spoon[q, 4], spoon[q, 5], spoon[q, 6], spoon[q, 7]])
        self._begin_control_step(b)  # no impulse or contact carried over
        self._update_spoon_aabb(b)

    @ti.func
    def _begin_control_step(self, b):
        """Clear scene ``b``'s water impulses and contact flags: they add up over one control step."""
        self.s_impulse[b] = ti.Vector([0.0, 0.0, 0.0])
        for k in range(self._nb):
            self.bimpulse[b, k] = ti.Vector([0.0, 0.0])
            for c in ti.static(range(3)):
                self.bcontact[b, k, c] = 0

    # ------------------------------------------------------------------ reset
    def _default_params(self, n: int) -> SceneParams2D:
        """:meth:`SceneParams2D.default` with up to five balls."""
        return SceneParams2D.default(n, max_balls=self.N, num_balls=min(5, self.N))

    def _validated(self, params: SceneParams2D) -> SceneParams2D:
        return params.validate(
            self.N, min_thickness=self.min_thickness, max_stiffness=self.cfg.max_stiffness,
            max_gravity=self.cfg.max_gravity, min_radius=self.min_radius,
        )

    def _initial_layout(self, params: SceneParams2D, generator: torch.Generator | None):
        return _layout.initial_layout(self.cfg, params, self.P, generator=generator)

    def _realised_params(self, params: SceneParams2D, init) -> SceneParams2D:
        return params.replace(ball_position=init.balls[:, : self.N, :2].clone(), spoon_pose=init.spoon[:, :3].clone())

    def _reset_scenes(self, ids: torch.Tensor, params: SceneParams2D, init) -> None:
        """Write the scenes ``ids`` from validated ``params`` and their drawn layout ``init``."""
        raise NotImplementedError

    # ------------------------------------------------------------------ command
    def _check_command(self, command) -> torch.Tensor:
        return check_command(command, self.B, self.cfg.spoon_acceleration_bounds)

    def _write_command(self, command: torch.Tensor) -> None:
        self.s_cmd.from_torch(command)

    def pool_box(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) of the initial pool: y1 is the still-water level (the same on both solvers)."""
        return _layout.pool_box(self.cfg)

    # -------------------------------------------------------------------- state
    def _solver_parameters(self, b: int) -> dict:
        p = self._params
        return {"resolution": self.n, "gravity": float(p.gravity[b]), "stiffness": float(p.stiffness[b])}

    def _body_parameters(self, b: int) -> dict:
        return {"spoon_shape": [round(float(x), 4) for x in self._params.spoon_shape[b]]}

    def _fluid_mass(self) -> torch.Tensor:
        raise NotImplementedError

    def _scene_state(self, mask: torch.Tensor) -> dict:
        """The :class:`SimState2D` entries of the balls' poses, the spoon and the water mass."""
        N = self.N
        bx = self.bx.to_torch()[:, :N]
        bv = self.bv.to_torch()[:, :N]
        balls = torch.cat([bx, self.btheta.to_torch()[:, :N, None], bv, self.bomega.to_torch()[:, :N, None]], -1)
        spoon = torch.cat([self.s_pose.to_torch(), self.s_vel.to_torch()], -1)
        shape = self.s_shape.to_torch()
        s_imp = self.s_impulse.to_torch() / self.cfg.control_dt
        radius = self.br.to_torch()[:, :N]
        return dict(
            balls=balls * mask[..., None],
            spoon=spoon,
            spoon_shape=shape,
            spoon_force=s_imp[:, :2],
            spoon_torque=s_imp[:, 2],
            in_spoon=balls_in_spoon(bx, spoon[:, :3], shape, radius) & mask,
            fluid_mass=self._fluid_mass(),
        )

    def render(self, scene: int = 0, size: int = 384):
        """An (H, W, 3) uint8 frame of one scene: water, balls (a colour each) and spoon."""
        from .render import render_scene

        return render_scene(self, scene, size=size)
