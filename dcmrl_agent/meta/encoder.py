"""Task-context encoder ``pi(C | X)``: a set transformer over transitions -> a diagonal Gaussian context.

Building blocks follow Lee et al. (2019), "Set Transformer":

* :class:`MAB` (multihead attention block): ``H = LN(Q + MHA(Q, K, K))``, ``out = LN(H + rFF(H))``;
* :class:`SAB` (``MAB(X, X)``): quadratic in the set size, for small sets only;
* :class:`ISAB` (``H = MAB(I, X)`` with ``m`` learnt inducing points, ``out = MAB(X, H)``): the
  attention matrices are ``m x n`` and ``n x m``, so 8192 transitions never build an ``n x n`` matrix;
* :class:`PMA` (pooling by multihead attention with one learnt seed): ``MAB(S, rFF(X))``, which is
  permutation *invariant* over the set.

:class:`TaskEncoder` = a linear input projection, ``num_layers`` ISAB (or SAB) blocks, PMA, and a
:class:`~dcmrl_agent.common.nets.GaussianHead`. Input ``(..., n, feat)`` (usually ``(n_tasks, n_transitions,
feat)``; the set size ``n`` may differ from call to call), an optional boolean ``mask`` ``(..., n)``
(``True`` = a real transition, ``False`` = padding; every set needs at least one real element),
output ``(mean, log_std)`` of shape ``(..., context_dim)``. Padded elements are ignored exactly: the
output equals the output for the set without them.

Each transition is one flat vector; :func:`transition_features` builds ``(s, z, r, done, s')``.
All parameters can be drawn from an explicit ``torch.Generator`` (:meth:`TaskEncoder.reset_parameters`).
"""

from __future__ import annotations

import math
from typing import Literal, Optional

import torch
import torch.nn.functional as F
from torch import nn
from torch.distributions import Independent

from dcmrl_agent.common.nets import GaussianHead, diag_gaussian, init_params_, kl_to_standard_normal, mlp

Block = Literal["isab", "sab"]


def transition_features(
    obs: torch.Tensor,
    skill: torch.Tensor,
    reward: torch.Tensor,
    done: torch.Tensor,
    next_obs: torch.Tensor,
) -> torch.Tensor:
    """The flat transition vector ``(s, z, r, done, s')`` the encoder reads, shape ``(..., feature_dim)``.

    ``reward`` and ``done`` may have shape ``(...)`` or ``(..., 1)``; ``done`` is cast to the float
    dtype of ``obs``.
    """

    def column(x: torch.Tensor) -> torch.Tensor:
        x = x.to(obs.dtype)
        return x if x.dim() == obs.dim() else x.unsqueeze(-1)

    return torch.cat([obs, skill.to(obs.dtype), column(reward), column(done), next_obs.to(obs.dtype)], dim=-1)


def feature_dim(obs_dim: int, skill_dim: int) -> int:
    """Length of :func:`transition_features`: ``2 * obs_dim + skill_dim + 2``."""
    return 2 * obs_dim + skill_dim + 2


def _uniform_(param: torch.Tensor, generator: torch.Generator) -> None:
    """Xavier-uniform initialisation of a ``(..., k, dim)`` parameter from ``generator``."""
    bound = math.sqrt(6.0 / (param.shape[-2] + param.shape[-1]))
    noise = torch.rand(param.shape, generator=generator, device=generator.device, dtype=param.dtype)
    with torch.no_grad():
        param.copy_((noise * 2.0 - 1.0) * bound)


class MAB(nn.Module):
    """Multihead attention block ``MAB(Q, K)`` of Lee et al. (2019).

    ``forward(q, k, key_mask)``: ``q`` ``(B, Lq, dim)``, ``k`` ``(B, Lk, dim)``, ``key_mask``
    ``(B, Lk)`` boolean (``True`` = attend) or ``None``; returns ``(B, Lq, dim)``. Attention is
    computed with :func:`torch.nn.functional.scaled_dot_product_attention` (the score matrix is
    ``Lq x Lk`` per head).
    """

    def __init__(self, dim: int, num_heads: int, layer_norm: bool = True) -> None:
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"hidden size {dim} is not a multiple of num_heads {num_heads}")
        self.dim, self.num_heads = dim, num_heads
        self.q_proj, self.k_proj, self.v_proj = nn.Linear(dim, dim), nn.Linear(dim, dim), nn.Linear(dim, dim)
        self.out_proj = nn.Linear(dim, dim)
        self.ff = mlp(dim, (dim,), dim)
        self.ln0: nn.Module = nn.LayerNorm(dim) if layer_norm else nn.Identity()
        self.ln1: nn.Module = nn.LayerNorm(dim) if layer_norm else nn.Identity()

    def _heads(self, x: torch.Tensor) -> torch.Tensor:
        b, n, _ = x.shape
        return x.view(b, n, self.num_heads, self.dim // self.num_heads).transpose(1, 2)

    def forward(self, q: torch.Tensor, k: torch.Tensor, key_mask: Optional[torch.Tensor] = None) -> torch.Tensor:
        attn_mask = None if key_mask is None else key_mask[:, None, None, :]
        heads = F.scaled_dot_product_attention(
            self._heads(self.q_proj(q)), self._heads(self.k_proj(k)), self._heads(self.v_proj(k)), attn_mask=attn_mask
        )
        h = self.ln0(q + self.out_proj(heads.transpose(1, 2).reshape(q.shape[0], q.shape[1], self.dim)))
        return self.ln1(h + self.ff(h))


class SAB(nn.Module):
    """Set attention block ``MAB(X, X)``: ``n x n`` attention, permutation equivariant."""

    def __init__(self, dim: int, num_heads: int, layer_norm: bool = True) -> None:
        super().__init__()
        self.mab = MAB(dim, num_heads, layer_norm)

    def forward(self, x: torch.Tensor, mask: Optional[torch.Tensor] = None) -> torch.Tensor:
        return self.mab(x, x, mask)


class ISAB(nn.Module):
    """Induced set attention block with ``num_inducing`` learnt points: ``MAB(X, MAB(I, X))``.

    Cost and memory are linear in the set size (``m x n`` and ``n x m`` attention); permutation
    equivariant; padded elements (``mask == False``) are never attended to.
    """

    def __init__(self, dim: int, num_heads: int, num_inducing: int, layer_norm: bool = True) -> None:
        super().__init__()
        self.inducing = nn.Parameter(torch.empty(1, num_inducing, dim))
        nn.init.xavier_uniform_(self.inducing[0], generator=torch.Generator().manual_seed(0))
        self.mab0 = MAB(dim, num_heads, layer_norm)
        self.mab1 = MAB(dim, num_heads, layer_norm)

    def forward(self, x: torch.Tensor, mask: Optional[torch.Tensor] = None) -> torch.Tensor:
        h = self.mab0(self.inducing.expand(x.shape[0], -1, -1), x, mask)
        return self.mab1(x, h)


class PMA(nn.Module):
    """Pooling by multihead attention with one learnt seed: ``MAB(S, rFF(X))`` -> ``(B, dim)``."""

    def __init__(self, dim: int, num_heads: int, layer_norm: bool = True) -> None:
        super().__init__()
        self.seed = nn.Parameter(torch.empty(1, 1, dim))
        nn.init.xavier_uniform_(self.seed[0], generator=torch.Generator().manual_seed(0))
        self.ff = mlp(dim, (dim,))
        self.mab = MAB(dim, num_heads, layer_norm)

    def forward(self, x: torch.Tensor, mask: Optional[torch.Tensor] = None) -> torch.Tensor:
        return self.mab(self.seed.expand(x.shape[0], -1, -1), self.ff(x), mask)[:, 0]


class TaskEncoder(nn.Module):
    """Set transformer ``pi(C | X)`` from a set of transitions to a diagonal Gaussian task context.

    Args:
        feature_dim: length of one transition vector (see :func:`feature_dim`).
        context_dim: dimension ``e`` of the task context (5 maze, 6 kitchen).
        hidden: width of every attention block (128).
        num_layers: number of ISAB / SAB blocks before pooling (2).
        num_heads: attention heads per block (4).
        num_inducing: inducing points per ISAB (32).
        block: ``"isab"`` (default; linear in the set size) or ``"sab"`` (quadratic: small sets only).
        layer_norm: layer normalisation inside the attention blocks.
        log_std_min, log_std_max: clamp of the context's log-std.
        generator: draws every parameter; ``None`` = a generator seeded 0 (construction never
            depends on the global RNG).
    """

    def __init__(
        self,
        feature_dim: int,
        context_dim: int = 5,
        hidden: int = 128,
        num_layers: int = 2,
        num_heads: int = 4,
        num_inducing: int = 32,
        block: Block = "isab",
        layer_norm: bool = True,
        log_std_min: float = -10.0,
        log_std_max: float = 2.0,
        generator: Optional[torch.Generator] = None,
    ) -> None:
        super().__init__()
        if block not in ("isab", "sab"):
            raise ValueError(f"block must be 'isab' or 'sab', got {block!r}")
        self.feature_dim, self.context_dim, self.hidden = int(feature_dim), int(context_dim), int(hidden)
        self.input = nn.Linear(feature_dim, hidden)
        blocks: list[nn.Module] = [
            ISAB(hidden, num_heads, num_inducing, layer_norm) if block == "isab" else SAB(hidden, num_heads, layer_norm)
            for _ in range(num_layers)
        ]
        self.blocks = nn.ModuleList(blocks)
        self.pool = PMA(hidden, num_heads, layer_norm)
        self.head = GaussianHead(hidden, context_dim, log_std_min, log_std_max)
        self.reset_parameters(generator if generator is not None else torch.Generator().manual_seed(0))

    def reset_parameters(self, generator: torch.Generator) -> None:
        """Re-draw every parameter from ``generator`` (linear layers as in :func:`~dcmrl_agent.common.nets.init_params_`,
        inducing points and the pooling seed Xavier-uniform; layer norms to 1 / 0)."""
        init_params_(self, generator)
        for sub in self.modules():
            if isinstance(sub, ISAB):
                _uniform_(sub.inducing, generator)
            elif isinstance(sub, PMA):
                _uniform_(sub.seed, generator)
            elif isinstance(sub, nn.LayerNorm):
                sub.reset_parameters()

    def embed(self, transitions: torch.Tensor, mask: Optional[torch.Tensor] = None) -> torch.Tensor:
        """The pooled set feature ``(..., hidden)`` before the Gaussian head (same arguments as :meth:`forward`)."""
        if transitions.dim() < 2 or transitions.shape[-1] != self.feature_dim:
            raise ValueError(
                f"expected transitions of shape (..., n, {self.feature_dim}), got {tuple(transitions.shape)}"
            )
        lead, n = transitions.shape[:-2], transitions.shape[-2]
        if n == 0:
            raise ValueError("cannot encode an empty set of transitions")
        x = transitions.reshape(-1, n, self.feature_dim)
        key_mask = None
        if mask is not None:
            if mask.shape != transitions.shape[:-1]:
                raise ValueError(f"mask of shape {tuple(mask.shape)} for transitions {tuple(transitions.shape)}")
            key_mask = mask.reshape(-1, n).to(torch.bool)
            if not bool(key_mask.any(-1).all()):
                raise ValueError("every set needs at least one unmasked transition")
            x = x.masked_fill(~key_mask[..., None], 0.0)  # padding may hold anything, even NaN
        h = self.input(x)
        for blk in self.blocks:
            h = blk(h, key_mask)
        return self.pool(h, key_mask).reshape(*lead, self.hidden)

    def forward(
        self, transitions: torch.Tensor, mask: Optional[torch.Tensor] = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mean, log_std)`` ``(..., context_dim)`` of ``pi(C | X)`` for sets ``(..., n, feature_dim)``.

        Args:
            transitions: one set per leading index, e.g. ``(n_tasks, n_transitions, feature_dim)``;
                a single set ``(n, feature_dim)`` gives ``(context_dim,)``.
            mask: optional boolean ``(..., n)``; ``False`` marks padding, which is ignored.
        """
        return self.head(self.embed(transitions, mask))

    def distribution(self, transitions: torch.Tensor, mask: Optional[torch.Tensor] = None) -> Independent:
        """The context posterior as a ``torch.distributions`` object."""
        return diag_gaussian(*self(transitions, mask))

    @staticmethod
    def kl_to_prior(mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
        """``KL(pi(C | X) || N(0, I))`` of shape ``(...)`` (summed over the context dimension)."""
        return kl_to_standard_normal(mean, log_std)
