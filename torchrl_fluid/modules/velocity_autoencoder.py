"""The fully convolutional velocity autoencoder of section 4.1 (Tables 3 and 4).

The encoder psi maps a velocity field u (C components on an (H, W) or (D, H, W)
grid) to a low-dimensional feature psi(u) by strided convolutions only (no
fully connected layer: the paper found an FCN encodes fluid features better).
The decoder mirrors it with transposed convolutions; the pair is pretrained on
a reconstruction loss (see :mod:`torchrl_fluid.modules.pretrain`) and the
encoder is then frozen and used as an observation transform.

* Table 3 (2D): 7 convs, kernels 7,7,5,5,5,2,2, stride 2, filters
  64,64,128,128,128,128,64, LeakyReLU: a 128x128 2-channel field -> 64 x 1 x 1.
* Table 4 (3D): 3 convs (3,3,3)/2 with 64,64,128 filters, then (5,3,2),
  (5,3,2) and (2,2,2) with stride 1 and 128,128,64 filters: an 80x48x32 field
  -> 64 x 1 x 1 x 1. The stride-1 kernels are proportional to the domain shape
  (80:48:32 = 5:3:2), so an anisotropic domain still maps to one cell. A
  smaller grid (the 3D envs observe 20x12x8) keeps fewer stride-2 layers and
  one stride-1 layer spanning what is left (:meth:`VelocityAEConfig.table4`).

Strided layers pad by (k - 1) // 2 per dim, stride-1 layers not at all; the
feature is the flattened last map (64 when it is a single cell). The config is
a dataclass of plain values, so a saved file rebuilds the same shapes.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn

from ..utils.atomic import save_atomic

FORMAT = "torchrl_fluid.velocity_autoencoder/1"

TABLE3_KERNELS = (7, 7, 5, 5, 5, 2, 2)
TABLE3_FILTERS = (64, 64, 128, 128, 128, 128, 64)


def domain_kernel(grid: Sequence[int], smallest: int = 2) -> tuple[int, ...]:
    """A kernel proportional to the domain shape, ``smallest`` along its shortest side (Table 4: (5, 3, 2))."""
    lo = min(grid)
    return tuple(max(1, round(smallest * g / lo)) for g in grid)


@dataclass
class VelocityAEConfig:
    """Layer stack of the autoencoder (the encoder's; the decoder mirrors it).

    Attributes:
        grid: spatial shape of the input field, (H, W) or (D, H, W).
        in_channels: velocity components (2 in 2D, 3 in 3D).
        kernels, strides: one tuple per layer, one entry per spatial dim.
        filters: output channels per layer.
        negative_slope: of the LeakyReLU. Tables 3 and 4 name LeakyReLU without a
            slope; 0.2 (a common choice for autoencoders) keeps a signed field's
            negative half, where PyTorch's 0.01 all but drops it: on held-out
            fields of unseen simulators 0.2 explains 0.47 of the field against 0.34
            (docs/encoder.md). Saved files
            carry their slope, so an encoder keeps the one it was trained with.
        input_scale: fields are divided by it before encoding (set by pretraining
            to the data's RMS speed) and multiplied back after decoding.
    """

    grid: tuple = (128, 128)
    in_channels: int = 2
    kernels: tuple = tuple((k, k) for k in TABLE3_KERNELS)
    strides: tuple = tuple((2, 2) for _ in TABLE3_KERNELS)
    filters: tuple = TABLE3_FILTERS
    negative_slope: float = 0.2
    input_scale: float = 1.0

    def __post_init__(self):
        self.grid = tuple(int(g) for g in self.grid)
        self.kernels = tuple(tuple(int(x) for x in k) for k in self.kernels)
        self.strides = tuple(tuple(int(x) for x in s) for s in self.strides)
        self.filters = tuple(int(f) for f in self.filters)
        self.validate()

    @property
    def ndim(self) -> int:
        return len(self.grid)

    @classmethod
    def table3(cls, grid: Sequence[int] = (128, 128), in_channels: int = 2) -> "VelocityAEConfig":
        """Table 3 for a 2D grid. 128x128 gives the paper's 7 layers; a smaller grid drops
        middle layers (conv_6, then conv_5, ...) so the stack still ends at one cell,
        a non-square grid gets kernels stretched along its longer side."""
        grid = tuple(int(g) for g in grid)
        if len(grid) != 2:
            raise ValueError(f"table3 is the 2D encoder: grid must be (H, W); got {grid}")
        n_layers = max(1, min(len(TABLE3_KERNELS), int(math.floor(math.log2(min(grid))))))
        idx = list(range(n_layers - 1)) + [len(TABLE3_KERNELS) - 1] if n_layers > 1 else [len(TABLE3_KERNELS) - 1]
        lo = min(grid)
        kernels = tuple(tuple(max(1, round(TABLE3_KERNELS[i] * g / lo)) for g in grid) for i in idx)
        return cls(grid=grid, in_channels=in_channels, kernels=kernels, strides=tuple((2, 2) for _ in idx),
                   filters=tuple(TABLE3_FILTERS[i] for i in idx))

    @classmethod
    def table4(cls, grid: Sequence[int] = (80, 48, 32), in_channels: int = 3) -> "VelocityAEConfig":
        """Table 4 for a 3D grid (default 80x48x32, the paper's 5:3:2 domain).

        At 80x48x32 (any grid whose three stride-2 layers leave 10x6x4) the paper's
        six layers exactly. Any other grid keeps the stride-2 (3, 3, 3) layers (at most
        three) while each leaves a map at least 2 cells on every side, then ends with
        one stride-1 layer whose kernel is the whole remaining map (the three stride-1
        layers of Table 4 together span 10x6x4 the same way): the 20x12x8
        observation grid of the 3D envs gives two stride-2 layers to 5x3x2 and then
        Table 4's own (5, 3, 2) kernel, 64 features either way.
        """
        grid = tuple(int(g) for g in grid)
        if len(grid) != 3 or min(grid) < 1:
            raise ValueError(f"table4 is the 3D encoder: grid must be (D, H, W) positive ints; got {grid}")
        maps = [grid]
        while len(maps) <= 3:
            nxt = tuple((n + 2 * 1 - 3) // 2 + 1 for n in maps[-1])
            if min(nxt) < 2:
                break
            maps.append(nxt)
        n_strided = len(maps) - 1
        if maps[-1] == (10, 6, 4):  # the paper's stack
            aniso = (5, 3, 2)
            kernels = ((3, 3, 3),) * 3 + (aniso, aniso, (2, 2, 2))
            strides = ((2, 2, 2),) * 3 + ((1, 1, 1),) * 3
            filters = (64, 64, 128, 128, 128, 64)
        else:
            kernels = ((3, 3, 3),) * n_strided + (maps[-1],)
            strides = ((2, 2, 2),) * n_strided + ((1, 1, 1),)
            filters = (64, 64, 128)[:n_strided] + (64,)
        return cls(grid=grid, in_channels=in_channels, kernels=kernels, strides=strides, filters=filters)

    def padding(self, i: int) -> tuple[int, ...]:
        return tuple((k - 1) // 2 if s > 1 else 0 for k, s in zip(self.kernels[i], self.strides[i]))

    def sizes(self) -> list[tuple[int, ...]]:
        """Spatial shape before each layer and after the last."""
        out = [self.grid]
        for i in range(len(self.kernels)):
            cur = out[-1]
            out.append(tuple((n + 2 * p - k) // s + 1 for n, k, s, p in
                             zip(cur, self.kernels[i], self.strides[i], self.padding(i))))
        return out

    @property
    def feature_map(self) -> tuple[int, ...]:
        return self.sizes()[-1]

    @property
    def feature_dim(self) -> int:
        return self.filters[-1] * math.prod(self.feature_map)

    def validate(self) -> None:
        nd = len(self.grid)
        if nd not in (2, 3) or min(self.grid) < 1:
            raise ValueError(f"grid must be 2 or 3 positive ints; got {self.grid}")
        if self.in_channels < 1:
            raise ValueError(f"in_channels must be >= 1; got {self.in_channels}")
        if not (len(self.kernels) == len(self.strides) == len(self.filters) >= 1):
            raise ValueError(f"kernels, strides and filters need one entry per layer; got "
                             f"{len(self.kernels)}, {len(self.strides)}, {len(self.filters)}")
        for i, (k, s) in enumerate(zip(self.kernels, self.strides)):
            if len(k) != nd or len(s) != nd or min(k) < 1 or min(s) < 1:
                raise ValueError(f"layer {i + 1}: kernel {k} and stride {s} must be {nd} positive ints")
        if not 0.0 <= self.negative_slope <= 1.0:
            raise ValueError(f"negative_slope must lie in [0, 1]; got {self.negative_slope}")
        if self.input_scale <= 0:
            raise ValueError(f"input_scale must be > 0; got {self.input_scale}")
        sizes = self.sizes()
        for i, sz in enumerate(sizes[1:]):
            if min(sz) < 1:
                raise ValueError(f"layer {i + 1} (kernel {self.kernels[i]}, stride {self.strides[i]}) shrinks the "
                                 f"{sizes[i]} map to {sz}: the grid {self.grid} is too small for this stack "
                                 "(use VelocityAEConfig.table3(grid) / table4(grid), or fewer layers)")

    def to_dict(self) -> dict:
        return asdict(self)


class VelocityAutoencoder(nn.Module):
    """Encoder psi and its mirrored decoder (see the module docstring).

    ``encode(u)``: (*B, C, *grid) -> (*B, feature_dim); ``decode(f)`` the inverse
    map; ``forward(u)`` the reconstruction.
    """

    def __init__(self, config: VelocityAEConfig | None = None):
        super().__init__()
        cfg = config or VelocityAEConfig()
        self.config = cfg
        conv = nn.Conv2d if cfg.ndim == 2 else nn.Conv3d
        deconv = nn.ConvTranspose2d if cfg.ndim == 2 else nn.ConvTranspose3d
        sizes = cfg.sizes()
        chans = [cfg.in_channels, *cfg.filters]
        enc = []
        for i in range(len(cfg.filters)):
            enc += [conv(chans[i], chans[i + 1], cfg.kernels[i], cfg.strides[i], cfg.padding(i)),
                    nn.LeakyReLU(cfg.negative_slope)]
        self.encoder = nn.Sequential(*enc)
        dec = []
        for i in reversed(range(len(cfg.filters))):
            pad = cfg.padding(i)
            base = tuple((n - 1) * s - 2 * p + k for n, s, p, k in zip(sizes[i + 1], cfg.strides[i], pad, cfg.kernels[i]))
            out_pad = tuple(t - b for t, b in zip(sizes[i], base))
            dec.append(deconv(chans[i + 1], chans[i], cfg.kernels[i], cfg.strides[i], pad, output_padding=out_pad))
            if i > 0:
                dec.append(nn.LeakyReLU(cfg.negative_slope))
        self.decoder = nn.Sequential(*dec)
        self.register_buffer("input_scale", torch.tensor(float(cfg.input_scale)))

    @property
    def feature_dim(self) -> int:
        return self.config.feature_dim

    def _check(self, u: torch.Tensor) -> tuple:
        cfg = self.config
        event = (cfg.in_channels, *cfg.grid)
        if u.dim() < len(event) + 1 or tuple(u.shape[-len(event):]) != event:
            raise ValueError(f"velocity field must have shape (*batch, {', '.join(map(str, event))}) "
                             f"(channels, grid); got {tuple(u.shape)}")
        return tuple(u.shape[: u.dim() - len(event)])

    def encode(self, u: torch.Tensor) -> torch.Tensor:
        batch = self._check(u)
        x = u.reshape(-1, *u.shape[len(batch):]).float() / self.input_scale
        return self.encoder(x).reshape(*batch, -1)

    def decode(self, features: torch.Tensor) -> torch.Tensor:
        cfg = self.config
        if features.shape[-1] != cfg.feature_dim:
            raise ValueError(f"features must end with {cfg.feature_dim}; got {tuple(features.shape)}")
        batch = features.shape[:-1]
        x = features.reshape(-1, cfg.filters[-1], *cfg.feature_map)
        return (self.decoder(x) * self.input_scale).reshape(*batch, cfg.in_channels, *cfg.grid)

    def forward(self, u: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(u))


def save_autoencoder(model: VelocityAutoencoder, path) -> Path:
    """Write config and weights atomically (:func:`torchrl_fluid.utils.atomic.save_atomic`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cfg = model.config.to_dict()
    cfg["input_scale"] = float(model.input_scale)
    payload = {"format": FORMAT, "config": cfg, "state_dict": model.state_dict()}
    save_atomic(payload, path)
    return path


def load_autoencoder(path, map_location="cpu") -> VelocityAutoencoder:
    """Rebuild the autoencoder a :func:`save_autoencoder` file describes and load its weights."""
    payload = torch.load(Path(path), map_location=map_location, weights_only=True)
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path} is not a saved velocity autoencoder (expected format {FORMAT!r})")
    model = VelocityAutoencoder(VelocityAEConfig(**payload["config"]))
    model.load_state_dict(payload["state_dict"])
    return model
