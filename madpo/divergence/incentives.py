"""The other incentives' closed forms, and the sample selection of every estimate.

The per-sample KL divergence and entropy of diagonal Gaussian policies (the `kl` and `entropy`
incentives of the paper's Fig. 5), and `subsample_indices`, which picks the samples entering an estimate.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def gaussian_kl(mean_p: Tensor, log_std_p: Tensor, mean_q: Tensor, log_std_q: Tensor) -> Tensor:
    """KL(p || q) of diagonal Gaussians per sample, summed over the last (action) dim; broadcasts."""
    log_ratio = log_std_q - log_std_p
    var_ratio = torch.exp(-2.0 * log_ratio)  # var_p / var_q
    mean_term = ((mean_p - mean_q) * torch.exp(-log_std_q)).square()
    return (log_ratio + 0.5 * (var_ratio + mean_term) - 0.5).sum(-1)


def gaussian_entropy(log_std: Tensor) -> Tensor:
    """Shannon entropy of a diagonal Gaussian, summed over the last (action) dim."""
    return (log_std + 0.5 * math.log(2.0 * math.pi * math.e)).sum(-1)


def subsample_indices(n_total: int, n_samples: int, generator: torch.Generator) -> Tensor:
    """Sorted indices of min(n_samples, n_total) samples drawn without replacement from range(n_total).

    These are the batch samples that enter one divergence estimate (algo.divergence_samples of them);
    a batch smaller than that is used whole.
    """
    if n_total < 1:
        raise ValueError(f"n_total must be a positive number of samples, got {n_total}")
    if n_samples < 2:
        raise ValueError(f"n_samples must be at least 2 for a kernel estimate, got {n_samples}")
    if n_samples >= n_total:
        return torch.arange(n_total)
    return torch.randperm(n_total, generator=generator)[:n_samples].sort().values
