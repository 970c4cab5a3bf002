"""The frozen velocity encoder as an env transform: specs, reset and step, dropping the raw field."""
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_fluid.modules import (
    VelocityAEConfig,
    VelocityAutoencoder,
    save_autoencoder,
)
from torchrl_fluid.transforms import VelocityEncoding


class FieldEnv(EnvBase):
    """A swirl whose centre the action moves: a stand-in with the real envs' "velocity" key."""

    def __init__(self, batch_size=3, grid=(32, 32)):
        super().__init__(batch_size=[batch_size])
        self.grid = grid
        b = self.batch_size
        self.observation_spec = Composite(velocity=Unbounded(shape=(*b, 2, *grid)), spoon=Unbounded(shape=(*b, 2)), shape=b)
        self.action_spec = Bounded(-1.0, 1.0, shape=(*b, 2))
        self.reward_spec = Unbounded(shape=(*b, 1))
        self._c = torch.zeros(batch_size, 2)

    def _field(self):
        y, x = torch.meshgrid(torch.linspace(-1, 1, self.grid[0]), torch.linspace(-1, 1, self.grid[1]), indexing="ij")
        dx, dy = x - self._c[:, :1, None], y - self._c[:, 1:, None]
        w = torch.exp(-(dx**2 + dy**2) * 4)
        return torch.stack([-dy * w, dx * w], 1)

    def _obs(self):
        return TensorDict({"velocity": self._field(), "spoon": self._c.clone()}, batch_size=self.batch_size)

    def _reset(self, td):
        self._c = torch.rand(self._c.shape) - 0.5
        return self._obs().update(self.full_done_spec.zero())

    def _step(self, td):
        self._c = (self._c + 0.1 * td["action"]).clamp(-1, 1)
        out = self._obs()
        out.set("reward", torch.zeros(*self.batch_size, 1))
        return out.update(self.full_done_spec.zero())

    def _set_seed(self, seed):
        torch.manual_seed(seed)


def _encoder():
    torch.manual_seed(0)
    return VelocityAutoencoder(VelocityAEConfig.table3((32, 32)))


def test_features_at_reset_and_step_match_the_encoder():
    ae = _encoder()
    env = TransformedEnv(FieldEnv(), VelocityEncoding(ae))
    check_env_specs(env, seed=0)
    assert env.observation_spec["velocity_features"].shape == (3, 64)
    roll = env.rollout(4, break_when_any_done=False)
    with torch.no_grad():
        assert torch.allclose(roll["velocity_features"], ae.encode(roll["velocity"]), atol=1e-6)
        assert torch.allclose(roll["next", "velocity_features"], ae.encode(roll["next", "velocity"]), atol=1e-6)
    assert not roll["velocity_features"].requires_grad
    assert all(not p.requires_grad for p in ae.parameters())


def test_drop_input_removes_the_raw_field_and_loads_from_a_file(tmp_path):
    path = save_autoencoder(_encoder(), tmp_path / "ae.pt")
    env = TransformedEnv(FieldEnv(), VelocityEncoding(path, drop_input=True))
    check_env_specs(env, seed=0)
    roll = env.rollout(3, break_when_any_done=False)
    assert "velocity" not in roll.keys() and "velocity" not in roll["next"].keys()
    assert "velocity" not in env.observation_spec.keys() and roll["next", "velocity_features"].shape == (3, 3, 64)


def test_grid_mismatch_is_named():
    env = FieldEnv(grid=(48, 48))
    with pytest.raises(ValueError, match="'velocity' has shape \\(3, 2, 48, 48\\) but the encoder expects"):
        TransformedEnv(env, VelocityEncoding(_encoder())).observation_spec


def test_a_3d_env_is_encoded_by_table4s_encoder():
    """The same transform over Balance3D's (B, 3, X, Y, Z) field: features of each scene's own field, and a 2D
    encoder on it is refused by name."""
    from torchrl_fluid.envs import make_env

    torch.manual_seed(0)
    ae = VelocityAutoencoder(VelocityAEConfig.table4((8, 6, 4)))
    base = make_env("Balance3D", batch_size=2, seed=0, obs_grid=(8, 6, 4), max_steps=5,
                    distribution={"resolutions": (40,), "fixed": {"ball_radius": 0.06}})
    env = TransformedEnv(base, VelocityEncoding(ae))
    check_env_specs(env, seed=0)
    roll = env.rollout(3, break_when_any_done=False)
    assert roll["next", "velocity"].shape == (2, 3, 3, 8, 6, 4) and roll["next", "velocity_features"].shape == (2, 3, 64)
    with torch.no_grad():
        assert torch.allclose(roll["next", "velocity_features"], ae.encode(roll["next", "velocity"]), atol=1e-6)
    assert roll["next", "velocity"].abs().sum() > 0  # the jets move water: the features are of a real field
    with pytest.raises(ValueError, match=r"'velocity' has shape \(2, 3, 8, 6, 4\) but the encoder expects"):
        TransformedEnv(base, VelocityEncoding(_encoder())).observation_spec
