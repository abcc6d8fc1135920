"""Sample sizes, confidence intervals and Wald's SPRT for statistical model checking.

Pure functions over counts of Bernoulli outcomes ``Z_k in {0, 1}`` (``1``: the controller
won run ``k``). Nothing here needs SciPy: the exact Clopper-Pearson bounds invert the
binomial tail, computed as a regularised incomplete beta function by a continued fraction
with :func:`math.lgamma`.

Sample sizes (``eps``: additive error, ``delta``: probability the error bound fails):

- :func:`additive_sample_size`: ``ceil(4 ln(2/delta) / eps^2)``, the paper's scheme;
  2,120 for ``eps = 0.1, delta = 0.01`` (the paper rounds it to 2,000).
- :func:`okamoto_sample_size`: ``ceil(ln(2/delta) / (2 eps^2))``; 265 for the same
  ``eps, delta``.

The paper's ``4 ln(2/delta) / eps^2`` is 8 times the Okamoto (Chernoff-Hoeffding) bound;
:func:`hoeffding_half_width` gives the tighter half-width that ``N`` runs actually buy.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from numbers import Integral, Real

__all__ = [
    "SPRT",
    "additive_sample_size",
    "clopper_pearson",
    "hoeffding_half_width",
    "indifference_region",
    "okamoto_sample_size",
    "rate_percent",
    "sprt_decide",
    "wilson_interval",
]

ACCEPT_H0 = "accept_h0"
ACCEPT_H1 = "accept_h1"

# A sample size computed as 2000.0000000000002 by floating point is 2000, not 2001.
_CEIL_SLACK = 1e-9


# --------------------------------------------------------------------------- validation
def _check_open_unit(name: str, value: object) -> float:
    """Return ``value`` as a float, checking it is a real number in the open ``(0, 1)``."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise TypeError(f"{name} must be a real number in (0, 1), got {value!r}")
    value = float(value)
    if not 0.0 < value < 1.0:  # also rejects NaN
        raise ValueError(f"{name} must be in the open interval (0, 1), got {value!r}")
    return value


def _check_int(name: str, value: object, minimum: int) -> int:
    """Return ``value`` as an int, checking it is an integer ``>= minimum``."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise TypeError(f"{name} must be an integer >= {minimum}, got {value!r}")
    value = int(value)
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value}")
    return value


def _check_counts(k: object, n: object) -> tuple[int, int]:
    n = _check_int("n", n, 1)
    k = _check_int("k", k, 0)
    if k > n:
        raise ValueError(f"k must be in [0, n] = [0, {n}], got {k}")
    return k, n


# ---------------------------------------------------------------------- sample sizes
def additive_sample_size(eps: float, delta: float) -> int:
    """Number of runs of the paper's additive ``(eps, delta)`` scheme.

    ``N = ceil(4 ln(2 / delta) / eps^2)``, so that the sample mean is within ``eps`` of the
    true success probability with probability at least ``1 - delta``.

    Parameters
    ----------
    eps : float
        Additive error, in ``(0, 1)``.
    delta : float
        Probability that the error exceeds ``eps``, in ``(0, 1)``.

    Returns
    -------
    int
        The number of runs.

    Raises
    ------
    ValueError
        If ``eps`` or ``delta`` is outside ``(0, 1)``.

    Notes
    -----
    For ``eps = 0.1, delta = 0.01`` the formula gives ``4 ln(200) / 0.01 = 2119.3``, so this
    returns 2,120; the paper reports (and ran) 2,000 runs, a rounding of that figure. The
    formula is 8 times :func:`okamoto_sample_size`, which already guarantees the same
    ``(eps, delta)`` bound.

    Examples
    --------
    >>> additive_sample_size(0.1, 0.01)
    2120
    >>> additive_sample_size(0.05, 0.05)
    5903
    """
    eps = _check_open_unit("eps", eps)
    delta = _check_open_unit("delta", delta)
    return math.ceil(4.0 * math.log(2.0 / delta) / eps**2 - _CEIL_SLACK)


def okamoto_sample_size(eps: float, delta: float) -> int:
    """Okamoto (additive Chernoff-Hoeffding) number of runs.

    ``N = ceil(ln(2 / delta) / (2 eps^2))`` gives ``P(|p_hat - p| >= eps) <= delta``.

    Parameters
    ----------
    eps : float
        Additive error, in ``(0, 1)``.
    delta : float
        Probability that the error exceeds ``eps``, in ``(0, 1)``.

    Returns
    -------
    int
        The number of runs.

    Raises
    ------
    ValueError
        If ``eps`` or ``delta`` is outside ``(0, 1)``.

    Examples
    --------
    UPPAAL's documented example (``eps = alpha = 0.05``) and ``eps = delta = 0.01``:

    >>> okamoto_sample_size(0.05, 0.05)
    738
    >>> okamoto_sample_size(0.01, 0.01)
    26492
    """
    eps = _check_open_unit("eps", eps)
    delta = _check_open_unit("delta", delta)
    return math.ceil(math.log(2.0 / delta) / (2.0 * eps**2) - _CEIL_SLACK)


def hoeffding_half_width(n: int, delta: float) -> float:
    """Chernoff-Hoeffding half-width ``sqrt(ln(2 / delta) / (2 n))`` of ``n`` runs.

    With probability at least ``1 - delta`` the true probability lies within this distance
    of the sample mean of ``n`` i.i.d. Bernoulli runs.

    Parameters
    ----------
    n : int
        Number of runs, ``>= 1``.
    delta : float
        Probability that the bound fails, in ``(0, 1)``.

    Returns
    -------
    float
        The half-width.

    Raises
    ------
    ValueError
        If ``n < 1`` or ``delta`` is outside ``(0, 1)``.

    Examples
    --------
    >>> round(hoeffding_half_width(2000, 0.01), 4)
    0.0364
    """
    n = _check_int("n", n, 1)
    delta = _check_open_unit("delta", delta)
    return math.sqrt(math.log(2.0 / delta) / (2.0 * n))


def rate_percent(rate: float, decimals: int = 1) -> str:
    """A success rate as percentage text that never rounds a split sample to 0 or 100.

    Parameters
    ----------
    rate : float
        Fraction of runs won, in ``[0, 1]``.
    decimals : int, default 1
        Decimals used unless rounding would print a rate that is not exactly 1 as
        ``100.0`` (or one that is not 0 as ``0.0``); then more are used, up to 12.

    Returns
    -------
    str
        The percentage without the sign: ``"97.7"``, ``"99.95"`` for 1,999 wins of
        2,000, ``"100.0"`` only for a rate of exactly 1.
    """
    if isinstance(rate, bool) or not isinstance(rate, Real) or not 0 <= rate <= 1:
        raise ValueError(f"rate must be a fraction in [0, 1], got {rate!r}")
    decimals = _check_int("decimals", decimals, 0)
    text = f"{100 * rate:.{decimals}f}"
    while decimals < 12 and ((rate < 1 and float(text) >= 100) or (rate > 0 and float(text) <= 0)):
        decimals += 1
        text = f"{100 * rate:.{decimals}f}"
    return text


# ------------------------------------------------------------- incomplete beta function
def _beta_continued_fraction(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta function (modified Lentz's method)."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = 1.0
    d = 1.0 - qab * x / qap
    d = tiny if abs(d) < tiny else d
    d = 1.0 / d
    h = d
    for m in range(1, 100_000):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = tiny if abs(d) < tiny else d
        c = 1.0 + aa / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = tiny if abs(d) < tiny else d
        c = 1.0 + aa / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-16:
            return h
    raise RuntimeError(f"incomplete beta continued fraction did not converge (a={a}, b={b}, x={x})")


def _betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta function ``I_x(a, b)`` for ``a, b > 0``."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    log_front = (
        math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    )
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_front) * _beta_continued_fraction(a, b, x) / a
    return 1.0 - math.exp(log_front) * _beta_continued_fraction(b, a, 1.0 - x) / b


def _beta_ppf(q: float, a: float, b: float) -> float:
    """Quantile of the Beta(a, b) distribution by bisection on :func:`_betainc`."""
    lo, hi = 0.0, 1.0
    for _ in range(2000):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:  # floating-point resolution reached
            break
        if _betainc(a, b, mid) < q:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * hi:
            break
    return 0.5 * (lo + hi)


# ------------------------------------------------------------------------- intervals
def clopper_pearson(k: int, n: int, alpha: float = 0.05) -> tuple[float, float]:
    """Exact (Clopper-Pearson) two-sided confidence interval for a binomial proportion.

    ``[B(alpha/2; k, n-k+1), B(1-alpha/2; k+1, n-k)]`` with ``B(q; a, b)`` the Beta
    quantile, computed without SciPy to an absolute accuracy better than ``1e-10``.

    Parameters
    ----------
    k : int
        Number of successes, in ``[0, n]``.
    n : int
        Number of runs, ``>= 1``.
    alpha : float, default 0.05
        One minus the confidence level, in ``(0, 1)``.

    Returns
    -------
    (float, float)
        The lower and upper bound; the lower is 0 when ``k == 0`` and the upper is 1 when
        ``k == n``.

    Raises
    ------
    ValueError
        If ``n < 1``, ``k`` is outside ``[0, n]`` or ``alpha`` is outside ``(0, 1)``.

    Examples
    --------
    >>> lo, hi = clopper_pearson(0, 10)
    >>> lo, round(hi, 6)
    (0.0, 0.308497)
    """
    k, n = _check_counts(k, n)
    alpha = _check_open_unit("alpha", alpha)
    lo = 0.0 if k == 0 else _beta_ppf(alpha / 2.0, k, n - k + 1)
    hi = 1.0 if k == n else _beta_ppf(1.0 - alpha / 2.0, k + 1, n - k)
    return lo, hi


def _normal_ppf_upper(tail: float) -> float:
    """``z`` with ``P(Z > z) = tail`` for a standard normal ``Z`` (bisection on erfc)."""
    lo, hi = -40.0, 40.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if 0.5 * math.erfc(mid / math.sqrt(2.0)) > tail:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def wilson_interval(k: int, n: int, alpha: float = 0.05) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion.

    ``(p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with ``p = k / n`` and
    ``z`` the upper ``alpha / 2`` quantile of the standard normal.

    Parameters
    ----------
    k : int
        Number of successes, in ``[0, n]``.
    n : int
        Number of runs, ``>= 1``.
    alpha : float, default 0.05
        One minus the confidence level, in ``(0, 1)``.

    Returns
    -------
    (float, float)
        The lower and upper bound, in ``[0, 1]``; the lower is 0 when ``k == 0`` and the
        upper is 1 when ``k == n``.

    Raises
    ------
    ValueError
        If ``n < 1``, ``k`` is outside ``[0, n]`` or ``alpha`` is outside ``(0, 1)``.

    Examples
    --------
    >>> [round(x, 4) for x in wilson_interval(5, 10)]
    [0.2366, 0.7634]
    """
    k, n = _check_counts(k, n)
    alpha = _check_open_unit("alpha", alpha)
    z = _normal_ppf_upper(alpha / 2.0)
    p = k / n
    z2n = z * z / n
    centre = p + z2n / 2.0
    spread = z * math.sqrt(p * (1.0 - p) / n + z2n / (4.0 * n))
    denom = 1.0 + z2n
    lo = 0.0 if k == 0 else max(0.0, (centre - spread) / denom)  # exact 0 and 1 at the
    hi = 1.0 if k == n else min(1.0, (centre + spread) / denom)  # edges, not round-off
    return lo, hi


# ------------------------------------------------------------------------------ SPRT
def indifference_region(theta: float, indiff: float) -> tuple[float, float]:
    """The hypotheses ``(p0, p1)`` of the SPRT of ``p >= theta`` with half-width ``indiff``.

    ``p0 = min(theta + indiff, (1 + theta) / 2)`` and ``p1 = max(theta - indiff, theta / 2)``:
    each side of ``(theta - indiff, theta + indiff)`` is clamped to half the distance from
    ``theta`` to the nearer end of ``(0, 1)``, so both hypotheses are proper probabilities.

    Parameters
    ----------
    theta : float
        Probability threshold, in ``(0, 1)``.
    indiff : float
        Indifference half-width, in ``(0, 1)``.

    Returns
    -------
    (float, float)
        ``p0`` and ``p1`` with ``0 < p1 < theta < p0 < 1``.

    Raises
    ------
    ValueError
        If ``theta`` or ``indiff`` is outside ``(0, 1)``, or ``theta`` is so close to 0
        or 1 that no double lies between it and the end.

    Examples
    --------
    >>> [round(p, 12) for p in indifference_region(0.5, 0.1)]
    [0.6, 0.4]
    >>> indifference_region(0.99, 0.05)
    (0.995, 0.94)
    """
    theta = _check_open_unit("theta", theta)
    indiff = _check_open_unit("indiff", indiff)
    p0 = min(theta + indiff, 0.5 * (1.0 + theta))
    p1 = max(theta - indiff, 0.5 * theta)
    if not 0.0 < p1 < theta < p0 < 1.0:  # only within a few ulps of 0 or 1
        raise ValueError(
            f"theta must be in (0, 1) and not within rounding error of 0 or 1, got {theta!r}"
        )
    return p0, p1


class SPRT:
    """Wald's sequential probability ratio test of ``H0: p >= theta`` vs ``H1: p < theta``.

    The indifference region ``(p1, p0)`` around ``theta`` is where either answer is
    acceptable: the test compares ``p0 = theta + indiff`` against ``p1 = theta - indiff``,
    each side clamped to half the distance from ``theta`` to the nearer end of ``(0, 1)``:

    ``p0 = min(theta + indiff, (1 + theta) / 2)``, ``p1 = max(theta - indiff, theta / 2)``

    so that ``0 < p1 < theta < p0 < 1`` for every ``theta`` in ``(0, 1)`` and every
    ``indiff`` in ``(0, 1)``. For ``theta = 0.95, indiff = 0.05`` the region is
    ``(0.9, 0.975)``, not ``(0.9, 1.0)``: a hypothesis ``p0 = 1`` would make a single
    failure infinitely strong evidence for ``H1``. The clamp narrows the region only on
    a side that would otherwise reach 0 or 1; with ``theta`` at least ``2 indiff`` from
    both ends it is the symmetric ``(theta - indiff, theta + indiff)``.
    After ``n`` runs with ``k`` successes the log-likelihood ratio is

    ``LLR = k ln(p1 / p0) + (n - k) ln((1 - p1) / (1 - p0))``

    and the test accepts ``H1`` once ``LLR >= ln((1 - beta) / alpha)`` and ``H0`` once
    ``LLR <= ln(beta / (1 - alpha))``.

    Parameters
    ----------
    theta : float
        Probability threshold, in ``(0, 1)``.
    indiff : float
        Indifference half-width, in ``(0, 1)``; clamped on each side as above.
    alpha : float, default 0.05
        Bound on the probability of accepting ``H1`` when ``p >= p0`` (type I error), in
        ``(0, 1)``.
    beta : float, default 0.05
        Bound on the probability of accepting ``H0`` when ``p <= p1`` (type II error), in
        ``(0, 1)``; ``alpha + beta < 1``.

    Attributes
    ----------
    p0, p1 : float
        The upper and lower end of the indifference region, ``0 < p1 < theta < p0 < 1``.
    n, k : int
        Runs and successes seen so far.
    llr : float
        The current log-likelihood ratio.
    decision : {None, "accept_h0", "accept_h1"}
        ``None`` until a threshold is crossed; then frozen.

    Examples
    --------
    >>> test = SPRT(theta=0.5, indiff=0.1)
    >>> for _ in range(20):
    ...     if test.update(True) is not None:
    ...         break
    >>> test.decision, test.n
    ('accept_h0', 8)

    Near the ends of ``(0, 1)`` the region is clamped:

    >>> SPRT(theta=0.95, indiff=0.05).p0, round(SPRT(theta=0.95, indiff=0.05).p1, 12)
    (0.975, 0.9)
    """

    def __init__(self, theta: float, indiff: float, alpha: float = 0.05, beta: float = 0.05):
        self.theta = _check_open_unit("theta", theta)
        self.indiff = _check_open_unit("indiff", indiff)
        self.alpha = _check_open_unit("alpha", alpha)
        self.beta = _check_open_unit("beta", beta)
        if self.alpha + self.beta >= 1.0:
            raise ValueError(
                f"alpha + beta must be < 1, got alpha={self.alpha!r}, beta={self.beta!r}"
            )
        self.p0, self.p1 = indifference_region(self.theta, self.indiff)
        self._step_success = math.log(self.p1 / self.p0)
        self._step_failure = math.log((1.0 - self.p1) / (1.0 - self.p0))
        self.upper = math.log((1.0 - self.beta) / self.alpha)
        self.lower = math.log(self.beta / (1.0 - self.alpha))
        self.reset()

    def reset(self) -> None:
        """Forget every outcome seen."""
        self.n = 0
        self.k = 0
        self.llr = 0.0
        self.decision: str | None = None

    def fresh(self) -> SPRT:
        """A new, undecided test with the same parameters."""
        return SPRT(self.theta, self.indiff, self.alpha, self.beta)

    def update(self, success: bool) -> str | None:
        """Add one outcome and return the decision (``None`` while undecided).

        Raises
        ------
        RuntimeError
            If the test has already decided (call :meth:`reset` to start again).
        """
        if self.decision is not None:
            raise RuntimeError(f"the SPRT has already decided ({self.decision}); call reset()")
        self.n += 1
        if success:
            self.k += 1
            self.llr += self._step_success
        else:
            self.llr += self._step_failure
        if self.llr >= self.upper:
            self.decision = ACCEPT_H1
        elif self.llr <= self.lower:
            self.decision = ACCEPT_H0
        return self.decision

    def __repr__(self) -> str:
        return (
            f"SPRT(theta={self.theta!r}, indiff={self.indiff!r}, alpha={self.alpha!r}, "
            f"beta={self.beta!r}; n={self.n}, k={self.k}, decision={self.decision!r})"
        )


def sprt_decide(
    outcomes: Iterable[bool],
    theta: float,
    indiff: float,
    alpha: float = 0.05,
    beta: float = 0.05,
) -> tuple[str | None, int]:
    """Run Wald's SPRT (see :class:`SPRT`) over ``outcomes`` until it decides.

    Parameters
    ----------
    outcomes : iterable of bool
        Run outcomes in order (``True``: success); consumed only up to the decision.
    theta, indiff, alpha, beta : float
        As for :class:`SPRT`.

    Returns
    -------
    decision : {None, "accept_h0", "accept_h1"}
        ``None`` if the outcomes ran out first.
    n_used : int
        Number of outcomes used.

    Examples
    --------
    >>> sprt_decide([False] * 50, theta=0.5, indiff=0.1)
    ('accept_h1', 8)
    """
    test = SPRT(theta, indiff, alpha, beta)
    for outcome in outcomes:
        if test.update(bool(outcome)) is not None:
            break
    return test.decision, test.n
