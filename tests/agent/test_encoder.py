"""Task-context encoder: shapes for several set sizes, permutation invariance, masks, KL, memory, training."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from dcmrl_agent.meta.encoder import ISAB, TaskEncoder, feature_dim, transition_features


def _encoder(feat: int = 7, context: int = 5, hidden: int = 16, **kw) -> TaskEncoder:
    return TaskEncoder(feat, context, hidden=hidden, num_heads=2, num_inducing=8, **kw)


def _sets(*shape: int, seed: int = 0) -> torch.Tensor:
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("n", [1, 4, 37, 1024])
def test_output_shapes_for_several_set_sizes(n):
    enc = _encoder()
    mean, log_std = enc(_sets(3, n, 7))
    assert mean.shape == (3, 5) and log_std.shape == (3, 5)
    assert torch.isfinite(mean).all() and torch.isfinite(log_std).all()
    assert enc.embed(_sets(3, n, 7)).shape == (3, 16)


def test_single_set_and_extra_leading_dims():
    enc = _encoder(context=6)
    x = _sets(2, 3, 9, 7)
    mean, log_std = enc(x)
    assert mean.shape == (2, 3, 6)
    single, _ = enc(x[1, 2])
    assert single.shape == (6,)
    assert torch.allclose(single, mean[1, 2], atol=1e-6)
    assert enc.distribution(x).batch_shape == (2, 3) and enc.distribution(x).event_shape == (6,)


def test_bad_inputs_raise():
    enc = _encoder()
    with pytest.raises(ValueError):
        enc(_sets(2, 4, 6))  # wrong feature size
    with pytest.raises(ValueError):
        enc(_sets(2, 0, 7))
    with pytest.raises(ValueError):
        enc(_sets(2, 4, 7), mask=torch.ones(2, 5, dtype=torch.bool))
    with pytest.raises(ValueError):
        enc(_sets(2, 4, 7), mask=torch.tensor([[True] * 4, [False] * 4]))
    with pytest.raises(ValueError):
        TaskEncoder(7, block="lstm")  # type: ignore[arg-type]


@pytest.mark.parametrize("block", ["isab", "sab"])
def test_permutation_invariance_over_the_set(block):
    enc = _encoder(block=block)
    x = _sets(4, 50, 7)
    gen = torch.Generator().manual_seed(1)
    perm = torch.stack([torch.randperm(50, generator=gen) for _ in range(4)])
    x_perm = torch.gather(x, 1, perm[..., None].expand(-1, -1, 7))
    assert not torch.equal(x, x_perm)
    m0, s0 = enc(x)
    m1, s1 = enc(x_perm)
    assert torch.allclose(m0, m1, atol=1e-5) and torch.allclose(s0, s1, atol=1e-5)
    # but the output does depend on the set's contents
    m2, _ = enc(x * 2.0)
    assert not torch.allclose(m0, m2, atol=1e-3)


def test_tasks_are_encoded_independently():
    enc = _encoder()
    x = _sets(3, 20, 7)
    m_all, _ = enc(x)
    m_one, _ = enc(x[1:2])
    assert torch.allclose(m_all[1:2], m_one, atol=1e-6)


@pytest.mark.parametrize("block", ["isab", "sab"])
def test_mask_ignores_padding_exactly(block):
    enc = _encoder(block=block)
    valid = [5, 12, 1]
    x = _sets(3, 12, 7) * 3.0
    mask = torch.arange(12)[None, :] < torch.tensor(valid)[:, None]
    junk = x.clone()
    junk[~mask] = 1e6
    junk[2, 5] = float("nan")
    mean, log_std = enc(junk, mask)
    for i, k in enumerate(valid):
        ref_mean, ref_log_std = enc(x[i, :k])
        assert torch.allclose(mean[i], ref_mean, atol=1e-5)
        assert torch.allclose(log_std[i], ref_log_std, atol=1e-5)
    # without the mask the padding changes the result
    unmasked, _ = enc(torch.where(torch.isnan(junk), 0.0, junk))
    assert not torch.allclose(unmasked[0], mean[0], atol=1e-3)


def test_mask_gradients_do_not_reach_padding():
    enc = _encoder()
    x = _sets(2, 6, 7).requires_grad_(True)
    mask = torch.tensor([[True] * 3 + [False] * 3, [True] * 6])
    enc(x, mask)[0].sum().backward()
    assert x.grad[0, 3:].abs().sum() == 0 and x.grad[0, :3].abs().sum() > 0


def test_kl_to_standard_normal_values():
    kl = TaskEncoder.kl_to_prior
    assert kl(torch.zeros(3, 5), torch.zeros(3, 5)).tolist() == [0.0, 0.0, 0.0]
    assert kl(torch.ones(5), torch.zeros(5)).item() == pytest.approx(2.5)
    assert kl(torch.zeros(1), torch.tensor([math.log(2.0)])).item() == pytest.approx(1.5 - math.log(2.0))
    mean, log_std = torch.tensor([0.3, -1.2]), torch.tensor([-0.5, 0.4])
    ref = torch.distributions.kl_divergence(
        torch.distributions.Normal(mean, log_std.exp()), torch.distributions.Normal(0.0, 1.0)
    ).sum()
    assert kl(mean, log_std).item() == pytest.approx(ref.item(), rel=1e-6)


def test_large_sets_never_build_an_n_by_n_attention_matrix(monkeypatch):
    """8192 transitions x 20 tasks (as in maze posterior updates): every score matrix is at most n x m."""
    seen: list[tuple[int, int, int]] = []
    sdpa = F.scaled_dot_product_attention

    def probe(q, k, v, **kw):
        seen.append((q.shape[0], q.shape[-2], k.shape[-2]))
        return sdpa(q, k, v, **kw)

    monkeypatch.setattr(F, "scaled_dot_product_attention", probe)
    n = 8192
    enc = TaskEncoder(7, 5, hidden=8, num_layers=2, num_heads=1, num_inducing=8)
    with torch.no_grad():
        mean, _ = enc(torch.zeros(20, n, 7))
    assert mean.shape == (20, 5)
    assert seen and all(b == 20 for b, _, _ in seen)
    assert max(lq * lk for _, lq, lk in seen) <= n * 8
    # the probe does see a quadratic block when there is one
    seen.clear()
    _encoder(block="sab")(torch.zeros(2, 64, 7))
    assert (64, 64) in {(lq, lk) for _, lq, lk in seen}


def test_parameters_come_from_the_generator():
    a = _encoder(generator=torch.Generator().manual_seed(5))
    b = _encoder(generator=torch.Generator().manual_seed(5))
    c = _encoder(generator=torch.Generator().manual_seed(6))
    for (name, pa), pb in zip(a.named_parameters(), b.parameters()):
        assert torch.equal(pa, pb), name
    isab_a = next(m for m in a.modules() if isinstance(m, ISAB))
    isab_c = next(m for m in c.modules() if isinstance(m, ISAB))
    assert not torch.equal(isab_a.inducing, isab_c.inducing)
    assert not torch.equal(a.pool.seed, c.pool.seed)


def test_transition_features_layout():
    obs, nxt = torch.zeros(4, 10, 3), torch.ones(4, 10, 3)
    z = torch.full((4, 10, 2), 2.0)
    feats = transition_features(obs, z, torch.full((4, 10), 5.0), torch.ones(4, 10, dtype=torch.bool), nxt)
    assert feats.shape == (4, 10, feature_dim(3, 2)) == (4, 10, 10)
    assert feats[0, 0].tolist() == [0, 0, 0, 2, 2, 5, 1, 1, 1, 1]
    feats1 = transition_features(obs, z, torch.full((4, 10, 1), 5.0), torch.ones(4, 10, 1), nxt)
    assert torch.equal(feats, feats1)


def test_training_decreases_each_loss():
    """Sets from two tasks (shifted distributions): fit the context mean to a per-task target; then the KL."""
    gen = torch.Generator().manual_seed(0)
    shift = torch.tensor([-1.0, 1.0])[:, None, None]
    x = torch.randn(2, 16, 7, generator=gen) + shift
    target = torch.tensor([[-1.0] * 5, [1.0] * 5])
    for loss_name in ("fit", "kl"):
        enc = _encoder(generator=torch.Generator().manual_seed(1))
        opt = torch.optim.Adam(enc.parameters(), lr=3e-3)

        def loss(enc=enc, loss_name=loss_name):
            mean, log_std = enc(x)
            if loss_name == "fit":
                return (mean - target).pow(2).sum(-1).mean()
            return enc.kl_to_prior(mean, log_std).mean()

        with torch.no_grad():
            before = loss().item()
        for _ in range(15):
            opt.zero_grad()
            loss().backward()
            opt.step()
        with torch.no_grad():
            after = loss().item()
        assert after < 0.5 * before, (loss_name, before, after)
