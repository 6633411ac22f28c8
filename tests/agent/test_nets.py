import math

import pytest
import torch
from torch.distributions import kl_divergence

from dcmrl_agent.common.nets import (
    EnsembleMLP,
    GaussianHead,
    GaussianMLP,
    LSTMEncoder,
    diag_gaussian,
    gaussian_log_prob,
    init_params_,
    kl_diag_gaussians,
    kl_to_standard_normal,
    mlp,
    rsample,
)


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def test_mlp_shapes_and_gradients():
    net = init_params_(mlp(5, [16, 16], 3), _gen())
    x = torch.randn(7, 5, generator=_gen(1), requires_grad=True)
    y = net(x)
    assert y.shape == (7, 3)
    y.sum().backward()
    assert x.grad is not None and all(p.grad is not None and p.grad.abs().sum() > 0 for p in net.parameters())
    assert mlp(5, [8])(x).shape == (7, 8)  # feature extractor


def test_gaussian_head_clamps_log_std():
    head = GaussianHead(4, 2, log_std_min=-1.0, log_std_max=0.5)
    with torch.no_grad():
        head.linear.bias.copy_(torch.tensor([0.0, 0.0, 100.0, -100.0]))
    mean, log_std = head(torch.zeros(3, 4))
    assert mean.shape == log_std.shape == (3, 2)
    assert torch.allclose(log_std, torch.tensor([0.5, -1.0]).expand(3, 2))


def test_gaussian_mlp_and_lstm_encoder_gradients():
    g = GaussianMLP(6, 10, [32] * 3)
    mean, log_std = g(torch.randn(4, 6, generator=_gen()))
    (mean.sum() + log_std.sum()).backward()
    assert all(p.grad is not None for p in g.parameters())
    assert g.distribution(torch.zeros(2, 6)).event_shape == (10,)
    enc = LSTMEncoder(6, 16, 10)
    seq = torch.randn(4, 10, 6, generator=_gen(), requires_grad=True)
    m, s = enc(seq)
    assert m.shape == s.shape == (4, 10)
    m.sum().backward()
    assert seq.grad.abs().sum() > 0 and all(p.grad is not None for p in enc.parameters())


def test_kl_known_values():
    zero = torch.zeros(3)
    assert kl_diag_gaussians(zero, zero, zero, zero).item() == 0.0
    # KL(N(1, 1) || N(0, 1)) = 1/2 per dimension
    assert kl_diag_gaussians(torch.ones(3), zero, zero, zero).item() == pytest.approx(1.5)
    # KL(N(0, s^2) || N(0, 1)) = (s^2 - 1)/2 - log s
    s = 2.0
    expected = (s**2 - 1) / 2 - math.log(s)
    log_s = torch.full((1,), math.log(s))
    assert kl_diag_gaussians(torch.zeros(1), log_s, torch.zeros(1), torch.zeros(1)).item() == pytest.approx(expected)
    assert kl_to_standard_normal(torch.zeros(1), log_s).item() == pytest.approx(expected)
    # asymmetric: KL(N(0,1) || N(0, s^2)) = 1/(2 s^2) - 1/2 + log s
    rev = 1 / (2 * s**2) - 0.5 + math.log(s)
    assert kl_diag_gaussians(torch.zeros(1), torch.zeros(1), torch.zeros(1), log_s).item() == pytest.approx(rev)


def test_kl_matches_torch_distributions_and_is_nonnegative():
    g = _gen(3)
    mq, sq, mp, sp = (torch.randn(50, 10, generator=g) for _ in range(4))
    ours = kl_diag_gaussians(mq, sq, mp, sp)
    ref = kl_divergence(diag_gaussian(mq, sq), diag_gaussian(mp, sp))
    assert torch.allclose(ours, ref, atol=1e-4, rtol=1e-4)
    assert (ours >= 0).all()
    assert torch.allclose(kl_to_standard_normal(mq, sq), kl_diag_gaussians(mq, sq, torch.zeros(10), torch.zeros(10)), atol=1e-5)


def test_log_prob_matches_torch():
    g = _gen(4)
    x, m, s = (torch.randn(8, 3, generator=g) for _ in range(3))
    assert torch.allclose(gaussian_log_prob(x, m, s), diag_gaussian(m, s).log_prob(x), atol=1e-5)


def test_rsample_is_seeded_and_differentiable():
    m = torch.zeros(4, 2, requires_grad=True)
    s = torch.zeros(4, 2, requires_grad=True)
    a, b = rsample(m, s, _gen(5)), rsample(m, s, _gen(5))
    assert torch.equal(a, b)
    a.sum().backward()
    assert m.grad is not None and s.grad is not None


def test_ensemble_matches_separate_mlps_and_detach():
    ens = init_params_(EnsembleMLP(2, 6, [16, 16], 1), _gen())
    x = torch.randn(5, 6, generator=_gen(1))
    out = ens(x)
    assert out.shape == (2, 5, 1)
    for k in range(2):
        h = x
        for i, layer in enumerate(ens.layers):
            h = h @ layer.weight[k] + layer.bias[k]
            if i < len(ens.layers) - 1:
                h = torch.relu(h)
        assert torch.allclose(out[k], h, atol=1e-5)
    # detach_params: gradients reach the input, not the weights
    xi = x.clone().requires_grad_(True)
    ens(xi, detach_params=True).sum().backward()
    assert xi.grad.abs().sum() > 0
    assert all(p.grad is None for p in ens.parameters())


def test_init_params_depends_only_on_the_generator():
    torch.manual_seed(123)
    a = init_params_(mlp(3, [8], 2), _gen(7))
    torch.manual_seed(456)
    b = init_params_(mlp(3, [8], 2), _gen(7))
    assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))
