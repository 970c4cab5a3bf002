"""Batch bookkeeping shared by the simulators: which scenes a reset names."""
from __future__ import annotations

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
    from .state import SimulationDiverged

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


class BatchedScenes:
    """Bookkeeping shared by the batched 2D simulators (needs ``B``, ``_has_reset``,
    ``_params`` and a Taichi per-scene ``active`` field).

    * which scenes a reset or pause names (:func:`scene_ids`);
    * the parameters in force per scene, updated row-wise at partial resets;
    * pausing: paused scenes keep their state and cost nothing in ``step``;
      ``reset`` resumes them. A :class:`~torchrl_fluid.sim.pool.SimulatorPool2D`
      uses it to keep each env scene live in exactly one simulator.
    """

    def _scene_ids(self, env_ids) -> list[int]:
        return scene_ids(env_ids, self.B)

    def _reset_ids(self, env_ids) -> list[int]:
        """The scenes a reset names; the first reset must name them all."""
        ids = self._scene_ids(env_ids)
        if ids and not self._has_reset and len(ids) != self.B:
            raise ValueError(f"the first reset must reset all {self.B} scenes; got env_ids for {len(ids)}")
        return ids

    def _checked_params(self, params, n: int):
        """``params`` for ``n`` reset scenes (default values when None), validated against
        this simulator's limits (needs ``N``, ``cfg``, ``min_thickness``, ``min_radius``)."""
        from .params import SceneParams2D

        if params is None:
            params = SceneParams2D.default(n, max_balls=self.N, num_balls=min(5, self.N))
        if not isinstance(params, SceneParams2D):
            raise ValueError(f"params must be a SceneParams2D; got {type(params).__name__}")
        if params.n != n:
            raise ValueError(f"params describe {params.n} scenes but {n} scenes are being reset")
        return params.validate(
            self.N, min_thickness=self.min_thickness, max_stiffness=self.cfg.max_stiffness,
            max_gravity=self.cfg.max_gravity, min_radius=self.min_radius,
        )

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

    def pause(self, env_ids) -> None:
        """Stop stepping the named scenes (``None``: all) until their next reset."""
        if not self._has_reset:
            raise RuntimeError("call reset() before pause()")
        ids = self._scene_ids(env_ids)
        if ids:
            flags = self.active.to_torch()
            flags[torch.as_tensor(ids, dtype=torch.long)] = 0
            self.active.from_torch(flags)
