"""Random spout actions for the 3D env tests: (steps, B, 8) in [-1, 1], optionally with a fixed out-flux."""
import torch


def random_spout_actions(steps: int, B: int, seed: int, flux: float | None = None) -> torch.Tensor:
    """(steps, B, 8): per spout uniform accelerations and flux in [-1, 1]; ``flux`` fixes the flux column."""
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(steps, B, 2, 4, generator=g) * 2 - 1
    if flux is not None:
        a[..., 3] = flux
    return a.reshape(steps, B, 8)
