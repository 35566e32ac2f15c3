"""Divergence estimators of MADPO and the alternative incentives of the paper's Fig. 5.

Reading order:
- eq11.py: the conditional Cauchy-Schwarz divergence and its estimate as the paper writes it (Eq. 11),
  with its scale, and `eq11_reference`, the term-by-term transcription everything else is tested against;
- state.py: the state side, computed once per iteration (`StateGrams`, `state_grams`, `with_fixed_term`),
  which turns every term into a weighted mean of the action kernel;
- estimator.py: `conditional_cs_divergence(s)`, the estimate training runs;
- paths.py: its compute paths (log1p of weighted kernel means, float64 log space, the kernel series of
  series.py) and `choose_path`, the one function that decides which a call takes and why;
- incentives.py: the KL and entropy of diagonal Gaussians (the other incentives) and `subsample_indices`.
"""

from madpo.divergence.eq11 import eq11_reference, gaussian_gram, squared_distances
from madpo.divergence.estimator import conditional_cs_divergence, conditional_cs_divergences
from madpo.divergence.incentives import gaussian_entropy, gaussian_kl, subsample_indices
from madpo.divergence.state import StateGrams, state_grams, with_fixed_term

__all__ = [
    "StateGrams",
    "conditional_cs_divergence",
    "conditional_cs_divergences",
    "eq11_reference",
    "gaussian_entropy",
    "gaussian_gram",
    "gaussian_kl",
    "squared_distances",
    "state_grams",
    "subsample_indices",
    "with_fixed_term",
]
