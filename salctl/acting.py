"""Acting with a tanh-Gaussian policy, written once: the learner, the evaluation, the decoupled
collector's workers and the inference probes all turn an actor's ``(mean, log_std)`` into an
action here. Imports torch only.

The action of standard-normal noise ``eps`` is ``tanh(mean + exp(log_std) * eps)``; the
deterministic action is ``tanh(mean)``.
"""

from __future__ import annotations

import math

import torch
from torch.nn import functional as F

__all__ = ["action", "squash", "tanh_gaussian_log_prob"]

LOG_2PI = math.log(2.0 * math.pi)
LOG_2 = math.log(2.0)


def tanh_gaussian_log_prob(
    eps: torch.Tensor, log_std: torch.Tensor, pre_tanh: torch.Tensor
) -> torch.Tensor:
    """Log-density of ``a = tanh(mean + std * eps)`` summed over the last axis.

    ``log N(u; mean, std) - sum log(1 - tanh(u)^2)``, with the Jacobian term written as
    ``2 * (log 2 - u - softplus(-2u))`` for numerical stability (SAC paper, appendix C).
    """
    gauss = -0.5 * eps.pow(2) - log_std - 0.5 * LOG_2PI
    jac = 2.0 * (LOG_2 - pre_tanh - F.softplus(-2.0 * pre_tanh))
    return (gauss - jac).sum(-1)


def squash(mean: torch.Tensor, log_std: torch.Tensor, eps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The tanh-Gaussian action of standard-normal noise ``eps`` and its log-density:
    ``(action, log_prob)``."""
    u = mean + log_std.exp() * eps
    return torch.tanh(u), tanh_gaussian_log_prob(eps, log_std, u)


def action(mean: torch.Tensor, log_std: torch.Tensor, eps: torch.Tensor | None = None) -> torch.Tensor:
    """``tanh(mean)`` where ``eps`` is None (deterministic), else the tanh-Gaussian action of
    noise ``eps`` (`squash`'s action)."""
    if eps is None:
        return torch.tanh(mean)
    return torch.tanh(mean + log_std.exp() * eps)
