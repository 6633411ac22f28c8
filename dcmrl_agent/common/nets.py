"""Network building blocks: MLPs, diagonal Gaussian heads, analytic KL terms, ensemble layers.

Conventions: a diagonal Gaussian is a ``(mean, log_std)`` pair of tensors of the same shape
``(..., d)``; KL helpers sum over the last dimension and return shape ``(...)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Optional

import torch
from torch import nn
from torch.distributions import Independent, Normal

_LOG_2PI = math.log(2.0 * math.pi)


def mlp(
    in_dim: int,
    hidden_sizes: Sequence[int],
    out_dim: Optional[int] = None,
    activation: type[nn.Module] = nn.ReLU,
) -> nn.Sequential:
    """A fully connected network ``in_dim -> hidden_sizes... -> out_dim`` with ``activation`` between layers.

    With ``out_dim=None`` the network ends with the last hidden layer's activation (a feature extractor).
    """
    layers: list[nn.Module] = []
    last = in_dim
    for size in hidden_sizes:
        # ReLU in place (a Linear's backward does not need its output): one allocation less per layer
        layers += [nn.Linear(last, size), activation(inplace=True) if activation is nn.ReLU else activation()]
        last = size
    if out_dim is not None:
        layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


# ------------------------------------------------------------------------------ diagonal Gaussians
def diag_gaussian(mean: torch.Tensor, log_std: torch.Tensor) -> Independent:
    """The ``torch.distributions`` object of a diagonal Gaussian (event dimension = last dimension)."""
    return Independent(Normal(mean, log_std.exp()), 1)


def gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """``log N(x; mean, diag(exp(log_std)^2))`` summed over the last dimension."""
    z = (x - mean) * torch.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - 0.5 * _LOG_2PI).sum(-1)


def kl_diag_gaussians(
    mean_q: torch.Tensor, log_std_q: torch.Tensor, mean_p: torch.Tensor, log_std_p: torch.Tensor
) -> torch.Tensor:
    """Analytic ``KL(q || p)`` between diagonal Gaussians, summed over the last dimension.

    ``KL = sum log(s_p / s_q) + (s_q^2 + (m_q - m_p)^2) / (2 s_p^2) - 1/2``.
    """
    var_ratio = torch.exp(2.0 * (log_std_q - log_std_p))
    mahal = (mean_q - mean_p).pow(2) * torch.exp(-2.0 * log_std_p)
    return (0.5 * (var_ratio + mahal - 1.0) - (log_std_q - log_std_p)).sum(-1)


def kl_to_standard_normal(mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Analytic ``KL(N(mean, exp(log_std)^2) || N(0, I))``, summed over the last dimension."""
    return (0.5 * (torch.exp(2.0 * log_std) + mean.pow(2) - 1.0) - log_std).sum(-1)


def rsample(
    mean: torch.Tensor, log_std: torch.Tensor, generator: Optional[torch.Generator] = None
) -> torch.Tensor:
    """A reparameterised sample ``mean + exp(log_std) * eps``, ``eps ~ N(0, I)`` drawn from ``generator``.

    The noise is drawn on the generator's device and moved to ``mean``'s device, so a CPU generator
    gives the same numbers whatever device the networks are on.
    """
    gen_device = generator.device if generator is not None else mean.device
    eps = torch.randn(mean.shape, generator=generator, device=gen_device, dtype=mean.dtype)
    return mean + log_std.exp() * eps.to(mean.device)


class GaussianHead(nn.Module):
    """A linear layer to the mean and the clamped log-std of a diagonal Gaussian of dimension ``out_dim``.

    Args:
        in_dim: input features.
        out_dim: dimension of the Gaussian.
        log_std_min, log_std_max: the log-std is clamped to this range.
    """

    def __init__(self, in_dim: int, out_dim: int, log_std_min: float = -10.0, log_std_max: float = 2.0) -> None:
        super().__init__()
        self.linear = nn.Linear(in_dim, 2 * out_dim)
        self.out_dim = out_dim
        self.log_std_min = float(log_std_min)
        self.log_std_max = float(log_std_max)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.linear(features).chunk(2, dim=-1)
        return mean, log_std.clamp(self.log_std_min, self.log_std_max)


class GaussianMLP(nn.Module):
    """An MLP ending in a :class:`GaussianHead`: ``x -> (mean, log_std)``."""

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        hidden_sizes: Sequence[int],
        log_std_min: float = -10.0,
        log_std_max: float = 2.0,
    ) -> None:
        super().__init__()
        self.body = mlp(in_dim, hidden_sizes)
        self.head = GaussianHead(hidden_sizes[-1] if hidden_sizes else in_dim, out_dim, log_std_min, log_std_max)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.head(self.body(x))

    def distribution(self, x: torch.Tensor) -> Independent:
        """The output as a ``torch.distributions`` object."""
        return diag_gaussian(*self(x))


class ResidualSkillPolicy(nn.Module):
    """``pi(z | s, c)``: a Gaussian residual on the skill prior ``p(z | s)`` (SiMPL's policy; ``c`` may be empty).

    ``mean = prior_mean + delta_mean(s, c)``, ``log_std = clamp(prior_log_std + delta_log_std(s, c))``.
    Its owner scales the last layer to 1/100 after initialisation (:meth:`start_near_prior_`), so
    the initial policy is close to the prior.
    """

    def __init__(self, obs_dim: int, context_dim: int, latent_dim: int, hidden: Sequence[int], log_std_min: float, log_std_max: float) -> None:
        super().__init__()
        self.body = mlp(obs_dim + context_dim, hidden)
        self.head = GaussianHead(hidden[-1] if hidden else obs_dim + context_dim, latent_dim, -1e9, 1e9)
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)

    def forward(
        self, obs: torch.Tensor, context: torch.Tensor, prior_mean: torch.Tensor, prior_log_std: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        d_mean, d_log_std = self.head(self.body(torch.cat([obs, context], -1)))
        return prior_mean + d_mean, (prior_log_std + d_log_std).clamp(self.log_std_min, self.log_std_max)

    @torch.no_grad()
    def start_near_prior_(self, scale: float = 0.01) -> None:
        """Scale the last layer so the initial residual is small (the policy starts near the prior)."""
        self.head.linear.weight.mul_(scale)
        self.head.linear.bias.mul_(scale)


# ------------------------------------------------------------------------------------- ensembles
class EnsembleLinear(nn.Module):
    """``n`` independent linear layers applied as one batched matrix multiply.

    Input ``(n, B, in_features)`` (or ``(B, in_features)``, shared by all members); output
    ``(n, B, out_features)``. Each member is initialised like ``nn.Linear``.
    """

    def __init__(self, n: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.n, self.in_features, self.out_features = n, in_features, out_features
        self.weight = nn.Parameter(torch.empty(n, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(n, 1, out_features))
        bound = 1.0 / math.sqrt(in_features)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        weight, bias = (self.weight.detach(), self.bias.detach()) if detach_params else (self.weight, self.bias)
        if x.dim() == 2:
            x = x.expand(self.n, *x.shape)
        # bmm then an in-place bias add: faster on CPU than baddbmm, which first copies the broadcast bias
        return torch.bmm(x, weight).add_(bias)

    def extra_repr(self) -> str:
        return f"n={self.n}, in_features={self.in_features}, out_features={self.out_features}"


class EnsembleMLP(nn.Module):
    """``n`` MLPs with identical shapes evaluated as one module (batched matmuls), e.g. twin Q-functions.

    ``forward(x)`` maps ``(B, in_dim)`` or ``(n, B, in_dim)`` to ``(n, B, out_dim)``.
    ``forward(x, detach_params=True)`` uses the current weights without letting gradients reach them
    (the actor's view of the critics).
    """

    def __init__(self, n: int, in_dim: int, hidden_sizes: Sequence[int], out_dim: int = 1) -> None:
        super().__init__()
        sizes = [in_dim, *hidden_sizes, out_dim]
        self.layers = nn.ModuleList(EnsembleLinear(n, a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.n = n

    def forward(self, x: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            x = layer(x, detach_params)
            if i < last:
                x = x.relu_()  # in place: the matmul's backward does not need its output
        return x


class LSTMEncoder(nn.Module):
    """A 1-layer LSTM over a sequence, its last hidden state fed to a :class:`GaussianHead`.

    ``forward(seq)`` maps ``(B, T, in_dim)`` to ``(mean, log_std)`` of shape ``(B, out_dim)``.
    """

    def __init__(
        self, in_dim: int, hidden: int, out_dim: int, log_std_min: float = -10.0, log_std_max: float = 2.0
    ) -> None:
        super().__init__()
        self.lstm = nn.LSTM(in_dim, hidden, num_layers=1, batch_first=True)
        self.head = GaussianHead(hidden, out_dim, log_std_min, log_std_max)

    def forward(self, seq: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        _, (h, _) = self.lstm(seq)
        return self.head(h[-1])


@torch.no_grad()
def init_params_(module: nn.Module, generator: torch.Generator) -> nn.Module:
    """Re-initialise every parameter of ``module`` from ``generator`` (PyTorch's default schemes).

    ``nn.Linear`` / :class:`EnsembleLinear`: weight and bias ~ U(-1/sqrt(fan_in), 1/sqrt(fan_in))
    (what ``nn.Linear.reset_parameters`` amounts to); ``nn.LSTM``: every parameter ~
    U(-1/sqrt(hidden), 1/sqrt(hidden)). Networks built this way depend only on the generator's seed,
    never on the global torch RNG. Returns ``module``.
    """
    for sub in module.modules():
        if isinstance(sub, nn.Linear):
            bound = 1.0 / math.sqrt(sub.in_features)
            params = [sub.weight] + ([sub.bias] if sub.bias is not None else [])
        elif isinstance(sub, EnsembleLinear):
            bound = 1.0 / math.sqrt(sub.in_features)
            params = [sub.weight, sub.bias]
        elif isinstance(sub, nn.LSTM):
            bound = 1.0 / math.sqrt(sub.hidden_size)
            params = list(sub.parameters())
        else:
            continue
        for p in params:
            noise = torch.rand(p.shape, generator=generator, device=generator.device, dtype=p.dtype)
            p.copy_((noise * 2.0 - 1.0) * bound)
    return module

def fast_adam_kwargs(device: torch.device) -> dict[str, Any]:
    """Fused Adam where this torch supports it on ``device`` (CPU since 2.4, CUDA), else foreach."""
    major, minor = (int(x) for x in torch.__version__.split(".")[:2])
    if device.type == "cuda" or (device.type == "cpu" and (major, minor) >= (2, 4)):
        return {"fused": True}
    return {"foreach": True}


def polyak_update_(target: torch.nn.Module, source: torch.nn.Module, tau: float) -> None:
    """``target <- (1 - tau) * target + tau * source``, parameter by parameter, in place (a Polyak-averaged target network)."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)


def update_and_track(
    optimizer: torch.optim.Optimizer, stats: dict[str, torch.Tensor], critic_target: torch.nn.Module,
    critic: torch.nn.Module, tau: float, sums: dict[str, torch.Tensor],
) -> None:  # fmt: skip
    """One actor-critic gradient step on ``stats["total"]`` (popped), the target critic's Polyak update toward
    ``critic``, and the update's other statistics added to ``sums`` (detached)."""
    optimizer.zero_grad(set_to_none=True)
    stats.pop("total").backward()
    optimizer.step()
    polyak_update_(critic_target, critic, tau)
    for key, value in stats.items():
        sums[key] = sums.get(key, 0.0) + value.detach()
