"""The velocity autoencoder: Tables 3 and 4, save/load, and reconstruction of simulator fields."""
import os
from dataclasses import replace

import pytest
import torch

from torchrl_fluid.modules import (
    VelocityAEConfig,
    VelocityAutoencoder,
    load_autoencoder,
    save_autoencoder,
)
from torchrl_fluid.modules.pretrain import pretrain_autoencoder
from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D
from torchrl_fluid.training.velocity_fields import env_velocity_fields, simulator_velocity_fields


def _convs(module, cls):
    return [m for m in module.modules() if isinstance(m, cls)]


def test_table3_maps_a_128x128_field_to_64_features():
    ae = VelocityAutoencoder(VelocityAEConfig())
    convs = _convs(ae.encoder, torch.nn.Conv2d)
    assert [c.kernel_size for c in convs] == [(7, 7), (7, 7), (5, 5), (5, 5), (5, 5), (2, 2), (2, 2)]
    assert [c.out_channels for c in convs] == [64, 64, 128, 128, 128, 128, 64]
    assert all(c.stride == (2, 2) for c in convs)
    assert all(isinstance(m, torch.nn.LeakyReLU) for m in list(ae.encoder)[1::2])
    assert not _convs(ae, torch.nn.Linear)  # fully convolutional
    u = torch.randn(2, 2, 128, 128)
    assert ae.encode(u).shape == (2, 64) and ae(u).shape == u.shape
    deconvs = _convs(ae.decoder, torch.nn.ConvTranspose2d)  # the mirror image
    assert [c.kernel_size for c in deconvs] == [c.kernel_size for c in reversed(convs)]


def test_table4_anisotropic_kernels_map_80x48x32_to_64_features():
    cfg = VelocityAEConfig.table4()
    ae = VelocityAutoencoder(cfg)
    convs = _convs(ae.encoder, torch.nn.Conv3d)
    assert [c.kernel_size for c in convs] == [(3, 3, 3)] * 3 + [(5, 3, 2), (5, 3, 2), (2, 2, 2)]
    assert [c.stride for c in convs] == [(2, 2, 2)] * 3 + [(1, 1, 1)] * 3
    assert [c.out_channels for c in convs] == [64, 64, 128, 128, 128, 64]
    u = torch.randn(1, 3, 80, 48, 32)
    assert ae.encode(u).shape == (1, 64) and ae(u).shape == u.shape


@pytest.mark.parametrize("grid, kernels, filters", [
    ((20, 12, 8), [(3, 3, 3), (3, 3, 3), (5, 3, 2)], [64, 64, 64]),            # the 3D envs' observation
    ((40, 24, 16), [(3, 3, 3)] * 3 + [(5, 3, 2)], [64, 64, 128, 64]),
    ((8, 6, 4), [(3, 3, 3), (4, 3, 2)], [64, 64]),                             # the recipe tests'
    ((120, 72, 48), [(3, 3, 3)] * 3 + [(15, 9, 6)], [64, 64, 128, 64]),
])
def test_table4_on_other_3d_grids_ends_at_one_cell(grid, kernels, filters):
    """Stride-2 layers while each leaves >= 2 cells a side, then one stride-1 layer spanning what is left."""
    ae = VelocityAutoencoder(VelocityAEConfig.table4(grid))
    convs = _convs(ae.encoder, torch.nn.Conv3d)
    assert [c.kernel_size for c in convs] == kernels and [c.out_channels for c in convs] == filters
    assert [c.stride for c in convs] == [(2, 2, 2)] * (len(kernels) - 1) + [(1, 1, 1)]
    u = torch.randn(2, 3, *grid)
    assert ae.encode(u).shape == (2, 64) and ae(u).shape == u.shape
    with pytest.raises(ValueError, match="table4 is the 3D encoder"):
        VelocityAEConfig.table4((20, 12))


def test_smaller_grids_and_bad_shapes():
    cfg = VelocityAEConfig.table3((64, 64))
    assert cfg.feature_dim == 64 and len(cfg.kernels) == 6  # conv_6 dropped: 64 -> 1 in 6 halvings
    with pytest.raises(ValueError, match="too small for this stack"):
        VelocityAEConfig(grid=(32, 32))  # the 7-layer Table 3 stack needs 128
    ae = VelocityAutoencoder(cfg)
    with pytest.raises(ValueError, match="velocity field must have shape \\(\\*batch, 2, 64, 64\\)"):
        ae.encode(torch.zeros(1, 2, 128, 128))


def test_save_load_round_trip_rebuilds_the_shape(tmp_path):
    torch.manual_seed(0)
    ae = VelocityAutoencoder(VelocityAEConfig.table3((32, 64)))
    ae.input_scale.fill_(0.37)
    path = save_autoencoder(ae, tmp_path / "sub" / "ae.pt")
    assert os.listdir(path.parent) == ["ae.pt"]  # no temp file left behind
    back = load_autoencoder(path)
    assert back.config.grid == (32, 64) and back.config.kernels == ae.config.kernels
    assert float(back.input_scale) == pytest.approx(0.37)
    u = torch.randn(2, 2, 32, 64)
    with torch.no_grad():
        assert torch.equal(back(u), ae(u))
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a saved velocity autoencoder"):
        load_autoencoder(tmp_path / "other.pt")


def test_env_generator_reads_any_env_with_a_velocity_key():
    from tests.transforms.test_velocity_encoding import FieldEnv

    fields = env_velocity_fields(FieldEnv(batch_size=3), num_fields=20, episode_steps=4)
    assert fields.shape == (20, 2, 32, 32) and fields.abs().sum() > 0
    with pytest.raises(ValueError, match="no 'vel' observation"):
        env_velocity_fields(FieldEnv(), 5, key="vel")


def held_out_reconstruction(seed: int) -> dict:
    """Pretrain on simulator fields of some scenes, reconstruct fields of scenes never trained on.

    A 64^2 MPM simulation of 16 random scenes at a time (the paper's training ranges, uniform
    random spoon accelerations), fields averaged onto a 16x16 grid: 2 x 16 x 16 = 512 numbers per
    field, which the Table 3 stack for that grid (conv_1-3 and conv_7) maps to 64 features.
    Training set: 384 fields, every other step of 4 episodes (64 scenes); held-out set: 96 fields
    of one more episode of 16 other scenes, drawn from another generator. Every draw is seeded:
    ball layouts and weights (global RNG, seeded first), scene parameters, commands, batch order.

    Many scenes with few fields each, rather than few scenes recorded for long: trained on 32
    scenes, the network fits them (half the zero-field error) but on some seeds not the
    unseen ones (0.95 of it), while 64 scenes make the held-out error close to the training
    error. The fit runs 8 epochs at Adam lr 1e-3, then 3 at 1e-4 that settle the loss (at 1e-3
    alone the held-out error jumps by up to 0.3 from one epoch to the next). The LeakyReLU slope is
    PyTorch's 0.01, not the default 0.2: on this little data (384 fields, 264 steps) 0.2 gave held-out
    ratios 0.46, 1.09 and 0.68 at seeds 0, 1, 2 (a collapse to predicting zero at seed 1), where it
    is the better choice at the CPU default's 24,000 fields (docs/encoder.md).

    Returns:
        ``mse`` (held-out), ``zero`` (held-out MSE of predicting zero velocity), ``fields`` (the
        training fields) and ``train_loss`` (per epoch, both stages).
    """
    torch.manual_seed(seed)
    sim = MPMSimulator2D(MPM2DConfig(resolution=64, batch_size=16, max_balls=6))
    kw = dict(grid=(16, 16), episode_steps=16, record_every=2, settle_steps=4, simulator=sim)
    train = simulator_velocity_fields(num_fields=384, generator=torch.Generator().manual_seed(seed), **kw)
    held = simulator_velocity_fields(num_fields=96, generator=torch.Generator().manual_seed(1000 + seed), **kw)
    order = torch.Generator().manual_seed(seed)
    cfg = replace(VelocityAEConfig.table3((16, 16)), negative_slope=0.01)
    model, hist = pretrain_autoencoder(train, cfg, epochs=8, batch_size=16, lr=1e-3, val_fraction=0.0,
                                       generator=order)
    model, tail = pretrain_autoencoder(train, model=model, epochs=3, batch_size=16, lr=1e-4, val_fraction=0.0,
                                       generator=order)
    with torch.no_grad():
        mse = float((model(held) - held).pow(2).mean())
    return {"mse": mse, "zero": float(held.pow(2).mean()), "fields": train,
            "train_loss": hist["train_loss"] + tail["train_loss"]}


def test_pretrained_autoencoder_reconstructs_unseen_scenes_better_than_predicting_zero(one_thread):
    """Held-out MSE below 0.8 x the zero-velocity baseline (data and fit: held_out_reconstruction).

    Measured ratios at seeds 0, 1, 2: 0.615, 0.629, 0.603, so the bound leaves a margin of at
    least 0.17 at every seed tried. For scale: a 64-component PCA of such training fields gets
    0.15 to 0.25 on unseen scenes (the fields are compressible), and a network that learned
    nothing about them predicts zero (1.0).
    """
    run = held_out_reconstruction(seed=0)
    assert run["fields"].shape == (384, 2, 16, 16)
    assert (run["fields"].abs() > 0).float().mean() > 0.1  # water moves: not an empty field
    assert run["mse"] < 0.8 * run["zero"], f"held-out MSE {run['mse']:.4f}, predicting zero {run['zero']:.4f}"
    assert run["train_loss"][-1] < 0.8 * run["train_loss"][0]


def test_pretraining_measures_given_held_out_fields_not_a_split_of_its_own():
    gen = torch.Generator().manual_seed(0)
    train, other = torch.randn(32, 2, 16, 16, generator=gen), 3.0 * torch.randn(8, 2, 16, 16, generator=gen)
    model, hist = pretrain_autoencoder(train, VelocityAEConfig.table3((16, 16)), epochs=1, batch_size=16,
                                       val_fields=other, generator=gen)
    assert hist["val_zero_baseline"] == pytest.approx(float(other.pow(2).mean()))
    with torch.no_grad():
        assert hist["val_loss"] == pytest.approx(float((model(other) - other).pow(2).mean()), rel=1e-5)
    assert hist["val_explained"] == pytest.approx(1 - hist["val_loss"] / hist["val_zero_baseline"])
    with pytest.raises(ValueError, match="velocity field must have shape"):
        pretrain_autoencoder(train, VelocityAEConfig.table3((16, 16)), epochs=1, val_fields=torch.zeros(2, 2, 8, 8))


def test_mirrored_fields_are_the_tanks_mirror_image():
    """A mirrored field reverses the columns, negates u_x and keeps u_y; half a batch is mirrored."""
    from torchrl_fluid.modules.pretrain import _mirror_half

    x = torch.zeros(400, 2, 4, 4)
    x[:, 0, :, 0] = 1.0  # water at the left wall moving right
    x[:, 1, :, 0] = 2.0  # ... and up
    out = _mirror_half(x, torch.Generator().manual_seed(0))
    mirrored = out[:, 0, 0, 3] != 0
    assert 0.4 < mirrored.float().mean() < 0.6
    assert (out[mirrored, 0, :, 3] == -1.0).all() and (out[mirrored, 1, :, 3] == 2.0).all()
    assert (out[mirrored, :, :, :3] == 0).all()
    assert torch.equal(out[~mirrored], x[~mirrored])
    with pytest.raises(ValueError, match="mirror=True needs 2D fields"):
        pretrain_autoencoder(torch.zeros(4, 3, 8, 8, 8), epochs=1, mirror=True)


def test_learning_rate_drops_tenfold_at_each_milestone():
    """20 steps (10 epochs of 2 batches), milestones 0.5 and 0.8: the rate drops after steps 10 and 16."""
    fields = torch.randn(32, 2, 16, 16, generator=torch.Generator().manual_seed(0))
    _, hist = pretrain_autoencoder(fields, VelocityAEConfig.table3((16, 16)), epochs=10, batch_size=16, lr=1e-3,
                                   val_fraction=0.0, lr_milestones=(0.5, 0.8), mirror=True)
    assert hist["lr"] == pytest.approx([1e-3] * 4 + [1e-4] * 3 + [1e-5] * 3)  # the rate after each epoch
    with pytest.raises(ValueError, match="lr_milestones must be increasing fractions"):
        pretrain_autoencoder(fields, epochs=1, lr_milestones=(0.8, 0.5))
    with pytest.raises(ValueError, match="negative_slope must lie in"):
        VelocityAEConfig(grid=(16, 16), kernels=((2, 2),), strides=((2, 2),), filters=(8,), negative_slope=-0.1)
