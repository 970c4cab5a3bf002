"""Product of Gaussians (equation 5), the KL of equation 7, and the parameter encoder's interface."""

import pytest
import torch
from tensordict import TensorDict
from torch.distributions import Independent, Normal, kl_divergence

from torchrl_fluid.modules import (
    ContextEncoder,
    GaussianProduct,
    kl_to_standard_normal,
    product_of_gaussians,
)


def test_product_of_two_gaussians_matches_closed_form():
    mu1, s1, mu2, s2 = 0.3, 0.5, -1.2, 2.0
    loc, scale = product_of_gaussians(torch.tensor([[mu1], [mu2]]), torch.tensor([[s1], [s2]]))
    v1, v2 = s1**2, s2**2
    assert loc.item() == pytest.approx((mu1 * v2 + mu2 * v1) / (v1 + v2), rel=1e-6)
    assert scale.item() ** 2 == pytest.approx(v1 * v2 / (v1 + v2), rel=1e-6)


def test_product_density_is_proportional_to_the_factors_product():
    g = torch.Generator().manual_seed(0)
    loc = torch.randn(3, 5, 4, generator=g)  # batch 3, T = 5 factors, D = 4
    scale = torch.rand(3, 5, 4, generator=g) + 0.2
    ploc, pscale = product_of_gaussians(loc, scale)
    z = torch.randn(7, 3, 4, generator=g)
    factors = Independent(Normal(loc, scale), 1).log_prob(z.unsqueeze(2)).sum(-1)  # (7, 3)
    prod = Independent(Normal(ploc, pscale), 1).log_prob(z)
    diff = factors - prod  # the log normaliser: the same for every z
    assert torch.allclose(diff, diff[:1].expand_as(diff), atol=1e-4)


def test_masked_factors_are_left_out_and_no_factor_gives_the_prior():
    loc = torch.tensor([[[1.0], [5.0]], [[2.0], [3.0]]])
    scale = torch.ones_like(loc)
    mask = torch.tensor([[True, False], [False, False]])
    ploc, pscale = product_of_gaussians(loc, scale, mask)
    assert ploc[0].item() == pytest.approx(1.0) and pscale[0].item() == pytest.approx(1.0)
    assert ploc[1].item() == 0.0 and pscale[1].item() == 1.0  # prior N(0, 1)


def test_running_product_equals_the_batch_product():
    g = torch.Generator().manual_seed(1)
    loc, scale = torch.randn(2, 6, 3, generator=g), torch.rand(2, 6, 3, generator=g) + 0.1
    acc = GaussianProduct((2,), 3)
    for t in range(6):
        acc.add(loc[:, t], scale[:, t])
    a_loc, a_scale = acc.moments()
    b_loc, b_scale = product_of_gaussians(loc, scale)
    assert torch.allclose(a_loc, b_loc, atol=1e-5) and torch.allclose(a_scale, b_scale, atol=1e-5)
    # more factors only sharpen q: the variance never grows
    acc.add(loc[:, 0], scale[:, 0])
    assert (acc.moments()[1] <= a_scale + 1e-7).all()


def test_kl_to_standard_normal_matches_torch_distributions():
    g = torch.Generator().manual_seed(2)
    loc, scale = torch.randn(5, 20, generator=g), torch.rand(5, 20, generator=g) * 2 + 0.05
    ref = kl_divergence(Independent(Normal(loc, scale), 1), Independent(Normal(torch.zeros(20), torch.ones(20)), 1))
    assert torch.allclose(kl_to_standard_normal(loc, scale), ref, atol=1e-4)
    assert kl_to_standard_normal(torch.zeros(1, 3), torch.ones(1, 3)).item() == pytest.approx(0.0, abs=1e-7)


def _context(b=4, t=3):
    return TensorDict({"obs": torch.randn(b, t, 2), "action": torch.randn(b, t, 1),
                       "next": {"obs": torch.randn(b, t, 2)}}, batch_size=[b, t])


def test_encoder_posterior_is_the_product_of_its_tuple_gaussians():
    torch.manual_seed(0)
    enc = ContextEncoder({"obs": (2,)}, (1,), latent_dim=20)
    ctx = _context()
    loc_t, scale_t = enc.tuple_params(ctx)
    assert loc_t.shape == (4, 3, 20) and (scale_t > 0).all()
    loc, scale = enc(ctx)
    ref_loc, ref_scale = product_of_gaussians(loc_t, scale_t)
    assert torch.allclose(loc, ref_loc) and torch.allclose(scale, ref_scale)
    assert enc.posterior(ctx).event_shape == (20,)
    assert len([m for m in enc.mlp.net if isinstance(m, torch.nn.Linear)]) == 4  # Table 5: 3 hidden layers of 200
    assert enc.mlp.net[0].out_features == 200


def test_encoder_names_a_missing_or_misshaped_key():
    enc = ContextEncoder({"obs": (2,)}, (1,), latent_dim=4)
    ctx = _context()
    with pytest.raises(ValueError, match="next/obs"):
        enc(ctx.exclude(("next", "obs")))
    bad = ctx.clone()
    bad.set("obs", torch.randn(4, 3, 5), inplace=False)
    with pytest.raises(ValueError, match="obs.*must end with shape \\(2,\\)"):
        enc(bad)
