"""The conditional CS divergence that training runs: Eq. 11 (madpo/divergence/eq11.py), computed fast.

`conditional_cs_divergence(s)` check their inputs, take the state side from `StateGrams`
(madpo/divergence/state.py; computed here when none is passed), cache or compute each fixed policy's own
term, and hand pi's actions to one autograd node (madpo/divergence/paths.py), which picks the compute
path.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from madpo.divergence import paths
from madpo.divergence import state as _state
from madpo.divergence._checks import check_grams, check_points, check_sigma
from madpo.divergence.state import StateGrams, with_fixed_term


def conditional_cs_divergence(
    states_p: Tensor,
    actions_p: Tensor,
    states_q: Tensor,
    actions_q: Tensor,
    sigma: float,
    *,
    state_grams: StateGrams | None = None,
    state_sigma: float | None = None,
) -> Tensor:
    """The Eq. 11 estimate of D_CS(pi(a|s) || pi-bar(a|s)) as a 0-dim tensor.

    p = the current policy pi: states_p [n, ds] and actions_p [n, da], differentiable in actions_p
    (reparameterised samples of pi at stored states); q = the fixed policy pi-bar: states_q [m, ds],
    actions_q [m, da]. `state_grams` = `state_grams(states_p, states_q, state_sigma)`, computed once per
    iteration and passed on every gradient step; without it the state side is computed here.
    `sigma` is the action kernels' width; `state_sigma` the state kernels' (default: sigma, as Eq. 11
    has one width for both). The estimate is symmetric in p and q and 0 for identical sample sets
    (exactly, or to float rounding of its terms where the kernel series applies).
    """
    sides = [(states_q, actions_q, state_grams)]
    return conditional_cs_divergences(states_p, actions_p, sides, sigma, state_sigma=state_sigma)[0]


def conditional_cs_divergences(
    states_p: Tensor,
    actions_p: Tensor,
    fixed_sides: Sequence[tuple[Tensor, Tensor, StateGrams | None]],
    sigma: float,
    *,
    state_sigma: float | None = None,
) -> tuple[Tensor, ...]:
    """`conditional_cs_divergence` of pi against several fixed policies at once, one value per fixed side.

    fixed_sides: (states_q, actions_q, state_grams) per fixed policy, as that function takes them. The
    estimates share pi's own kernel term and come from one autograd node, which is cheaper than one call
    per side (MADPO estimates the inter- and the intra-agent term of an agent with the same samples of
    pi). Every state_grams passed must be for these states_p (their weight_pp equal).
    """
    check_sigma(sigma)
    state_sigma = sigma if state_sigma is None else state_sigma
    check_sigma(state_sigma)
    check_points("states_p", states_p)
    check_points("actions_p", actions_p, rows=states_p.shape[0])
    if not fixed_sides:
        raise ValueError("fixed_sides is empty: give at least one (states_q, actions_q, state_grams)")
    prepared = [
        _fixed_side(states_p, actions_p, sq, aq, sigma, state_sigma, grams) for sq, aq, grams in fixed_sides
    ]
    weight_pp = prepared[0][0].weight_pp
    for k, (grams, _) in enumerate(prepared[1:], 1):
        if not (grams.weight_pp is weight_pp or torch.equal(grams.weight_pp, weight_pp)):
            raise ValueError(f"fixed side {k}'s state_grams are for other states_p than fixed side 0's")
    values = paths.CurrentSideTerms.apply(
        actions_p,
        0.5 / sigma**2,
        tuple(grams for grams, _ in prepared),
        tuple(None if grams.log_fixed_term is None else grams.log_fixed_term.item() for grams, _ in prepared),
        *(aq for _, aq, _ in fixed_sides),
    )
    values = (values,) if isinstance(values, Tensor) else values
    return tuple(v if log_qq is None else v + log_qq for v, (_, log_qq) in zip(values, prepared, strict=True))


def _fixed_side(
    states_p: Tensor,
    actions_p: Tensor,
    states_q: Tensor,
    actions_q: Tensor,
    sigma: float,
    state_sigma: float,
    grams: StateGrams | None,
) -> tuple[StateGrams, Tensor | None]:
    """Checks one pairing; returns its grams, with pi-bar's own term cached unless actions_q has a gradient.

    The second item is then log M_qq as a differentiable tensor (None when it was cached).
    """
    check_points("states_q", states_q)
    check_points("actions_q", actions_q, rows=states_q.shape[0])
    if actions_p.shape[1] != actions_q.shape[1]:
        raise ValueError(f"actions_p has {actions_p.shape[1]} dims but actions_q has {actions_q.shape[1]}")
    grams = grams if grams is not None else _state.state_grams(states_p, states_q, state_sigma)
    check_grams(grams, state_sigma, states_p.shape[0], states_q.shape[0])
    if grams.log_fixed_term is None:
        if actions_q.requires_grad:
            log_qq, _ = paths.fixed_term(grams, actions_q, 0.5 / sigma**2)
            return grams, log_qq
        return with_fixed_term(grams, actions_q, sigma), None
    if not (grams.fixed_actions is actions_q or torch.equal(grams.fixed_actions, actions_q)):
        raise ValueError("actions_q differs from the actions_q that state_grams cached the fixed term for")
    if grams.fixed_action_sigma != sigma:
        raise ValueError(
            f"the fixed term was cached for action sigma={grams.fixed_action_sigma}, not sigma={sigma}"
        )
    return grams, None
