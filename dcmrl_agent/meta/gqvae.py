"""Gaussian-quantisation VAE (GQ-VAE) of DCMRL, and its plain vector-quantised (VQ-VAE) variant.

An upstream encoder (the task-context encoder, or the skill encoder) outputs a diagonal Gaussian
``O = (mean, scale)`` for an input ``X``. The GQ-VAE replaces ``O`` with its nearest code ``m(O)``
in a learnable codebook of ``K`` Gaussian codes and reconstructs ``X`` from ``m(O)`` with an MLP
decoder. The loss, for one input, is

``L = ||sg[m(O)] - O||^2  +  mu * ||m(O) - sg[O]||^2  +  ||X~ - X||^2``

* ``commitment`` (first term): pulls the encoder output toward its code; no gradient reaches the
  codebook;
* ``codebook`` (second term, weighted by ``mu``, 0.25 by default): pulls the matched codes toward the
  encoder outputs; no gradient reaches the encoder;
* ``reconstruction`` (third term): trains the decoder, and reaches the encoder through the
  straight-through estimator (the quantised output has the code's value in the forward pass and the
  identity gradient toward the encoder output in the backward pass); no gradient reaches the codebook.

Conventions
-----------
* A Gaussian is a ``(mean, log_std)`` pair of shape ``(..., d)``, as in :mod:`dcmrl_agent.common.nets`.
  Matching and the two codebook terms use the *scale* ``exp(log_std)``, as in the paper: ``O`` is the
  concatenation ``(mean, scale)`` of length ``2d`` and distances are Euclidean on it. The
  straight-through estimator works on ``(mean, log_std)`` (value of the code, gradient 1 to the
  encoder's ``mean`` and ``log_std``).
* Codes are parameterised by ``means`` ``(K, d)`` and ``log_scales`` ``(K, d)`` (scale = ``exp``).
* ``quantizer="vq"`` is the VQ-VAE ablation: codes are plain vectors ``(K, d)`` matched on the mean
  only; the quantised output keeps the encoder's own ``log_std`` (unquantised, ordinary gradients),
  and the codebook terms use the mean only.
* Squared norms are summed over the feature dimension and averaged over all leading (batch)
  dimensions. ``losses["total"] = commitment + mu * codebook + reconstruction``; the unweighted
  ``codebook`` term is reported. Any further weighting (the public code scales the whole GQ loss
  by 1e-5 / 1e-4) is the caller's business.
* The decoder's input is the quantised *mean* (``decode_from="mean"``, the default: deterministic)
  or a reparameterised sample of the quantised Gaussian (``decode_from="sample"``, noise from an
  explicit ``torch.Generator``).

Dead codes: :meth:`GaussianCodebook.restart_dead_codes_` (optional, never called implicitly)
re-initialises codes that a batch did not use to randomly chosen encoder outputs of that batch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Optional

import torch
from torch import nn

from dcmrl_agent.common.nets import init_params_, mlp, rsample

Quantizer = Literal["gq", "vq"]
QUANTIZERS: tuple[str, ...] = ("gq", "vq")


def _check_quantizer(quantizer: str) -> None:
    if quantizer not in QUANTIZERS:
        raise ValueError(f"unknown quantizer {quantizer!r}; known quantizers: {', '.join(QUANTIZERS)}")


def _default_generator(generator: Optional[torch.Generator]) -> torch.Generator:
    """``generator``, or a fresh CPU generator seeded 0 (construction never reads the global RNG)."""
    return generator if generator is not None else torch.Generator().manual_seed(0)


# ------------------------------------------------------------------------------------ usage stats
@dataclass(frozen=True)
class CodebookUsage:
    """How a batch used a codebook.

    Attributes:
        counts: ``(K,)`` int64, number of inputs matched to each code.
        fraction_used: fraction of the ``K`` codes matched at least once (a float in ``[0, 1]``).
        perplexity: ``exp(H(p))`` of the empirical code distribution ``p = counts / N``
            (1 = a single code used, ``K`` = all codes used equally often); 0 for an empty batch.
    """

    counts: torch.Tensor
    fraction_used: float
    perplexity: float

    def as_dict(self, prefix: str = "") -> dict[str, float]:
        """Scalar statistics for logging: ``{prefix}codes_used``, ``{prefix}usage_fraction``, ``{prefix}perplexity``."""
        return {
            f"{prefix}codes_used": float((self.counts > 0).sum()),
            f"{prefix}usage_fraction": self.fraction_used,
            f"{prefix}perplexity": self.perplexity,
        }


def codebook_usage(indices: torch.Tensor, num_codes: int) -> CodebookUsage:
    """Usage statistics of the code ``indices`` (any shape, values in ``[0, num_codes)``)."""
    flat = indices.detach().reshape(-1).long()
    counts = torch.bincount(flat, minlength=num_codes).cpu()
    total = int(counts.sum())
    if total == 0:
        return CodebookUsage(counts=counts, fraction_used=0.0, perplexity=0.0)
    p = counts.double() / total
    entropy = -(p[p > 0] * p[p > 0].log()).sum()
    return CodebookUsage(
        counts=counts,
        fraction_used=float((counts > 0).sum()) / num_codes,
        perplexity=float(entropy.exp()),
    )


# ---------------------------------------------------------------------------------------- codebook
class GaussianCodebook(nn.Module):
    """``K`` learnable codes of dimension ``d``: diagonal Gaussians (``"gq"``) or vectors (``"vq"``).

    Args:
        num_codes: codebook size ``K`` (16 in the paper; ablations 8..128).
        dim: code dimension ``d`` (the dimension of the encoder's Gaussian).
        quantizer: ``"gq"`` (Gaussian codes matched on ``(mean, scale)``) or ``"vq"`` (vector codes
            matched on the mean).
        init_mean_std: code means are initialised ``~ N(0, init_mean_std^2)``.
        init_scale: code scales are initialised to ``init_scale`` times ``exp(U(-0.1, 0.1))``
            (``"gq"`` only).
        generator: draws the initial codes; ``None`` = a generator seeded 0.
    """

    log_scales: Optional[nn.Parameter]

    def __init__(
        self,
        num_codes: int = 16,
        dim: int = 5,
        quantizer: Quantizer = "gq",
        init_mean_std: float = 1.0,
        init_scale: float = 1.0,
        generator: Optional[torch.Generator] = None,
    ) -> None:
        super().__init__()
        _check_quantizer(quantizer)
        if num_codes < 1 or dim < 1:
            raise ValueError(f"num_codes and dim must be positive, got {num_codes} and {dim}")
        self.num_codes, self.dim, self.quantizer = int(num_codes), int(dim), quantizer
        self.init_mean_std, self.init_scale = float(init_mean_std), float(init_scale)
        self.means = nn.Parameter(torch.empty(num_codes, dim))
        if quantizer == "gq":
            self.log_scales = nn.Parameter(torch.empty(num_codes, dim))
        else:
            self.register_parameter("log_scales", None)
        self.reset_parameters(_default_generator(generator))

    @torch.no_grad()
    def reset_parameters(self, generator: torch.Generator) -> None:
        """Re-draw every code from ``generator``."""
        dev = generator.device
        means = torch.randn(self.means.shape, generator=generator, device=dev) * self.init_mean_std
        self.means.copy_(means)
        if self.log_scales is not None:
            jitter = torch.rand(self.log_scales.shape, generator=generator, device=dev) * 0.2 - 0.1
            self.log_scales.copy_(jitter + math.log(self.init_scale))

    @property
    def gaussian(self) -> bool:
        """Whether the codes are Gaussians (``quantizer == "gq"``)."""
        return self.log_scales is not None

    def scales(self) -> Optional[torch.Tensor]:
        """``(K, d)`` code scales ``exp(log_scales)``; ``None`` for vector codes."""
        return None if self.log_scales is None else self.log_scales.exp()

    def keys(self) -> torch.Tensor:
        """The vectors codes are matched on: ``(K, 2d)`` = ``(mean, scale)`` for ``"gq"``, ``(K, d)`` for ``"vq"``."""
        scales = self.scales()
        return self.means if scales is None else torch.cat([self.means, scales], dim=-1)

    def query(self, mean: torch.Tensor, log_std: Optional[torch.Tensor] = None) -> torch.Tensor:
        """The vector an encoder output is matched with: ``(mean, exp(log_std))`` or ``mean``."""
        if not self.gaussian:
            return mean
        if log_std is None:
            raise ValueError("a Gaussian codebook matches on (mean, scale): pass log_std")
        return torch.cat([mean, log_std.exp()], dim=-1)

    def distances(self, mean: torch.Tensor, log_std: Optional[torch.Tensor] = None) -> torch.Tensor:
        """Squared Euclidean distances ``(..., K)`` from each encoder output to each code."""
        q = self.query(mean, log_std)
        if q.shape[-1] != self.keys().shape[-1]:
            raise ValueError(f"encoder output of dimension {mean.shape[-1]} for codes of dimension {self.dim}")
        return (q.unsqueeze(-2) - self.keys()).pow(2).sum(-1)

    @torch.no_grad()
    def match(self, mean: torch.Tensor, log_std: Optional[torch.Tensor] = None) -> torch.Tensor:
        """Index ``(...)`` (int64) of the nearest code to each encoder output (ties: the lowest index)."""
        q = self.query(mean, log_std)
        keys = self.keys()
        if q.shape[-1] != keys.shape[-1]:
            raise ValueError(f"encoder output of dimension {mean.shape[-1]} for codes of dimension {self.dim}")
        # the distances of :meth:`distances`, squared in place (no gradient here): one buffer, same numbers
        diff = q.unsqueeze(-2) - keys
        return diff.mul_(diff).sum(-1).argmin(dim=-1)

    def lookup(self, indices: torch.Tensor) -> tuple[torch.Tensor, Optional[torch.Tensor]]:
        """Codes ``(mean, log_scale)`` of shape ``(..., d)`` for ``indices``; ``log_scale`` is ``None`` for ``"vq"``."""
        mean = self.means[indices]
        return mean, (None if self.log_scales is None else self.log_scales[indices])

    @torch.no_grad()
    def restart_dead_codes_(
        self,
        counts: torch.Tensor,
        mean: torch.Tensor,
        log_std: Optional[torch.Tensor],
        generator: torch.Generator,
    ) -> int:
        """Optional dead-code handling: move every code with ``counts == 0`` onto a random encoder output.

        ``mean`` / ``log_std`` are encoder outputs ``(..., d)`` of the batch that gave ``counts``
        (detached here); each dead code copies one of them, drawn uniformly with replacement from
        ``generator``. Returns the number of codes restarted (0 changes nothing). Optimiser state of
        the restarted rows is left as it is.
        """
        dead = (counts.to(self.means.device) == 0).nonzero().flatten()
        flat_mean = mean.detach().reshape(-1, self.dim)
        if dead.numel() == 0 or flat_mean.shape[0] == 0:
            return 0
        pick = torch.randint(flat_mean.shape[0], (dead.numel(),), generator=generator, device=generator.device)
        pick = pick.to(flat_mean.device)
        self.means[dead] = flat_mean[pick].to(self.means.dtype)
        if self.log_scales is not None:
            if log_std is None:
                raise ValueError("a Gaussian codebook needs log_std to restart codes")
            self.log_scales[dead] = log_std.detach().reshape(-1, self.dim)[pick].to(self.log_scales.dtype)
        return int(dead.numel())

    def extra_repr(self) -> str:
        return f"num_codes={self.num_codes}, dim={self.dim}, quantizer={self.quantizer!r}"


# ------------------------------------------------------------------------------------------ GQ-VAE
@dataclass
class Quantized:
    """The result of :meth:`GQVAE.quantize`.

    Attributes:
        mean, log_std: the quantised Gaussian ``(..., d)``: in the forward pass the matched code's
            values (``log_std`` = the encoder's own for ``"vq"``), in the backward pass the identity
            toward the encoder output (straight-through).
        indices: ``(...)`` int64 matched code of each input.
        code_mean, code_log_std: the matched codes with gradient to the codebook only
            (``code_log_std`` is ``None`` for ``"vq"``).
    """

    mean: torch.Tensor
    log_std: torch.Tensor
    indices: torch.Tensor
    code_mean: torch.Tensor
    code_log_std: Optional[torch.Tensor]


@dataclass
class GQOutput:
    """The result of :meth:`GQVAE.forward`.

    Attributes:
        mean, log_std, indices: as in :class:`Quantized` (the task context / skill to use downstream).
        decoder_input: ``(..., d)`` what the decoder saw (quantised mean, or a sample of it).
        reconstruction: ``(..., target_dim)`` the decoder's output ``X~``.
        losses: ``"commitment"``, ``"codebook"`` (unweighted), ``"reconstruction"`` and ``"total"``
            (``commitment + mu * codebook + reconstruction``), each a scalar tensor.
    """

    mean: torch.Tensor
    log_std: torch.Tensor
    indices: torch.Tensor
    decoder_input: torch.Tensor
    reconstruction: torch.Tensor
    losses: dict[str, torch.Tensor]


class GQVAE(nn.Module):
    """A codebook of Gaussian (or vector) codes and an MLP decoder ``code -> X~``, with the GQ losses.

    Args:
        code_dim: dimension ``d`` of the encoder's Gaussian and of the codes.
        target_dim: dimension of the reconstruction target ``X`` (the encoder's input, flattened, or
            whatever summary of it the caller chooses to reconstruct).
        num_codes: codebook size ``K`` (16 default).
        quantizer: ``"gq"`` (default) or ``"vq"``.
        mu: weight of the codebook term (0.25 default; the paper's mu = eta = iota).
        decoder_hidden: hidden layer sizes of the decoder MLP.
        decode_from: ``"mean"`` (default; the decoder sees the quantised mean) or ``"sample"`` (a
            reparameterised sample of the quantised Gaussian, noise from the ``generator`` passed to
            :meth:`forward`).
        init_mean_std, init_scale: initial codes, see :class:`GaussianCodebook`.
        generator: initialises every parameter (codes and decoder); ``None`` = a generator seeded 0.
    """

    def __init__(
        self,
        code_dim: int,
        target_dim: int,
        num_codes: int = 16,
        quantizer: Quantizer = "gq",
        mu: float = 0.25,
        decoder_hidden: Sequence[int] = (128, 128),
        decode_from: Literal["mean", "sample"] = "mean",
        init_mean_std: float = 1.0,
        init_scale: float = 1.0,
        generator: Optional[torch.Generator] = None,
    ) -> None:
        super().__init__()
        if decode_from not in ("mean", "sample"):
            raise ValueError(f"decode_from must be 'mean' or 'sample', got {decode_from!r}")
        gen = _default_generator(generator)
        self.codebook = GaussianCodebook(num_codes, code_dim, quantizer, init_mean_std, init_scale, generator=gen)
        self.decoder = mlp(code_dim, tuple(decoder_hidden), target_dim)
        init_params_(self.decoder, gen)
        self.code_dim, self.target_dim = int(code_dim), int(target_dim)
        self.mu = float(mu)
        self.decode_from = decode_from

    @property
    def num_codes(self) -> int:
        return self.codebook.num_codes

    @property
    def quantizer(self) -> str:
        return self.codebook.quantizer

    def reset_parameters(self, generator: torch.Generator) -> None:
        """Re-draw the codes and the decoder's weights from ``generator``."""
        self.codebook.reset_parameters(generator)
        init_params_(self.decoder, generator)

    def quantize(self, mean: torch.Tensor, log_std: torch.Tensor) -> Quantized:
        """Match each encoder output ``(mean, log_std)`` ``(..., d)`` to its nearest code (straight-through)."""
        indices = self.codebook.match(mean, log_std)
        code_mean, code_log_std = self.codebook.lookup(indices)
        q_mean = mean + (code_mean - mean).detach()
        q_log_std = log_std if code_log_std is None else log_std + (code_log_std - log_std).detach()
        return Quantized(q_mean, q_log_std, indices, code_mean, code_log_std)

    def decode(
        self, mean: torch.Tensor, log_std: torch.Tensor, generator: Optional[torch.Generator] = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(decoder_input, X~)`` for a (quantised) Gaussian, following ``decode_from``."""
        z = mean if self.decode_from == "mean" else rsample(mean, log_std, generator)
        return z, self.decoder(z)

    def loss_terms(
        self,
        mean: torch.Tensor,
        log_std: torch.Tensor,
        quantized: Quantized,
        reconstruction: torch.Tensor,
        target: torch.Tensor,
    ) -> dict[str, torch.Tensor]:
        """The three GQ loss terms and their total (see the module docstring for the reduction)."""
        code_mean, code_log_std = quantized.code_mean, quantized.code_log_std
        if code_log_std is None:
            enc, code = mean, code_mean
        else:
            enc = torch.cat([mean, log_std.exp()], dim=-1)
            code = torch.cat([code_mean, code_log_std.exp()], dim=-1)
        commitment = (code.detach() - enc).pow(2).sum(-1).mean()
        codebook = (code - enc.detach()).pow(2).sum(-1).mean()
        recon = (reconstruction - target).pow(2).sum(-1).mean()
        return {
            "commitment": commitment,
            "codebook": codebook,
            "reconstruction": recon,
            "total": commitment + self.mu * codebook + recon,
        }

    def forward(
        self,
        mean: torch.Tensor,
        log_std: torch.Tensor,
        target: torch.Tensor,
        generator: Optional[torch.Generator] = None,
    ) -> GQOutput:
        """Quantise the encoder output ``(mean, log_std)`` ``(..., d)``, decode it, and compute the losses.

        Args:
            mean, log_std: the encoder's Gaussian, ``(..., d)``.
            target: ``X``, ``(..., target_dim)`` with the same leading shape.
            generator: noise of ``decode_from="sample"`` (ignored for ``"mean"``).
        """
        if target.shape[:-1] != mean.shape[:-1] or target.shape[-1] != self.target_dim:
            raise ValueError(
                f"target of shape {tuple(target.shape)} for encoder outputs {tuple(mean.shape)} "
                f"and target_dim {self.target_dim}"
            )
        q = self.quantize(mean, log_std)
        z, recon = self.decode(q.mean, q.log_std, generator)
        losses = self.loss_terms(mean, log_std, q, recon, target)
        return GQOutput(q.mean, q.log_std, q.indices, z, recon, losses)

    def usage(self, indices: torch.Tensor) -> CodebookUsage:
        """:func:`codebook_usage` of ``indices`` for this codebook."""
        return codebook_usage(indices, self.num_codes)

def reconstruction_target(x: torch.Tensor, reference: Optional[torch.Tensor] = None) -> torch.Tensor:
    """What a GQ-VAE decoder reconstructs from ``x`` ``(..., D)``: ``x`` standardised per feature
    with the statistics of ``reference`` (``(..., D)``, default ``x``; detached) and divided by
    ``sqrt(D)``, so the summed squared error is a mean over features of order one whatever the raw
    scale (maze positions reach 20).

    Why: the reconstruction gradient reaches the encoder straight through the quantiser, and only
    the commitment term pulls the encoder back toward its code, so the encoder settles where the two
    balance, at a distance that grows with the reconstruction error's scale. On raw features
    (errors in the hundreds) the encoders ran far from their codes (encoder KL above 200).
    """
    x = x.detach()
    flat = (x if reference is None else reference.detach()).reshape(-1, x.shape[-1])
    std = flat.std(0, unbiased=False).clamp(min=1e-3) if flat.shape[0] > 1 else torch.ones_like(flat[0])
    return (x - flat.mean(0)) / (std * math.sqrt(x.shape[-1]))


def gq_loss(losses: dict[str, torch.Tensor], weight: float, commitment_weight: float, mu: float) -> torch.Tensor:
    """A GQ-VAE's share of the total: ``weight * (mu * codebook + reconstruction) + commitment_weight * commitment``."""
    return weight * (mu * losses["codebook"] + losses["reconstruction"]) + commitment_weight * losses["commitment"]
