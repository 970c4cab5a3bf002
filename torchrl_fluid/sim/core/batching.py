"""Batch bookkeeping shared by every simulator: which scenes a reset names, the parameters in force,
step, pause, and the check of commands and divergence."""
from __future__ import annotations

import taichi as ti
import torch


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
    from ..scene2d.state import SimulationDiverged

    flags = sim.diverged.to_torch()
    if sim.cfg.on_divergence == "raise" and (flags != 0).any():
        b = int(torch.nonzero(flags).flatten()[0])
        raise SimulationDiverged(b, reasons.get(int(flags[b]), "unknown"), sim.scene_parameters(b))


def check_command(command, batch_size: int, bounds, what: str = "command",
                  columns: str = "[ax, ay, a_angle]") -> torch.Tensor:
    """Validate a (B, 3) float command and clip it to ``bounds`` = ((lo...), (hi...)).

    Raises ValueError for a non-tensor, a wrong shape, a non-float dtype or
    NaN/inf entries (naming the scenes); returns a contiguous float32 CPU copy.
    """
    B = batch_size
    if not isinstance(command, torch.Tensor):
        raise ValueError(f"{what} must be a torch.Tensor of shape ({B}, 3); got {type(command).__name__}")
    if tuple(command.shape) != (B, 3):
        raise ValueError(f"{what} must have shape ({B}, 3) = (scenes, {columns}); got {tuple(command.shape)}")
    if not command.is_floating_point():
        raise ValueError(f"{what} must be a floating-point tensor; got {command.dtype}")
    command = command.detach().to("cpu", torch.float32)
    if not torch.isfinite(command).all():
        bad = torch.nonzero(~torch.isfinite(command).all(-1)).flatten().tolist()
        raise ValueError(f"{what} must be finite; scenes {bad} hold NaN or inf")
    lo = torch.tensor(bounds[0], dtype=torch.float32)
    hi = torch.tensor(bounds[1], dtype=torch.float32)
    return torch.maximum(torch.minimum(command, hi), lo).contiguous()


@ti.data_oriented
class BatchedScenes:
    """Bookkeeping shared by the batched simulators (2D and 3D).

    * which scenes a reset or pause names (:func:`scene_ids`);
    * the parameters in force per scene, updated row-wise at partial resets;
    * :meth:`step`: checks, the command written, the control steps, the
      divergence check;
    * pausing: paused scenes keep their state and cost nothing in ``step``;
      ``reset`` resumes them. A :class:`~torchrl_fluid.sim.pool.SimulatorPool2D`
      uses it to keep each env scene live in exactly one simulator.

    A simulator sets ``B``, ``_has_reset``, ``_params``, ``cfg`` (with
    ``on_divergence``), Taichi per-scene ``active`` and ``diverged`` fields and
    ``divergence_reasons`` (its codes in words), and provides
    ``_check_command`` (validate and clip, returning what
    ``_write_command`` stores in its fields), ``_advance(n_steps)``,
    ``scene_parameters(b)`` and the func ``_begin_control_step(b)`` (clear
    what adds up over a control step), which :meth:`_k_begin` runs on every live scene.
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
                units. :class:`~torchrl_fluid.sim.mpm3d.MPMSimulator3D`:
                (B, num_spouts, 4), per spout the accelerations of (x_X, x_Z,
                w_XY) and the out-flux in [0, 1].
            n_steps: control steps to take with this command.

        Raises:
            ValueError: wrong shape, dtype, or non-finite command; ``n_steps`` not an int >= 1.
            SimulationDiverged: a scene went non-finite or ran away, when
                ``on_divergence="raise"``.
        """
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        if not isinstance(n_steps, int) or isinstance(n_steps, bool) or n_steps < 1:
            raise ValueError(f"n_steps must be an int >= 1; got {n_steps!r}")
        self._write_command(self._check_command(command))
        self._advance(n_steps)
        raise_if_diverged(self, self.divergence_reasons)

    @ti.kernel
    def _k_begin(self):
        for b in range(self.B):
            if self.active[b] == 1:
                self._begin_control_step(b)

    def pause(self, env_ids) -> None:
        """Stop stepping the named scenes (``None``: all) until their next reset."""
        if not self._has_reset:
            raise RuntimeError("call reset() before pause()")
        ids = self._scene_ids(env_ids)
        if ids:
            flags = self.active.to_torch()
            flags[torch.as_tensor(ids, dtype=torch.long)] = 0
            self.active.from_torch(flags)
