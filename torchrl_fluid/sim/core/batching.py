"""Batch bookkeeping shared by every simulator: which scenes a reset names, the parameters in force,
reset, step, pause, the state read out, and the divergence check."""
from __future__ import annotations

from dataclasses import asdict

import taichi as ti
import torch

from .divergence import SimulationDiverged
from .runtime import check_generation, ensure_taichi, generation

# Loop iterations per scene in a kernel loop that gives each scene one thread. Taichi's CPU
# backend hands loop iterations to threads in blocks of up to 512 (loop_config(block_dim=...)
# does not change that), so a plain ``for b in range(B)`` runs every scene on one thread;
# spacing scenes 512 iterations apart puts each in its own block.
SCENE_STRIDE = 512


def scene_ids(env_ids, batch_size: int) -> list[int]:
    """Sorted scene indices from ``None`` (all), a (B,) bool mask, or a list/tensor of indices.

    Raises ValueError for a mask of the wrong length, indices outside
    ``[0, batch_size)`` or repeated indices.
    """
    if env_ids is None:
        return list(range(batch_size))
    t = torch.as_tensor(env_ids)
    if t.dtype == torch.bool:
        t = t.reshape(-1)
        if t.numel() != batch_size:
            raise ValueError(f"a bool env_ids mask must have {batch_size} entries (one per scene); got {t.numel()}")
        return torch.nonzero(t).flatten().tolist()
    if t.is_floating_point():
        raise ValueError(f"env_ids must be integer indices or a bool mask; got dtype {t.dtype}")
    t = t.reshape(-1).long()
    if t.numel() and (t.min() < 0 or t.max() >= batch_size):
        raise ValueError(f"env_ids must lie in [0, {batch_size - 1}]; got {t.tolist()}")
    if t.unique().numel() != t.numel():
        raise ValueError(f"env_ids must not repeat; got {t.tolist()}")
    return sorted(t.tolist())


def raise_if_diverged(sim, reasons: dict) -> None:
    """Raise SimulationDiverged for the first flagged scene when ``sim.cfg.on_divergence == "raise"``.

    ``sim`` needs a Taichi per-scene ``diverged`` field (a reason code, 0 when
    alive), ``cfg.on_divergence`` and ``scene_parameters(b)``; ``reasons`` maps
    the solver's codes to words.
    """
    flags = sim.diverged.to_torch()
    if sim.cfg.on_divergence == "raise" and (flags != 0).any():
        b = int(torch.nonzero(flags).flatten()[0])
        raise SimulationDiverged(b, reasons.get(int(flags[b]), "unknown"), sim.scene_parameters(b))


@ti.data_oriented
class BatchedScenes:
    """Bookkeeping shared by the batched simulators (2D and 3D).

    * which scenes a reset or pause names (:func:`scene_ids`);
    * :meth:`reset`: the parameters checked, the layout drawn, the scenes
      written, the parameters in force per scene updated row-wise;
    * :meth:`step`: checks, the command written, the control steps, the
      divergence check;
    * a simulator is usable only until :func:`~torchrl_fluid.sim.core.runtime.reset_taichi`
      frees its fields: its reset, step, state and pause raise after it;
    * pausing: paused scenes keep their state and cost nothing in ``step``;
      ``reset`` resumes them. A :class:`~torchrl_fluid.sim.pool.SimulatorPool2D`
      uses it to keep each env scene live in exactly one simulator;
    * :meth:`state`: the rows every state has (balls, counts, time,
      divergence, grid velocity), NaN-free.

    A simulator sets ``B``, ``N`` (ball slots), ``params_type`` and ``state_type``
    (its parameter and state dataclasses), ``divergence_reasons`` (its codes
    in words), calls :meth:`_init_batch` (which sets ``cfg``) and :meth:`_alloc_scene_fields`,
    allocates the ball fields (see :class:`.rigid.RigidBalls`), and provides:

    * ``_default_params(n)`` and ``_validated(params)`` (see :meth:`_checked_params`);
    * ``_initial_layout(params, generator)``, ``_reset_scenes(ids, params, init)``
      and ``_realised_params(params, init)`` (see :meth:`reset`);
    * ``_check_command`` (validate and clip, returning what ``_write_command``
      stores in its fields) and ``_advance(n_steps)``;
    * the func ``_begin_control_step(b)`` (clear what adds up over a control
      step), which :meth:`_k_begin` runs on every live scene;
    * ``_solver_parameters(b)`` (and optionally ``_body_parameters(b)``) for
      :meth:`scene_parameters`, ``_scene_state(mask)`` and ``grid_velocity()``
      for :meth:`state`.
    """

    divergence_reasons: dict = {}

    def _scene_ids(self, env_ids) -> list[int]:
        return scene_ids(env_ids, self.B)

    def _reset_ids(self, env_ids) -> list[int]:
        """The scenes a reset names; the first reset must name them all."""
        ids = self._scene_ids(env_ids)
        if ids and not self._has_reset and len(ids) != self.B:
            raise ValueError(f"the first reset must reset all {self.B} scenes; got env_ids for {len(ids)}")
        return ids

    def _init_batch(self, config_cls: type, config, overrides: dict) -> None:
        """The validated config (``config`` or the defaults, with keyword overrides), the Taichi runtime it
        names, and no parameters in force until the first reset."""
        cfg = config if config is not None else config_cls()
        if overrides:
            cfg = config_cls(**{**asdict(cfg), **overrides})
        self.cfg = cfg.validate()
        self.runtime = ensure_taichi(cfg.arch)
        self._generation = generation()  # the runtime generation whose fields this simulator's live in
        self._params = None
        self._has_reset = False

    def _alloc_scene_fields(self) -> None:
        """Per-scene bookkeeping: live particles, live (1) or paused/frozen (0), divergence code, time, gravity."""
        B = self.B
        self.n_part = ti.field(ti.i32, shape=B)
        self.active = ti.field(ti.i32, shape=B)
        self.diverged = ti.field(ti.i32, shape=B)
        self.time = ti.field(ti.f64, shape=B)
        self.gravity = ti.field(ti.f32, shape=B)

    def reset(self, params=None, env_ids=None, generator: torch.Generator | None = None) -> None:
        """Re-initialise some scenes (all by default) with new parameters and layouts.

        Args:
            params: parameters of the scenes being reset (first dim = their
                number), of the simulator's ``params_type``; ``None`` uses the
                simulator's defaults (see ``_default_params``).
            env_ids: which scenes: ``None`` (all), a bool mask of shape (B,)
                or a 1-D tensor/list of indices.
            generator: torch Generator for the drawn layouts.

        The scenes not named keep their whole state untouched.
        """
        check_generation(self._generation)
        ids = self._reset_ids(env_ids)
        if len(ids) == 0:
            return
        params = self._checked_params(params, len(ids))
        init = self._initial_layout(params, generator)
        ids_t = torch.as_tensor(ids, dtype=torch.int32)
        self._reset_scenes(ids_t, params, init)
        # keep the parameters (with the realised layout) for state() and error messages
        self._store_params(self._realised_params(params, init), ids_t)

    def _checked_params(self, params, n: int):
        """``params`` for ``n`` reset scenes (the defaults when None), validated against this simulator's limits."""
        if params is None:
            params = self._default_params(n)
        if not isinstance(params, self.params_type):
            raise ValueError(f"params must be a {self.params_type.__name__}; got {type(params).__name__}")
        if params.n != n:
            raise ValueError(f"params describe {params.n} scenes but {n} scenes are being reset")
        return self._validated(params)

    def _store_params(self, realised, ids: torch.Tensor) -> None:
        """Record the realised parameters of the reset scenes ``ids``."""
        if self._params is None:
            self._params = realised
        else:
            for key, value in realised.to_dict().items():
                mine = getattr(self._params, key)
                if mine is None:
                    mine = torch.zeros((self.B,) + tuple(value.shape[1:]), dtype=value.dtype)
                    setattr(self._params, key, mine)
                mine[ids.long()] = value
        self._has_reset = True

    @property
    def params(self):
        """The parameters in force per scene, with realised initial layouts."""
        if self._params is None:
            raise RuntimeError("call reset() first")
        return self._params

    def step(self, command: torch.Tensor, n_steps: int = 1) -> None:
        """Advance every live scene by ``n_steps`` control steps of ``control_dt`` seconds.

        Args:
            command: held for the steps and clipped to the config's bounds. 2D
                simulators: (B, 3) spoon accelerations (x, y, angle) in world
                units. :class:`~torchrl_fluid.sim.mpm3d.simulator.MPMSimulator3D`:
                (B, num_spouts, 4), per spout the accelerations of (x_X, x_Z,
                w_XY) and the out-flux in [0, 1].
            n_steps: control steps to take with this command.

        Raises:
            ValueError: wrong shape, dtype, or non-finite command; ``n_steps`` not an int >= 1.
            SimulationDiverged: a scene went non-finite or ran away, when
                ``on_divergence="raise"``.
        """
        check_generation(self._generation)
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        if not isinstance(n_steps, int) or isinstance(n_steps, bool) or n_steps < 1:
            raise ValueError(f"n_steps must be an int >= 1; got {n_steps!r}")
        self._write_command(self._check_command(command))
        self._advance(n_steps)
        raise_if_diverged(self, self.divergence_reasons)

    def scene_parameters(self, b: int) -> dict:
        """The physical parameters of scene ``b`` as plain numbers (for logs and errors)."""
        p = self._params
        nb = int(p.num_balls[b])
        return {
            **self._solver_parameters(b),
            "num_balls": nb,
            "density_ratio": [round(float(x), 4) for x in p.density_ratio[b, :nb]],
            "ball_radius": [round(float(x), 4) for x in p.ball_radius[b, :nb]],
            **self._body_parameters(b),
        }

    def _body_parameters(self, b: int) -> dict:
        """Entries of :meth:`scene_parameters` after the balls' (none by default)."""
        return {}

    def state(self, grid: bool = True):
        """Everything observable, as torch tensors on CPU (no per-element Python loops).

        Args:
            grid: also export the grid velocity (the costly part).

        Returns:
            The simulator's ``state_type``; the float entries of a diverged
            scene are zero.
        """
        check_generation(self._generation)
        if not self._has_reset:
            raise RuntimeError("call reset() before state()")
        N = self.N
        mask = self.bactive.to_torch()[:, :N] == 1
        diverged = self.diverged.to_torch() != 0
        state = self.state_type(
            ball_mask=mask,
            ball_radius=self.br.to_torch()[:, :N] * mask,
            ball_fluid_force=self.bimpulse.to_torch()[:, :N] / self.cfg.control_dt * mask[..., None],
            contacts=(self.bcontact.to_torch()[:, :N] == 1) & mask[..., None],
            particle_count=self.n_part.to_torch().long(),
            time=self.time.to_torch().float(),
            diverged=diverged,
            grid_velocity=self.grid_velocity() if grid else None,
            **self._scene_state(mask),
        )
        if diverged.any():
            state = state.sanitized(diverged)
        return state

    @ti.kernel
    def _k_begin(self):
        for b in range(self.B):
            if self.active[b] == 1:
                self._begin_control_step(b)

    def pause(self, env_ids) -> None:
        """Stop stepping the named scenes (``None``: all) until their next reset."""
        check_generation(self._generation)
        if not self._has_reset:
            raise RuntimeError("call reset() before pause()")
        ids = self._scene_ids(env_ids)
        if ids:
            flags = self.active.to_torch()
            flags[torch.as_tensor(ids, dtype=torch.long)] = 0
            self.active.from_torch(flags)
