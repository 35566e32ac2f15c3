"""The divergence estimators of madpo/divergence/ against closed forms, the literal Eq. 11, and torch."""

from __future__ import annotations

import math

import pytest
import torch
from gaussian_closed_forms import (
    LinearGaussianPolicy,
    conditional_cs_limit,
    gaussian_cs_divergence,
    gaussian_renyi2_entropy,
    smoothed_gaussian_cs_divergence,
)

from madpo.divergence import (
    conditional_cs_divergence,
    conditional_cs_divergences,
    eq11_reference,
    gaussian_entropy,
    gaussian_gram,
    gaussian_kl,
    paths,
    series,
    squared_distances,
    state_grams,
    subsample_indices,
    with_fixed_term,
)

F64 = torch.float64


@pytest.fixture(autouse=True)
def one_thread():
    # As in training (torch_threads: 1). On a loaded 2-core machine a 2-thread softmax over a tiny
    # matrix waits ~10 ms for its second thread, which dominated these tests' runtime.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def policy(ds, da, state_mean, state_std, gain, bias, action_std) -> LinearGaussianPolicy:
    return LinearGaussianPolicy(
        state_mean=torch.full((ds,), float(state_mean), dtype=F64),
        state_cov=torch.eye(ds, dtype=F64) * state_std**2,
        gain=torch.full((da, ds), float(gain), dtype=F64),
        bias=torch.full((da,), float(bias), dtype=F64),
        action_cov=torch.eye(da, dtype=F64) * action_std**2,
    )


def random_sets(n, m, ds, da, seed, dtype=F64, shift=0.0):
    gen = torch.Generator().manual_seed(seed)
    states_p = torch.randn(n, ds, generator=gen, dtype=dtype) * 2
    states_q = torch.randn(m, ds, generator=gen, dtype=dtype) * 2 + 0.5
    actions_p = torch.randn(n, da, generator=gen, dtype=dtype)
    actions_q = torch.randn(m, da, generator=gen, dtype=dtype) * 0.7 + shift
    return states_p, actions_p, states_q, actions_q


# --- kernels ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("dims", [1, 5])
def test_gaussian_gram_is_the_kernel_of_the_squared_distance(dims):
    x, _, y, _ = random_sets(7, 4, dims, 1, seed=0)
    expected = torch.exp(-((x[:, None, :] - y[None, :, :]) ** 2).sum(-1) / (2 * 1.5**2))
    torch.testing.assert_close(gaussian_gram(x, y, 1.5), expected, rtol=1e-12, atol=0)


def test_squared_distances_stay_accurate_far_from_the_origin():
    # float32 points at 1e4 with unit spacing: the raw expansion |x|^2 + |y|^2 - 2xy would cancel to
    # noise of order 1e8 * 6e-8 = 6; centring keeps the error at float32 resolution of the distances.
    x, _, y, _ = random_sets(50, 40, 17, 1, seed=1, dtype=torch.float32)
    x, y = x + 1e4, y + 1e4
    got = squared_distances(x, y)
    expected = ((x.double()[:, None] - y.double()[None]) ** 2).sum(-1)
    torch.testing.assert_close(got.double(), expected, rtol=1e-4, atol=1e-3)
    assert (got >= 0).all()


# --- Eq. 11 ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("sigma", [0.5, 1.0, 10.0, 1e3])
@pytest.mark.parametrize("da", [1, 3])
def test_estimator_is_the_eq11_reference(sigma, da):
    # At sigma = 1e3 every kernel is ~1 and the literal form itself loses ~1e-15 to cancellation.
    sp, ap, sq, aq = random_sets(60, 45, 4, da, seed=2)
    expected = eq11_reference(sp, ap, sq, aq, sigma)
    torch.testing.assert_close(
        conditional_cs_divergence(sp, ap, sq, aq, sigma), expected, rtol=1e-9, atol=1e-14
    )


@pytest.mark.parametrize(
    ("sigma", "state_sigma", "da", "path"),
    [
        (1.0, 3.0, 2, paths.Path.LOG1P),
        (3.0, 0.7, 1, paths.Path.LOG1P),
        (30.0, 2.0, 1, paths.Path.SERIES),
        (40.0, 0.8, 1, paths.Path.SERIES),
    ],
)
def test_separate_state_width_is_the_eq11_reference_with_that_width(
    sigma, state_sigma, da, path, monkeypatch
):
    # Actions in [-1, 1], so at sigma 30 and 40 the kernel series applies; the value and the gradient in
    # pi's actions agree to 1e-9 along both paths.
    sp, ap, sq, aq = random_sets(60, 45, 4, da, seed=2, shift=0.3)
    ap, aq = torch.tanh(ap), torch.tanh(aq)
    taken, choose_path = [], paths.choose_path

    def spy(*args, **kwargs):
        choice = choose_path(*args, **kwargs)
        taken.append(choice.path)
        return choice

    monkeypatch.setattr(paths, "choose_path", spy)
    actions = ap.clone().requires_grad_(True)
    value = conditional_cs_divergence(sp, actions, sq, aq, sigma=sigma, state_sigma=state_sigma)
    (grad,) = torch.autograd.grad(value, actions)
    assert path in taken and (paths.Path.SERIES in taken) == (path is paths.Path.SERIES)
    reference_actions = ap.clone().requires_grad_(True)
    expected = eq11_reference(sp, reference_actions, sq, aq, sigma, state_sigma=state_sigma)
    (expected_grad,) = torch.autograd.grad(expected, reference_actions)
    torch.testing.assert_close(value, expected.detach(), rtol=1e-9, atol=0)
    torch.testing.assert_close(grad, expected_grad, rtol=1e-9, atol=1e-9 * expected_grad.abs().max().item())
    # the state width matters: with one width for both kernels the estimate is another one
    assert abs(conditional_cs_divergence(sp, ap, sq, aq, sigma).item() - value.item()) > 1e-3 * value.item()


def test_estimator_is_the_literal_eq11_when_the_kernels_are_tiny():
    # Actions ~20 sigma apart: the cross terms' kernel means are ~1e-5 and ~1e-6, below the log1p
    # form's range, so they take the float64 log-space path.
    sp, ap, sq, aq = random_sets(60, 45, 4, 2, seed=2, shift=3.0)
    sp, sq = sp * 0.05, sq * 0.05
    expected = eq11_reference(sp, ap, sq, aq, 0.2)
    assert expected > 15
    torch.testing.assert_close(conditional_cs_divergence(sp, ap, sq, aq, 0.2), expected, rtol=1e-9, atol=0)
    single = conditional_cs_divergence(sp.float(), ap.float(), sq.float(), aq.float(), 0.2)
    torch.testing.assert_close(single.double(), expected, rtol=1e-5, atol=0)


def test_underflowing_kernels_with_weights_rounded_above_one_give_the_log_space_estimate():
    """Seen on Ant-4x2 at sigma 0.3 (the sigma map, seed 2, iteration 65): the current policy's actions
    at one corner of the box, the preceding agent's at the opposite one, so every cross kernel is
    exp(-44) and expm1 gives -1; the float32 weights summed to 1 + 1.2e-7, M - 1 to -1.0000001, and
    log1p returned nan instead of sending the term to the float64 log-space path."""
    n = 16
    states = torch.randn(n, 3, generator=torch.Generator().manual_seed(0))
    grams = state_grams(states, states, 0.3)
    nudge = 1.0 + 2.4e-7  # what float32 rounding of the normalised weights left over
    grams = grams._replace(weight_pq=grams.weight_pq * nudge, weight_qp=grams.weight_qp * nudge)
    assert float((-grams.weight_pq).sum()) < -1.0
    current = torch.ones(n, 2, requires_grad=True)
    fixed = -torch.ones(n, 2)
    grams = with_fixed_term(grams, fixed)
    (value,) = conditional_cs_divergences(states, current, [(states, fixed, grams)], 0.3)
    # float64 log space: log M_pq = log M_qp = log(sum w) - 8 / (2 * 0.3^2); the own terms are 0
    log_cross = math.log(float(grams.weight_pq.double().sum())) - 8.0 / 0.18
    assert torch.isfinite(value)
    assert value.item() == pytest.approx(-2 * log_cross, rel=1e-5)
    value.backward()
    assert torch.isfinite(current.grad).all()


def test_estimator_stays_finite_where_the_literal_form_underflows():
    # sigma 0.02 against states ~2 apart: every cross state kernel underflows even in float64, and the
    # literal form divides 0 by 0. The softmax-normalised state weights never do.
    sp, ap, sq, aq = random_sets(60, 45, 4, 1, seed=2)
    assert torch.isnan(eq11_reference(sp, ap, sq, aq, 0.02))
    estimate = conditional_cs_divergence(sp, ap, sq, aq, 0.02)
    assert torch.isfinite(estimate) and estimate > 0


@pytest.mark.parametrize("sigma", [1.0, 10.0, 1e3])
def test_float32_keeps_its_relative_precision_at_large_sigma(sigma):
    # At sigma = 1e3 the divergence is ~1e-7 while each log term of the naive form is ~log(n); the
    # log1p/expm1 form must still give it to a few float32 digits.
    sp, ap, sq, aq = random_sets(300, 200, 17, 1, seed=3, shift=0.3)
    exact = conditional_cs_divergence(sp, ap, sq, aq, sigma)
    single = conditional_cs_divergence(sp.float(), ap.float(), sq.float(), aq.float(), sigma)
    assert exact > 0
    torch.testing.assert_close(single.double(), exact, rtol=1e-4, atol=0)


CLOSED_FORM_CASES = {
    # name: (pi, pi-bar, sigma); states are the same distribution unless stated
    "state-independent, 2-d actions": (policy(2, 2, 0, 1, 0, 0, 0.5), policy(2, 2, 0, 1, 0, 0.5, 0.3), 1.0),
    "state-dependent means, 1-d actions": (
        policy(2, 1, 0, 1, 0.5, 0, 0.3),
        policy(2, 1, 0, 1, -0.5, 0, 0.3),
        1.0,
    ),
    "state-dependent, 3-d actions": (policy(2, 3, 0, 1, 0.4, 0, 0.6), policy(2, 3, 0, 1, 0.0, 0.6, 0.5), 1.5),
    "different state distributions": (
        policy(4, 1, 0, 2, 0.5, 0, 0.5),
        policy(4, 1, 0.5, 2, -0.5, 0.5, 0.5),
        3.0,
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CLOSED_FORM_CASES))
def test_estimator_agrees_with_the_closed_form_of_the_smoothed_densities(case):
    # Tolerance: in these settings one estimate at n = 2000 has a standard deviation of at most 0.03
    # and a self-term (O(1/n)) bias below 0.015 (measured over 20 seeds when this test was written), so
    # the mean of two estimates is within 0.015 + 4 * 0.03 / sqrt(2) < 0.1 of the limit. The bias grows
    # quickly when few samples share a state kernel (small sigma against the state spread, many state
    # dims); those settings are kept out of this test and measured by benchmarks/bench_divergence.py.
    pi, pibar, sigma = CLOSED_FORM_CASES[case]
    limit = conditional_cs_limit(pi, pibar, sigma)
    gen = torch.Generator().manual_seed(4)
    estimates = []
    for _ in range(2):
        sp, ap = pi.sample(2000, gen)
        sq, aq = pibar.sample(2000, gen)
        estimates.append(
            conditional_cs_divergence(sp.float(), ap.float(), sq.float(), aq.float(), sigma).item()
        )
    estimate = sum(estimates) / len(estimates)
    assert abs(estimate - limit) < 0.1, f"estimate {estimate:.4f}, closed form {limit:.4f}"
    # The tolerance is tight enough to tell sigma^2 / 2 smoothing (right) from sigma^2 (a natural mistake).
    assert abs(estimate - conditional_cs_limit(pi, pibar, sigma * math.sqrt(2))) > 0.1


def test_closed_form_for_state_independent_policies_is_the_smoothed_gaussian_cs():
    # With zero gains the state side of the limit cancels, even for different state distributions.
    pi = policy(3, 2, 0.0, 1.0, 0.0, 0.2, 0.5)
    pibar = LinearGaussianPolicy(
        torch.tensor([1.0, -1.0, 0.5], dtype=F64),
        torch.diag(torch.tensor([2.0, 0.5, 1.0], dtype=F64)),
        torch.zeros(2, 3, dtype=F64),
        torch.tensor([0.6, -0.1], dtype=F64),
        torch.tensor([[0.5, 0.1], [0.1, 0.3]], dtype=F64),
    )
    # Eq. 11 estimates the second line of Eq. 7, which is twice the D_CS of its first line.
    for sigma in (0.3, 1.0, 5.0):
        expected = smoothed_gaussian_cs_divergence(
            pi.bias, pi.action_cov, pibar.bias, pibar.action_cov, sigma
        )
        assert conditional_cs_limit(pi, pibar, sigma) == pytest.approx(2 * expected, rel=1e-9)


def test_gaussian_cs_closed_form_matches_numerical_integration():
    grid = torch.linspace(-20, 20, 200001, dtype=F64)
    for (mp, sp), (mq, sq) in [((0.0, 1.0), (0.5, 1.5)), ((-1.0, 0.3), (2.0, 0.8)), ((0.0, 2.0), (0.0, 2.0))]:
        p = torch.distributions.Normal(torch.tensor(mp, dtype=F64), sp).log_prob(grid).exp()
        q = torch.distributions.Normal(torch.tensor(mq, dtype=F64), sq).log_prob(grid).exp()
        integral = lambda f: torch.trapezoid(f, grid)  # noqa: E731
        numeric = -torch.log(integral(p * q) ** 2 / (integral(p * p) * integral(q * q))) / 2
        closed = gaussian_cs_divergence(
            torch.tensor([mp], dtype=F64),
            torch.tensor([[sp**2]], dtype=F64),
            torch.tensor([mq], dtype=F64),
            torch.tensor([[sq**2]], dtype=F64),
        )
        assert closed == pytest.approx(float(numeric), abs=1e-9)


# --- properties ------------------------------------------------------------------------------------


def test_identical_sample_sets_give_zero():
    # Exactly 0 where the kernels are built. With the kernel series (sigma = 1e3) pi-bar's cross weights
    # are contracted in another order than pi's own, so float32 leaves ~1e-14 of terms of size ~1e-6;
    # two different sample sets give ~1e-9 there (test_kernel_series_is_the_exact_estimate).
    sp, ap, _, _ = random_sets(80, 80, 17, 1, seed=5, dtype=torch.float32)
    for sigma in (0.05, 1.0):
        assert conditional_cs_divergence(sp, ap, sp, ap, sigma).item() == 0.0
        assert conditional_cs_divergence(sp, ap, sp.clone(), ap.clone(), sigma).item() == 0.0
    assert series.applies(0.5 / 1e3**2, ap)
    assert abs(conditional_cs_divergence(sp, ap, sp, ap, 1e3).item()) < 1e-12
    assert abs(conditional_cs_divergence(sp, ap, sp.clone(), ap.clone(), 1e3).item()) < 1e-12


def test_same_policy_gives_zero_up_to_sampling_noise():
    # Two independent sample sets of one policy: the limit is 0; at n = 2000 the estimate has a
    # positive self-term bias of ~0.015 and a standard deviation of ~0.008 (measured, 20 seeds).
    pi = policy(3, 1, 0, 1, 0.5, 0, 0.5)
    gen = torch.Generator().manual_seed(6)
    sp, ap = pi.sample(2000, gen)
    sq, aq = pi.sample(2000, gen)
    assert conditional_cs_limit(pi, pi, 1.0) == pytest.approx(0.0, abs=1e-10)
    estimate = conditional_cs_divergence(sp.float(), ap.float(), sq.float(), aq.float(), 1.0).item()
    assert -0.02 < estimate < 0.05


@pytest.mark.parametrize("sigma", [0.1, 1.0, 1e3])
def test_estimate_is_symmetric_in_p_and_q(sigma):
    sp, ap, sq, aq = random_sets(70, 50, 3, 2, seed=7, shift=0.4)
    forward = conditional_cs_divergence(sp, ap, sq, aq, sigma)
    backward = conditional_cs_divergence(sq, aq, sp, ap, sigma)
    torch.testing.assert_close(forward, backward, rtol=1e-10, atol=1e-18)


def test_estimate_is_non_negative_with_shared_states_and_in_the_unconditional_limit():
    # MADPO's inter-agent term compares two policies at the same states; at sigma much larger than the
    # states' spread the weights are uniform and the estimate is the kernel (unconditional) CS
    # divergence, non-negative by the Cauchy-Schwarz inequality in the kernel's feature space. (With
    # different state sets a finite-sample estimate can dip slightly below 0; see the report.)
    gen = torch.Generator().manual_seed(8)
    for trial in range(100):
        n = int(torch.randint(2, 40, (1,), generator=gen))
        states = torch.randn(n, 3, generator=gen, dtype=F64) * float(torch.rand(1, generator=gen) * 3)
        ap = torch.randn(n, 2, generator=gen, dtype=F64)
        aq = torch.randn(n, 2, generator=gen, dtype=F64) * 0.5 + 0.3
        sigma = float(torch.rand(1, generator=gen) * 3 + 0.1)
        assert conditional_cs_divergence(states, ap, states, aq, sigma) >= 0, f"trial {trial}"
        other_states = torch.randn(n + 3, 3, generator=gen, dtype=F64)
        aq_other = torch.randn(n + 3, 2, generator=gen, dtype=F64)
        assert conditional_cs_divergence(states * 1e-3, ap, other_states * 1e-3, aq_other, 50.0) >= 0


# --- Proposition 1 ---------------------------------------------------------------------------------


def test_cs_divergence_is_cross_entropy_minus_half_the_renyi_entropies():
    # Appendix A.1, Eq. 14: D_CS = -log int p q - H2(p) / 2 - H2(q) / 2.
    mp, cp = torch.tensor([0.0, 1.0]), torch.tensor([[1.0, 0.2], [0.2, 0.5]])
    mq, cq = torch.tensor([0.5, -0.5]), torch.tensor([[0.7, 0.0], [0.0, 1.5]])
    cross = -torch.distributions.MultivariateNormal(mq.double(), cp.double() + cq.double()).log_prob(
        mp.double()
    )
    expected = float(cross) - gaussian_renyi2_entropy(cp) / 2 - gaussian_renyi2_entropy(cq) / 2
    assert gaussian_cs_divergence(mp, cp, mq, cq) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    "mean_p, std_p, mean_q, std_q",
    [(0.0, 1.0, 0.5, 1.5), (0.0, 0.5, 0.3, 0.5), ([0.0, 0.0], [1.0, 2.0], [1.0, -0.5], [1.5, 1.0])],
)
def test_proposition1_holds_on_examples(mean_p, std_p, mean_q, std_q):
    mp, mq = torch.tensor(mean_p, dtype=F64).reshape(-1), torch.tensor(mean_q, dtype=F64).reshape(-1)
    cp = torch.diag(torch.tensor(std_p, dtype=F64).reshape(-1) ** 2)
    cq = torch.diag(torch.tensor(std_q, dtype=F64).reshape(-1) ** 2)
    bound = 0.5 * gaussian_renyi2_entropy(cp) + 0.5 * gaussian_renyi2_entropy(cq)
    assert bound >= gaussian_cs_divergence(mp, cp, mq, cq)


def test_proposition1_fails_for_narrow_or_distant_policies():
    # Proposition 1 is not scale invariant (D_CS is; a differential entropy is not), so it cannot hold
    # in general: identical narrow policies have D_CS = 0 but negative H2, and distant ones have
    # D_CS growing with the squared distance while H2 stays put. Recorded here so nobody relies on it.
    narrow = torch.tensor([[0.1**2]], dtype=F64)
    zero = torch.zeros(1, dtype=F64)
    assert gaussian_renyi2_entropy(narrow) < 0 == gaussian_cs_divergence(zero, narrow, zero, narrow)
    unit = torch.eye(1, dtype=F64)
    far = torch.tensor([10.0], dtype=F64)
    assert gaussian_cs_divergence(zero, unit, far, unit) == pytest.approx(25.0)
    assert 0.5 * gaussian_renyi2_entropy(unit) * 2 < 25.0


# --- gradients and precomputation ------------------------------------------------------------------


@pytest.mark.parametrize("sigma", [0.05, 1.0, 30.0])
def test_gradcheck_through_both_action_sets(sigma):
    # sigma 0.05 puts the cross terms on the float64 log-space path, 30 has every kernel near 1.
    sp, ap, sq, aq = random_sets(6, 5, 2, 2, seed=9, shift=0.3)
    ap.requires_grad_(True)
    aq.requires_grad_(True)
    grams = state_grams(sp, sq, sigma)
    assert torch.autograd.gradcheck(
        lambda a, b: conditional_cs_divergence(sp, a, sq, b, sigma, state_grams=grams),
        (ap, aq),
        eps=1e-6,
        atol=1e-7,
    )


def test_precomputed_state_grams_give_the_same_value_and_gradient():
    sp, ap, sq, aq = random_sets(90, 70, 17, 1, seed=10, dtype=torch.float32, shift=0.2)
    results = []
    shared = state_grams(sp, sq, 10.0)
    for grams in (None, shared, state_grams(sp, sq, 10.0, actions_q=aq), with_fixed_term(shared, aq)):
        actions = ap.clone().requires_grad_(True)
        value = conditional_cs_divergence(sp, actions, sq, aq, 10.0, state_grams=grams)
        value.backward()
        results.append((value.detach(), actions.grad))
    for value, grad in results[1:]:
        torch.testing.assert_close(value, results[0][0], rtol=1e-6, atol=0)
        torch.testing.assert_close(grad, results[0][1], rtol=1e-5, atol=1e-12)
    assert results[0][1].abs().sum() > 0


def _mutual_divergence(sigma, dtype=F64):
    """MADPO's two terms for one agent at sigma: against a preceding agent at the same states (fixed
    term cached by state_grams) and against a previous iteration's samples (cached by with_fixed_term);
    actions fill [-1, 1], so at sigma = 15 the exponents reach the series' limit. Values and gradient."""
    gen = torch.Generator().manual_seed(12)
    states, previous_states = torch.randn(90, 17, generator=gen), torch.randn(70, 17, generator=gen) + 0.3
    states, previous_states = states.to(dtype), previous_states.to(dtype)
    current = (torch.rand(90, 1, generator=gen) * 2 - 1).to(dtype).requires_grad_(True)
    preceding = (torch.rand(90, 1, generator=gen) * 2 - 1).to(dtype)
    previous = (torch.rand(70, 1, generator=gen) * 1.8 - 0.8).to(dtype)
    inter = state_grams(states, states, sigma, actions_q=preceding)
    intra = with_fixed_term(state_grams(states, previous_states, sigma), previous)
    values = conditional_cs_divergences(
        states, current, [(states, preceding, inter), (previous_states, previous, intra)], sigma
    )
    (grad,) = torch.autograd.grad(0.3 * values[0] + 0.7 * values[1], current)
    return torch.stack(values).detach(), grad, (states, current, preceding, previous_states, previous)


@pytest.mark.parametrize("sigma", [15.0, 30.0, 1e3])
def test_kernel_series_is_the_exact_estimate(sigma, monkeypatch):
    values, grad, (states, current, preceding, previous_states, previous) = _mutual_divergence(sigma)
    assert series.applies(0.5 / sigma**2, current, preceding, previous)
    if sigma < 100:  # where the literal form keeps its own float64 digits
        expected = [
            eq11_reference(states, current, states, preceding, sigma),
            eq11_reference(states, current, previous_states, previous, sigma),
        ]
        torch.testing.assert_close(values, torch.stack(expected).detach(), rtol=1e-8, atol=0)
    monkeypatch.setattr(series, "MAX_EXPONENT", 0.0)  # every kernel built, as below sigma 15
    exact_values, exact_grad, _ = _mutual_divergence(sigma)
    torch.testing.assert_close(values, exact_values, rtol=1e-8, atol=0)
    torch.testing.assert_close(grad, exact_grad, rtol=1e-8, atol=0)
    assert values.min() > 0 and grad.abs().max() > 0


def test_kernel_series_keeps_float32_precision():
    values, grad, _ = _mutual_divergence(30.0, torch.float32)
    exact_values, exact_grad, _ = _mutual_divergence(30.0)
    torch.testing.assert_close(values.double(), exact_values, rtol=1e-3, atol=0)
    tolerance = 1e-3 * exact_grad.abs().max().item()
    torch.testing.assert_close(grad.double(), exact_grad, rtol=1e-3, atol=tolerance)


def test_kernel_series_applies_only_where_it_is_accurate():
    box = torch.tensor([[-1.0], [1.0], [0.2]])
    assert series.applies(0.5 / 15.0**2, box)  # |a - b|^2 / 2 sigma^2 <= 4 / 450
    assert not series.applies(0.5 / 14.0**2, box)  # 4 / 392 > 1e-2
    assert not series.applies(0.5 / 15.0**2, box, box * 1.2)  # the pairs across both sets
    assert not series.applies(0.5 / 1e3**2, torch.zeros(3, 2))  # one-dimensional actions only
    assert not series.applies(0.5 / 1e3**2, torch.tensor([[0.0], [math.nan]]))


def test_shared_states_can_be_passed_once():
    sp, ap, _, aq = random_sets(40, 40, 5, 1, seed=11)
    shared = state_grams(sp, sp, 2.0)
    separate = state_grams(sp, sp.clone(), 2.0)
    torch.testing.assert_close(
        conditional_cs_divergence(sp, ap, sp, aq, 2.0, state_grams=shared),
        conditional_cs_divergence(sp, ap, sp, aq, 2.0, state_grams=separate),
        rtol=1e-12,
        atol=0,
    )


# --- KL and entropy --------------------------------------------------------------------------------


def test_gaussian_kl_matches_torch_distributions():
    gen = torch.Generator().manual_seed(12)
    mean_p, mean_q = torch.randn(100, 3, generator=gen), torch.randn(100, 3, generator=gen)
    log_std_p = torch.randn(100, 3, generator=gen) * 0.5
    log_std_q = torch.randn(3, generator=gen) * 0.5  # a state-independent log-std broadcasts
    p = torch.distributions.Independent(torch.distributions.Normal(mean_p, log_std_p.exp()), 1)
    q = torch.distributions.Independent(torch.distributions.Normal(mean_q, log_std_q.exp()), 1)
    expected = torch.distributions.kl_divergence(p, q)
    torch.testing.assert_close(
        gaussian_kl(mean_p, log_std_p, mean_q, log_std_q), expected, rtol=1e-5, atol=1e-6
    )
    assert gaussian_kl(mean_p, log_std_p, mean_p, log_std_p).abs().max() < 1e-6


def test_gaussian_entropy_matches_torch_distributions():
    log_std = torch.tensor([[-1.0, 0.0, 0.7], [0.2, -0.3, -2.0]])
    expected = torch.distributions.Normal(torch.zeros(2, 3), log_std.exp()).entropy().sum(-1)
    torch.testing.assert_close(gaussian_entropy(log_std), expected)


# --- subsampling and bad input ---------------------------------------------------------------------


def test_subsample_indices_are_distinct_sorted_and_seeded():
    first = subsample_indices(4000, 1000, torch.Generator().manual_seed(13))
    again = subsample_indices(4000, 1000, torch.Generator().manual_seed(13))
    other = subsample_indices(4000, 1000, torch.Generator().manual_seed(14))
    assert first.shape == (1000,) and torch.equal(first, again) and not torch.equal(first, other)
    assert first.unique().numel() == 1000 and torch.equal(first, first.sort().values)
    assert first.min() >= 0 and first.max() < 4000
    assert torch.equal(subsample_indices(300, 1000, torch.Generator()), torch.arange(300))


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda s, a: conditional_cs_divergence(s, a, s, a, 0.0), "sigma must be a positive"),
        (lambda s, a: conditional_cs_divergence(s, a, s, a, float("nan")), "sigma must be a positive"),
        (lambda s, a: conditional_cs_divergence(s, a[:5], s, a, 1.0), "actions_p has 5 samples"),
        (lambda s, a: conditional_cs_divergence(s, a, s[:, :2], a, 1.0), "states_p has 3 dims"),
        (
            lambda s, a: conditional_cs_divergence(s, a[:, 0], s, a, 1.0),
            "actions_p must be a [samples, dims]",
        ),
        (
            lambda s, a: conditional_cs_divergence(s, a, s, a, 1.0, state_grams=state_grams(s, s, 2.0)),
            "sigma=2.0",
        ),
        (
            lambda s, a: conditional_cs_divergence(s, a, s, a, 1.0, state_grams=state_grams(s[:4], s, 1.0)),
            "4 x 10",
        ),
        (
            lambda s, a: conditional_cs_divergence(
                s, a, s, -a, 1.0, state_grams=state_grams(s, s, 1.0, actions_q=a)
            ),
            "differs",
        ),
        (lambda s, a: with_fixed_term(state_grams(s, s, 1.0), a.requires_grad_(True)), "requires grad"),
        (lambda s, a: with_fixed_term(state_grams(s, s, 1.0), a[:3]), "actions_q has 3 samples"),
        (lambda s, a: subsample_indices(10, 1, torch.Generator()), "at least 2"),
    ],
)
def test_bad_input_gets_a_one_line_error(call, message):
    states = torch.randn(10, 3)
    actions = torch.randn(10, 1)
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")) as info:
        call(states, actions)
    assert "\n" not in str(info.value)
