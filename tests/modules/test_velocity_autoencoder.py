"""The velocity autoencoder: Tables 3 and 4, save/load, and reconstruction of simulator fields."""
import os

import pytest
import torch

from torchrl_fluid.modules import (
    VelocityAEConfig,
    VelocityAutoencoder,
    load_autoencoder,
    save_autoencoder,
)
from torchrl_fluid.modules.pretrain import pretrain_autoencoder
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


@pytest.mark.slow
def test_pretrained_autoencoder_beats_the_zero_baseline_on_simulator_fields():
    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    # a 64^2 MPM simulation, fields averaged onto a 16x16 observation grid (the Table 3 stack for it:
    # conv_1-3 and conv_7, 16 -> 1), kept small so the test stays short
    fields = simulator_velocity_fields(num_fields=160, resolution=64, grid=(16, 16), batch_size=8,
                                       episode_steps=24, record_every=1, settle_steps=4, generator=g)
    assert fields.shape == (160, 2, 16, 16)
    assert (fields.abs() > 0).float().mean() > 0.1  # water moves: not an empty field
    model, hist = pretrain_autoencoder(fields, VelocityAEConfig.table3((16, 16)), epochs=12, batch_size=8, lr=1e-3,
                                       generator=g)
    # held-out fields: the reconstruction error is well below predicting zero velocity
    print(f"val MSE {hist['val_loss']:.4f} vs zero-field baseline {hist['val_zero_baseline']:.4f}")
    assert hist["val_loss"] < 0.75 * hist["val_zero_baseline"]
    assert hist["train_loss"][-1] < hist["train_loss"][0]
