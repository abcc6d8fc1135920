"""Sample sizes, intervals and the SPRT of vformation.smc.stats against known values."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vformation.smc.stats import (
    SPRT,
    additive_sample_size,
    clopper_pearson,
    hoeffding_half_width,
    indifference_region,
    okamoto_sample_size,
    rate_percent,
    sprt_decide,
    wilson_interval,
)

scipy_stats = pytest.importorskip("scipy.stats")


# ----------------------------------------------------------------------- sample sizes
@pytest.mark.parametrize(
    ("eps", "delta", "expected"),
    [
        (0.1, 0.01, 2120),  # the paper's setting: 2119.3 -> 2120 (the paper ran 2,000)
        (0.05, 0.05, 5903),
        (0.01, 0.01, 211933),
        (0.05, 0.01, 8478),
    ],
)
def test_additive_sample_size_known_values(eps, delta, expected):
    assert additive_sample_size(eps, delta) == expected
    assert additive_sample_size(eps, delta) == math.ceil(4 * math.log(2 / delta) / eps**2)


@pytest.mark.parametrize(
    ("eps", "delta", "expected"),
    [
        (0.05, 0.05, 738),  # UPPAAL's documented example (eps = alpha = 0.05)
        (0.01, 0.01, 26492),
        (0.05, 0.01, 1060),
        (0.1, 0.01, 265),
    ],
)
def test_okamoto_sample_size_known_values(eps, delta, expected):
    n = okamoto_sample_size(eps, delta)
    assert n == expected
    # The smallest N whose Hoeffding half-width is at most eps.
    assert hoeffding_half_width(n, delta) <= eps < hoeffding_half_width(n - 1, delta)


def test_additive_is_eight_times_okamoto_before_rounding():
    for eps, delta in [(0.1, 0.01), (0.05, 0.05), (0.02, 0.001)]:
        assert additive_sample_size(eps, delta) == pytest.approx(
            8 * math.log(2 / delta) / (2 * eps**2), abs=1
        )


def test_hoeffding_half_width_value():
    assert hoeffding_half_width(2000, 0.01) == pytest.approx(math.sqrt(math.log(200) / 4000))


# -------------------------------------------------------------------------- intervals
_GRID = [
    (n, k)
    for n in (1, 2, 3, 7, 20, 100, 1000, 2000, 10_000)
    for k in sorted({0, 1, 2, n // 3, n // 2, n - 2, n - 1, n})
    if 0 <= k <= n
]


@pytest.mark.parametrize("alpha", [0.05, 0.01, 0.2])
def test_clopper_pearson_matches_scipy_beta_ppf(alpha):
    for n, k in _GRID:
        lo, hi = clopper_pearson(k, n, alpha)
        ref_lo = 0.0 if k == 0 else scipy_stats.beta.ppf(alpha / 2, k, n - k + 1)
        ref_hi = 1.0 if k == n else scipy_stats.beta.ppf(1 - alpha / 2, k + 1, n - k)
        assert abs(lo - ref_lo) < 1e-10, (n, k, lo, ref_lo)
        assert abs(hi - ref_hi) < 1e-10, (n, k, hi, ref_hi)


def test_clopper_pearson_edges_and_closed_forms():
    for n in (1, 5, 2000):
        lo, hi = clopper_pearson(0, n)
        assert lo == 0.0
        assert hi == pytest.approx(1 - 0.025 ** (1 / n), abs=1e-12)
        lo, hi = clopper_pearson(n, n)
        assert hi == 1.0
        assert lo == pytest.approx(0.025 ** (1 / n), abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 3000).flatmap(lambda n: st.tuples(st.just(n), st.integers(0, n))))
def test_intervals_contain_the_estimate(nk):
    n, k = nk
    for lo, hi in (clopper_pearson(k, n), wilson_interval(k, n)):
        assert 0.0 <= lo <= k / n <= hi <= 1.0
    # Clopper-Pearson at level 1 - alpha shrinks as alpha grows.
    lo90, hi90 = clopper_pearson(k, n, alpha=0.1)
    lo95, hi95 = clopper_pearson(k, n, alpha=0.05)
    assert lo95 <= lo90 and hi90 <= hi95


def test_wilson_interval_matches_formula():
    z = scipy_stats.norm.ppf(0.975)
    for k, n in [(0, 10), (5, 10), (1998, 2000), (37, 100)]:
        p = k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        lo, hi = wilson_interval(k, n)
        assert lo == pytest.approx(max(0.0, centre - half), abs=1e-9)
        assert hi == pytest.approx(min(1.0, centre + half), abs=1e-9)


# ------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: additive_sample_size(0.0, 0.01), "eps"),
        (lambda: additive_sample_size(0.1, 1.0), "delta"),
        (lambda: okamoto_sample_size(float("nan"), 0.01), "eps"),
        (lambda: okamoto_sample_size(0.1, -0.5), "delta"),
        (lambda: hoeffding_half_width(0, 0.01), "n"),
        (lambda: hoeffding_half_width(10, 2.0), "delta"),
        (lambda: clopper_pearson(5, 4), "k"),
        (lambda: clopper_pearson(-1, 4), "k"),
        (lambda: clopper_pearson(0, 0), "n"),
        (lambda: clopper_pearson(1, 4, alpha=1.5), "alpha"),
        (lambda: wilson_interval(1, 4, alpha=0.0), "alpha"),
        (lambda: SPRT(theta=1.2, indiff=0.1), "theta"),
        (lambda: SPRT(theta=0.5, indiff=1.0), "indiff"),
        (lambda: SPRT(theta=0.5, indiff=0.0), "indiff"),
        (lambda: SPRT(theta=0.5, indiff=0.1, alpha=0.0), "alpha"),
        (lambda: SPRT(theta=0.5, indiff=0.1, beta=1.0), "beta"),
        (lambda: SPRT(theta=0.5, indiff=0.1, alpha=0.6, beta=0.5), "alpha \\+ beta"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_non_numbers_raise_type_error():
    with pytest.raises(TypeError, match="eps"):
        additive_sample_size("0.1", 0.01)
    with pytest.raises(TypeError, match="n"):
        hoeffding_half_width(10.5, 0.01)


# ------------------------------------------------------------------------------- SPRT
def test_sprt_thresholds_and_llr_follow_wald():
    test = SPRT(theta=0.8, indiff=0.05, alpha=0.01, beta=0.02)
    assert (test.p0, test.p1) == pytest.approx((0.85, 0.75))
    assert test.upper == pytest.approx(math.log(0.98 / 0.01))
    assert test.lower == pytest.approx(math.log(0.02 / 0.99))
    outcomes = [True, True, False, True]
    for outcome in outcomes:
        test.update(outcome)
    k, n = 3, 4
    assert test.llr == pytest.approx(k * math.log(0.75 / 0.85) + (n - k) * math.log(0.25 / 0.15))
    assert (test.n, test.k, test.decision) == (4, 3, None)


@pytest.mark.parametrize(("p", "expected"), [(0.9, "accept_h0"), (0.1, "accept_h1")])
def test_sprt_decides_correctly_on_bernoulli_streams(p, expected):
    correct = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        decision, n_used = sprt_decide(rng.random(2000) < p, theta=0.5, indiff=0.1)
        assert decision is not None and 1 <= n_used < 2000
        correct += decision == expected
    assert correct >= 38


def test_sprt_is_deterministic_and_consumes_lazily():
    rng = np.random.default_rng(3)
    stream = list(rng.random(500) < 0.55)
    first = sprt_decide(stream, theta=0.6, indiff=0.02)
    assert sprt_decide(stream, theta=0.6, indiff=0.02) == first

    consumed = []

    def outcomes():
        for x in stream:
            consumed.append(x)
            yield x

    decision, n_used = sprt_decide(outcomes(), theta=0.6, indiff=0.02)
    assert (decision, n_used) == first
    assert len(consumed) == n_used


def test_sprt_undecided_when_outcomes_run_out_and_frozen_once_decided():
    assert sprt_decide([True, False] * 3, theta=0.5, indiff=0.1) == (None, 6)
    test = SPRT(theta=0.5, indiff=0.1)
    while test.update(False) is None:
        pass
    assert test.decision == "accept_h1"
    with pytest.raises(RuntimeError, match="already decided"):
        test.update(True)
    fresh = test.fresh()
    assert fresh.decision is None and fresh.n == 0 and fresh.theta == test.theta
    test.reset()
    assert test.decision is None and test.llr == 0.0


THETA_EDGES = [0.01, 0.05, 0.5, 0.95, 0.96, 0.99, 0.999, 1e-9, 1 - 1e-9]


@pytest.mark.parametrize("theta", THETA_EDGES)
@pytest.mark.parametrize("indiff", [0.05, 0.01, 0.5, 0.999])
def test_sprt_is_well_defined_for_every_threshold_and_indifference(theta, indiff):
    test = SPRT(theta=theta, indiff=indiff)
    assert 0.0 < test.p1 < theta < test.p0 < 1.0
    assert math.isfinite(test.upper) and math.isfinite(test.lower)
    # all wins decide for H0 and all losses for H1, each in finitely many runs
    assert sprt_decide(iter(lambda: True, None), theta, indiff)[0] == "accept_h0"
    assert sprt_decide(iter(lambda: False, None), theta, indiff)[0] == "accept_h1"


@pytest.mark.parametrize(
    ("theta", "indiff", "p0", "p1"),
    [
        (0.5, 0.05, 0.55, 0.45),  # far from both ends: the symmetric region
        (0.9, 0.05, 0.95, 0.85),  # exactly 2 indiff from 1: still symmetric
        (0.95, 0.05, 0.975, 0.90),  # the README's --sprt 0.95 (was p0 = 1: ZeroDivisionError)
        (0.96, 0.05, 0.98, 0.91),
        (0.99, 0.05, 0.995, 0.94),
        (0.999, 0.05, 0.9995, 0.949),
        (0.01, 0.05, 0.06, 0.005),  # clamped below
        (0.5, 0.9, 0.75, 0.25),  # clamped on both sides
    ],
)
def test_indifference_region_is_clamped_to_half_the_distance_to_the_edge(theta, indiff, p0, p1):
    assert indifference_region(theta, indiff) == pytest.approx((p0, p1), abs=1e-12)
    test = SPRT(theta=theta, indiff=indiff)
    assert (test.p0, test.p1) == pytest.approx((p0, p1), abs=1e-12)
    assert test.indiff == indiff  # what was asked for, reported unchanged


def test_sprt_near_one_weighs_a_failure_finitely():
    """With ``p0 = 1`` one failure would end the test; clamped, it takes several."""
    test = SPRT(theta=0.95, indiff=0.05)
    assert test.update(False) is None
    decision, n_used = sprt_decide([False] * 100, theta=0.95, indiff=0.05)
    assert decision == "accept_h1" and n_used > 1


@pytest.mark.parametrize("theta", [1 - 2**-53, 5e-324])
def test_sprt_threshold_within_rounding_of_an_end_is_a_clear_error(theta):
    with pytest.raises(ValueError, match="theta must be in \\(0, 1\\)"):
        SPRT(theta=theta, indiff=0.05)


@pytest.mark.parametrize(
    ("rate", "text"),
    [(1.0, "100.0"), (0.0, "0.0"), (0.977, "97.7"), (1999 / 2000, "99.95"),
     (1e-5, "0.001"), (0.99999, "99.999"), (0.9994, "99.9"), (1 - 1e-9, "99.9999999")],
)  # fmt: skip
def test_rate_percent_never_rounds_a_split_sample_to_all_or_nothing(rate, text):
    assert rate_percent(rate) == text


def test_rate_percent_decimals_and_bad_input():
    assert rate_percent(0.5, decimals=0) == "50" and rate_percent(0.9996, decimals=0) == "99.96"
    for bad in (-0.1, 1.5, float("nan"), "0.5", True):
        with pytest.raises(ValueError, match="rate must be a fraction in \\[0, 1\\]"):
            rate_percent(bad)
    with pytest.raises(ValueError, match="decimals must be an integer >= 0"):
        rate_percent(0.5, decimals=-1)
