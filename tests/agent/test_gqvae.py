"""GQ-VAE: nearest-code matching, the direction of each loss term's gradient, usage statistics, training."""

from __future__ import annotations

import math

import pytest
import torch

from dcmrl_agent.common.nets import GaussianMLP, init_params_
from dcmrl_agent.meta.gqvae import GQVAE, GaussianCodebook, codebook_usage


def _set_codes(codebook: GaussianCodebook, means, scales=None) -> None:
    with torch.no_grad():
        codebook.means.copy_(torch.tensor(means, dtype=torch.float32))
        if scales is not None:
            codebook.log_scales.copy_(torch.tensor(scales, dtype=torch.float32).log())


def _gauss(means, scales):
    return torch.tensor(means, dtype=torch.float32), torch.tensor(scales, dtype=torch.float32).log()


# ------------------------------------------------------------------------------------------ matching
def test_matching_on_mean_and_scale_disagrees_with_mean_only():
    means, scales = [[0.0], [0.5]], [[1.0], [3.0]]
    gq = GaussianCodebook(num_codes=2, dim=1, quantizer="gq")
    vq = GaussianCodebook(num_codes=2, dim=1, quantizer="vq")
    _set_codes(gq, means, scales)
    _set_codes(vq, means)
    mean, log_std = _gauss([[0.4]], [[1.0]])
    # mean only: |0.4 - 0.5| < |0.4 - 0|; with the scale: (0.16 + 0) < (0.01 + 4)
    assert vq.match(mean).tolist() == [1]
    assert gq.match(mean, log_std).tolist() == [0]
    assert torch.allclose(gq.distances(mean, log_std), torch.tensor([[0.16, 4.01]]), atol=1e-6)


def test_matching_hand_made_codebook_batched_shapes():
    cb = GaussianCodebook(num_codes=3, dim=2, quantizer="gq")
    _set_codes(cb, [[0, 0], [5, 5], [0, 0]], [[1, 1], [1, 1], [0.1, 0.1]])
    mean, log_std = _gauss(
        [[[4.0, 6.0], [0.1, -0.1]], [[0.0, 0.0], [-0.2, 0.3]]],
        [[[1.0, 1.0], [0.9, 1.2]], [[0.05, 0.2], [0.2, 0.1]]],
    )
    idx = cb.match(mean, log_std)
    assert idx.shape == (2, 2) and idx.dtype == torch.int64
    assert idx.tolist() == [[1, 0], [2, 2]]
    # brute force agrees
    keys = cb.keys().detach()
    q = torch.cat([mean, log_std.exp()], -1).reshape(-1, 4)
    brute = torch.tensor([min(range(3), key=lambda k: float(((qi - keys[k]) ** 2).sum())) for qi in q])
    assert idx.flatten().tolist() == brute.tolist()


def test_gq_needs_log_std_and_checks_dims():
    cb = GaussianCodebook(num_codes=4, dim=3)
    with pytest.raises(ValueError):
        cb.match(torch.zeros(2, 3))
    with pytest.raises(ValueError):
        cb.match(torch.zeros(2, 2), torch.zeros(2, 2))
    with pytest.raises(ValueError):
        GaussianCodebook(quantizer="bogus")  # type: ignore[arg-type]


def test_codebook_init_is_seeded():
    a = GQVAE(3, 4, generator=torch.Generator().manual_seed(1))
    b = GQVAE(3, 4, generator=torch.Generator().manual_seed(1))
    c = GQVAE(3, 4, generator=torch.Generator().manual_seed(2))
    for pa, pb in zip(a.parameters(), b.parameters()):
        assert torch.equal(pa, pb)
    assert not torch.equal(a.codebook.means, c.codebook.means)
    assert a.codebook.means.shape == (16, 3) and a.codebook.log_scales.shape == (16, 3)
    assert GQVAE(3, 4, quantizer="vq").codebook.log_scales is None


# --------------------------------------------------------------------------------- forward values
@pytest.mark.parametrize("quantizer", ["gq", "vq"])
def test_forward_values_are_the_codes(quantizer):
    model = GQVAE(2, 3, num_codes=2, quantizer=quantizer, decoder_hidden=(8,))
    _set_codes(model.codebook, [[0, 0], [3, 3]], [[1, 1], [2, 2]] if quantizer == "gq" else None)
    mean, log_std = _gauss([[0.2, -0.1], [2.5, 3.5]], [[1.0, 1.1], [1.5, 2.5]])
    out = model(mean, log_std, torch.zeros(2, 3))
    assert out.indices.tolist() == [0, 1]
    assert torch.allclose(out.mean, torch.tensor([[0.0, 0.0], [3.0, 3.0]]))
    if quantizer == "gq":
        assert torch.allclose(out.log_std.exp(), torch.tensor([[1.0, 1.0], [2.0, 2.0]]))
        expected = ((0.04 + 0.01 + 0 + 0.01) + (0.25 + 0.25 + 0.25 + 0.25)) / 2
    else:
        assert torch.equal(out.log_std, log_std)  # the encoder's own scale
        expected = ((0.04 + 0.01) + (0.25 + 0.25)) / 2
    assert out.losses["commitment"].item() == pytest.approx(expected, rel=1e-5)
    assert out.losses["codebook"].item() == pytest.approx(expected, rel=1e-5)
    assert torch.equal(out.decoder_input, out.mean)
    recon = out.reconstruction.pow(2).sum(-1).mean()
    assert out.losses["reconstruction"].item() == pytest.approx(recon.item(), rel=1e-6)
    total = out.losses["commitment"] + 0.25 * out.losses["codebook"] + out.losses["reconstruction"]
    assert out.losses["total"].item() == pytest.approx(total.item(), rel=1e-6)


def test_decode_from_sample_uses_the_generator():
    model = GQVAE(3, 2, decode_from="sample")
    mean, log_std = torch.zeros(5, 3), torch.zeros(5, 3)
    a = model(mean, log_std, torch.zeros(5, 2), generator=torch.Generator().manual_seed(0))
    b = model(mean, log_std, torch.zeros(5, 2), generator=torch.Generator().manual_seed(0))
    c = model(mean, log_std, torch.zeros(5, 2), generator=torch.Generator().manual_seed(1))
    assert torch.equal(a.decoder_input, b.decoder_input)
    assert not torch.equal(a.decoder_input, c.decoder_input)
    assert not torch.equal(a.decoder_input, a.mean)


# ------------------------------------------------------------------------------- gradient routing
def _leaf_outputs(model: GQVAE, n: int = 6):
    gen = torch.Generator().manual_seed(3)
    mean = torch.randn(n, model.code_dim, generator=gen).requires_grad_(True)
    log_std = (0.3 * torch.randn(n, model.code_dim, generator=gen)).requires_grad_(True)
    target = torch.randn(n, model.target_dim, generator=gen)
    return mean, log_std, target


def _grad(t: torch.Tensor | None, like: torch.Tensor) -> torch.Tensor:
    return torch.zeros_like(like) if t is None else t


def _grads(model, mean, log_std, term):
    """Backpropagate one loss term; gradients (zeros where none arrived) of every party."""
    model.zero_grad(set_to_none=True)
    mean.grad = log_std.grad = None
    out = model(mean, log_std, _leaf_outputs(model, n=mean.shape[0])[2])
    out.losses[term].backward()
    cb = model.codebook
    cb_log = _grad(cb.log_scales.grad, cb.log_scales) if cb.log_scales is not None else torch.zeros(1)
    dec = sum(float(_grad(p.grad, p).abs().sum()) for p in model.decoder.parameters())
    return out, _grad(mean.grad, mean), _grad(log_std.grad, log_std), _grad(cb.means.grad, cb.means), cb_log, dec


@pytest.mark.parametrize("quantizer", ["gq", "vq"])
def test_commitment_moves_only_the_encoder_output(quantizer):
    model = GQVAE(3, 4, num_codes=5, quantizer=quantizer, decoder_hidden=(8,))
    mean, log_std, _ = _leaf_outputs(model)
    _, g_mean, g_log, cb_mean, cb_log, dec = _grads(model, mean, log_std, "commitment")
    assert g_mean.abs().sum() > 0
    if quantizer == "gq":
        assert g_log.abs().sum() > 0
    assert cb_mean.abs().sum() == 0 and cb_log.abs().sum() == 0 and dec == 0


@pytest.mark.parametrize("quantizer", ["gq", "vq"])
def test_codebook_term_moves_only_the_matched_codes(quantizer):
    model = GQVAE(3, 4, num_codes=16, quantizer=quantizer, decoder_hidden=(8,))
    mean, log_std, _ = _leaf_outputs(model, n=3)
    out, g_mean, g_log, cb_mean, cb_log, dec = _grads(model, mean, log_std, "codebook")
    assert g_mean.abs().sum() == 0 and g_log.abs().sum() == 0 and dec == 0
    used = torch.zeros(16, dtype=torch.bool)
    used[out.indices] = True
    assert (cb_mean[used].abs().sum(-1) > 0).all()
    assert cb_mean[~used].abs().sum() == 0
    if quantizer == "gq":
        assert (cb_log[used].abs().sum(-1) > 0).all() and cb_log[~used].abs().sum() == 0
    # one gradient step on the codebook term alone brings the matched codes closer
    with torch.no_grad():
        before = (out.mean - mean).pow(2).sum()
        model.codebook.means -= 0.1 * cb_mean
        after = (model.codebook.means[out.indices] - mean).pow(2).sum()
    assert after < before


@pytest.mark.parametrize("quantizer", ["gq", "vq"])
def test_reconstruction_reaches_the_encoder_straight_through(quantizer):
    model = GQVAE(3, 4, num_codes=5, quantizer=quantizer, decoder_hidden=(8,))
    mean, log_std, target = _leaf_outputs(model)
    out, g_mean, g_log, cb_mean, cb_log, dec = _grads(model, mean, log_std, "reconstruction")
    assert cb_mean.abs().sum() == 0 and cb_log.abs().sum() == 0 and dec > 0
    # the encoder's gradient is exactly the gradient at the decoder input (identity straight-through)
    z = out.mean.detach().clone().requires_grad_(True)
    (model.decoder(z) - target).pow(2).sum(-1).mean().backward()
    assert g_mean.abs().sum() > 0
    assert torch.allclose(g_mean, z.grad, atol=1e-7)
    assert g_log.abs().sum() == 0  # decode_from="mean": the scale does not reach the decoder


def test_reconstruction_reaches_log_std_when_decoding_samples():
    model = GQVAE(3, 4, num_codes=5, decode_from="sample", decoder_hidden=(8,))
    mean, log_std, target = _leaf_outputs(model)
    out = model(mean, log_std, target, generator=torch.Generator().manual_seed(0))
    out.losses["reconstruction"].backward()
    assert log_std.grad.abs().sum() > 0 and model.codebook.log_scales.grad is None


# ----------------------------------------------------------------------------------------- usage
def test_usage_statistics_on_known_assignments():
    u = codebook_usage(torch.tensor([0, 0, 1, 1]), 4)
    assert u.counts.tolist() == [2, 2, 0, 0]
    assert u.fraction_used == 0.5 and u.perplexity == pytest.approx(2.0)
    u = codebook_usage(torch.arange(16).repeat(3).reshape(6, 8), 16)
    assert u.counts.tolist() == [3] * 16 and u.fraction_used == 1.0 and u.perplexity == pytest.approx(16.0)
    u = codebook_usage(torch.full((10,), 7), 16)
    assert u.fraction_used == 1 / 16 and u.perplexity == pytest.approx(1.0)
    u = codebook_usage(torch.tensor([0, 0, 0, 1]), 2)  # p = (3/4, 1/4)
    h = -(0.75 * math.log(0.75) + 0.25 * math.log(0.25))
    assert u.perplexity == pytest.approx(math.exp(h))
    assert u.as_dict("ctx/") == {"ctx/codes_used": 2.0, "ctx/usage_fraction": 1.0, "ctx/perplexity": u.perplexity}
    assert codebook_usage(torch.zeros(0, dtype=torch.long), 4).perplexity == 0.0


def test_restart_dead_codes_moves_only_unused_codes():
    model = GQVAE(2, 2, num_codes=4, decoder_hidden=(8,))
    _set_codes(model.codebook, [[0, 0], [1, 1], [2, 2], [3, 3]], [[1, 1]] * 4)
    mean, log_std = _gauss([[0.1, 0.0], [0.0, 0.1], [2.9, 3.0]], [[1.0, 1.0], [1.0, 1.0], [0.5, 0.5]])
    usage = model.usage(model.codebook.match(mean, log_std))
    assert usage.counts.tolist() == [2, 0, 0, 1]
    n = model.codebook.restart_dead_codes_(usage.counts, mean, log_std, torch.Generator().manual_seed(0))
    assert n == 2
    means = model.codebook.means.detach()
    assert means[0].tolist() == [0, 0] and means[3].tolist() == [3, 3]
    for k in (1, 2):
        assert any(torch.allclose(means[k], m) for m in mean)
    assert model.codebook.restart_dead_codes_(torch.ones(4), mean, log_std, torch.Generator()) == 0


# -------------------------------------------------------------------------------------- training
@pytest.mark.parametrize("quantizer", ["gq", "vq"])
def test_training_decreases_each_loss(quantizer):
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(64, 6, generator=gen)
    encoder = init_params_(GaussianMLP(6, 3, (32,)), gen)
    model = GQVAE(3, 6, num_codes=8, quantizer=quantizer, decoder_hidden=(32,), generator=gen)
    opt = torch.optim.Adam([*encoder.parameters(), *model.parameters()], lr=1e-2)

    def losses():
        return model(*encoder(x), x).losses

    with torch.no_grad():
        before = {k: v.item() for k, v in losses().items()}
    for _ in range(60):
        opt.zero_grad()
        losses()["total"].backward()
        opt.step()
    with torch.no_grad():
        after = {k: v.item() for k, v in losses().items()}
    for key in ("commitment", "codebook", "reconstruction", "total"):
        assert after[key] < before[key], (key, before, after)


def test_forward_accepts_leading_task_dims():
    model = GQVAE(5, 7, decoder_hidden=(8,))
    gen = torch.Generator().manual_seed(0)
    mean, log_std, target = torch.randn(4, 3, 5, generator=gen), torch.zeros(4, 3, 5), torch.randn(4, 3, 7)
    out = model(mean, log_std, target)
    assert out.mean.shape == out.log_std.shape == (4, 3, 5) and out.indices.shape == (4, 3)
    assert out.reconstruction.shape == (4, 3, 7)
    assert all(v.shape == () for v in out.losses.values())
    flat = model(mean.reshape(12, 5), log_std.reshape(12, 5), target.reshape(12, 7))
    assert torch.equal(flat.indices, out.indices.reshape(12))
    assert torch.allclose(flat.losses["total"], out.losses["total"])
    with pytest.raises(ValueError):
        model(mean, log_std, target[:, :2])
