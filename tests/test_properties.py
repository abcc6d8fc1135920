"""The bounded temporal property language (vformation.smc.properties).

Hand-computed traces for each operator; identities and an independent per-step oracle
(plain Python loops over the written semantics) on random traces; every parse error.
"""

from __future__ import annotations

import math
import pickle
from collections.abc import Callable

import numpy as np
import pytest

from vformation.smc import properties
from vformation.smc.properties import Formula, PropertyError, parse

GAME_SIGNALS = "t J VM CV UB mindist heading dheading disp horizon collisions".split()
TEST_SIGNALS = ("x", "y", "b", "c", "e")


def _p(text: str) -> Formula:
    return parse(text, TEST_SIGNALS)


def _at(text: str, **trace) -> list[bool]:
    arrays = {k: np.asarray(v, dtype=float) for k, v in trace.items()}
    return _p(text).evaluate_at(arrays).tolist()


def _term(text: str, **trace) -> np.ndarray:
    """A term's values at every t (through the Compare node a proposition wraps it in)."""
    arrays = {k: np.asarray(v, dtype=float) for k, v in trace.items()}
    root = _p(f"{text} < 0").root
    return root.left.values(properties._check_trace(arrays, root.signals()))


T, F = True, False


# ----------------------------------------------------------------- operators by hand
class TestTemporalByHand:
    b = [1, 0, 1, 1, 0]  # p = b > 0: T F T T F

    def test_eventually(self):
        assert _at("F[1,2] b > 0", b=self.b) == [T, T, T, F, F]
        assert _at("F[0,0] b > 0", b=self.b) == [T, F, T, T, F]

    def test_always(self):
        assert _at("G[0,1] b > 0", b=self.b) == [F, F, T, F, F]
        # t = 4: the window [5,6] lies past the end, G over nothing is true.
        assert _at("G[1,2] b > 0", b=self.b) == [F, T, F, F, T]

    def test_until_requires_p_from_t_not_from_t_plus_a(self):
        p = [1, 1, 0, 1, 1]
        q = [0, 0, 1, 0, 1]
        assert _at("b > 0 U[0,1] c > 0", b=p, c=q) == [F, T, T, T, T]
        # t = 1: q at 4 but p fails at 2, inside [1, 4): false (PRISM's reading).
        assert _at("b > 0 U[2,3] c > 0", b=p, c=q) == [T, F, F, F, F]

    def test_count_and_window_aggregates(self):
        x = [3, -1, 4, 1, 5]
        np.testing.assert_array_equal(_term("count[1,2](x > 2)", x=x), [1, 1, 1, 1, 0])
        np.testing.assert_array_equal(_term("sum[1,2](x)", x=x), [3, 5, 6, 5, 0])
        np.testing.assert_array_equal(_term("max[1,2](x)", x=x), [4, 4, 5, 5, np.nan])
        np.testing.assert_array_equal(_term("min[1,2](x)", x=x), [-1, 1, 1, 5, np.nan])
        np.testing.assert_array_equal(_term("mean[1,2](x)", x=x), [1.5, 2.5, 3, 5, np.nan])
        np.testing.assert_array_equal(_term("sum[7,9](x)", x=x), [0, 0, 0, 0, 0])
        np.testing.assert_array_equal(_term("max[5,9](x)", x=x), [np.nan] * 5)

    def test_empty_window_comparisons_are_false(self):
        x = [3, -1, 4, 1, 5]
        assert _at("max[1,2](x) != 0", x=x) == [T, T, T, T, F]
        assert _at("count[4,9](x > 0) == 0", x=x) == [F, T, T, T, T]

    def test_huge_windows(self):
        assert _at("F[0,1000000000000000000000] x > 4", x=[3, 5]) == [T, T]
        assert _at("G[1000000000000000000000,1000000000000000000001] x > 4", x=[3, 5]) == [T, T]


class TestNonTemporalByHand:
    def test_boolean(self):
        b, c = [1, 1, 0, 0], [1, 0, 1, 0]
        assert _at("b > 0 and c > 0", b=b, c=c) == [T, F, F, F]
        assert _at("b > 0 or c > 0", b=b, c=c) == [T, T, T, F]
        assert _at("b > 0 -> c > 0", b=b, c=c) == [T, F, T, T]
        assert _at("not b > 0", b=b) == [F, F, T, T]
        assert _at("!(b > 0) && c > 0 || false", b=b, c=c) == [F, F, T, F]
        assert _at("true", b=b) == [T] * 4

    def test_comparisons(self):
        x = [1, 2, 3]
        assert _at("x < 2", x=x) == [T, F, F]
        assert _at("x <= 2", x=x) == [T, T, F]
        assert _at("x > 2", x=x) == [F, F, T]
        assert _at("x >= 2", x=x) == [F, T, T]
        assert _at("x == 2", x=x) == [F, T, F]
        assert _at("x != 2", x=x) == [T, F, T]

    def test_arithmetic_and_functions(self):
        x = [-3, 0.5, 2]
        np.testing.assert_allclose(_term("abs(x - 1) * 2 + -x / 2", x=x), [9.5, 0.75, 1])
        np.testing.assert_array_equal(_term("min(x, 1)", x=x), [-3, 0.5, 1])
        np.testing.assert_array_equal(_term("max(x, .5e1 - 5)", x=x), [0, 0.5, 2])
        np.testing.assert_array_equal(_term("x / 0", x=x), [-np.inf, np.inf, np.inf])
        np.testing.assert_array_equal(_term("1 - 2 - 3 + 2 * 3 / 2", x=x), [-1] * 3)

    def test_nan_comparisons_are_false_and_arithmetic_propagates(self):
        y = [1, np.nan, 2]
        assert _at("y > 0", y=y) == [T, F, T]
        assert _at("y != 5", y=y) == [T, F, T]
        assert _at("not (y == 5)", y=y) == [T, T, T]
        assert _at("y + 1 <= 100", y=y) == [T, F, T]
        np.testing.assert_array_equal(_term("max[0,1](y)", y=y), [np.nan, np.nan, 2])
        np.testing.assert_array_equal(_term("sum[0,1](y)", y=y), [np.nan, np.nan, 2])
        np.testing.assert_array_equal(_term("count[0,1](y > 0)", y=y), [1, 1, 1])

    def test_integer_and_boolean_arrays_are_read_as_numbers(self):
        f = _p("count[0,2](b > 0) == 2")
        assert f.evaluate_at({"b": np.array([True, False, True])}).tolist() == [T, F, F]
        assert f.evaluate({"b": np.array([1, 1, 0], dtype=np.int32)})


# ------------------------------------------------------------------- the paper's property
def test_paper_property_first_v_at_17():
    J = np.geomspace(1.0, 1e-5, 41)
    J[:17] = np.maximum(J[:17], 2e-3)
    J[17] = 9e-4
    J[18:] = 5e-3
    assert np.flatnonzero(J < 1e-3).tolist() == [17]
    trace = {"J": J, "mindist": np.full(41, 2.0)}
    assert parse("F[0,40] J < 0.001", GAME_SIGNALS).evaluate(trace)
    assert not parse("F[0,16] J < 0.001", GAME_SIGNALS).evaluate(trace)
    assert parse("F[17,17] J < 1e-3", GAME_SIGNALS).evaluate(trace)
    assert parse("G[0,40] mindist >= 1 and F[0,40] J < 1e-3", GAME_SIGNALS).evaluate(trace)


def test_example_properties_evaluate():
    n = 41
    trace = {s: np.zeros(n) for s in GAME_SIGNALS}
    trace["J"] = np.where(np.arange(n) >= 30, 1e-4, 0.5)
    trace["UB"] = np.full(n, 1.2)
    trace["dheading"] = np.linspace(-20, 35, n)
    expected = {
        "count[20,40](J >= 1e-3) <= 5": False,  # J >= 1e-3 at t = 20..29: 10 steps
        "count[25,40](J >= 1e-3) <= 5": True,
        "sum[0,40](UB - 1) <= 10": True,  # 41 * 0.2 = 8.2
        "sum[0,40](UB - 1) <= 8": False,
        "G[0,40] abs(dheading) <= 30": False,
        "G[0,30] abs(dheading) <= 30": True,
        "F[20,40] J < 0.001": True,
        "F[20,29] J < 0.001": False,
    }
    for text, want in expected.items():
        assert parse(text, GAME_SIGNALS).evaluate(trace) is want, text


# ------------------------------------------------------- random traces: oracle, identities
Oracle = Callable[[dict, int], float]


def _window(tr: dict, t: int, a: int, b: int) -> list[int]:
    n = len(tr["x"])
    return [s for s in range(t + a, t + b + 1) if s < n]


def _random_term(rng: np.random.Generator, depth: int) -> tuple[str, Oracle]:
    r = rng.integers(6 if depth > 0 else 2)
    if r == 0:
        name = str(rng.choice(["x", "y"]))
        return name, lambda tr, t: tr[name][t]
    if r == 1:
        c = float(rng.choice([0.0, 0.5, 1.25, 3.0]))
        return str(c), lambda tr, t: c
    if r == 2:
        (s1, o1), (s2, o2) = _random_term(rng, depth - 1), _random_term(rng, depth - 1)
        return f"({s1}) - ({s2})", lambda tr, t: o1(tr, t) - o2(tr, t)
    if r == 3:
        s1, o1 = _random_term(rng, depth - 1)
        return f"abs({s1})", lambda tr, t: abs(o1(tr, t))
    a = int(rng.integers(0, 6))
    b = a + int(rng.integers(0, 6))
    if r == 4:
        sp, op = _random_prop(rng, depth - 1)
        return (
            f"count[{a},{b}]({sp})",
            lambda tr, t: float(sum(op(tr, s) for s in _window(tr, t, a, b))),
        )
    agg = str(rng.choice(["sum", "max", "min", "mean"]))
    s1, o1 = _random_term(rng, depth - 1)

    def oracle(tr, t):
        vals = [o1(tr, s) for s in _window(tr, t, a, b)]
        if agg == "sum":
            return math.fsum(vals) if not any(map(math.isnan, vals)) else math.nan
        if not vals or any(map(math.isnan, vals)):
            return math.nan
        return {"max": max, "min": min, "mean": lambda v: math.fsum(v) / len(v)}[agg](vals)

    return f"{agg}[{a},{b}]({s1})", oracle


def _random_prop(rng: np.random.Generator, depth: int) -> tuple[str, Oracle]:
    r = rng.integers(8 if depth > 0 else 1)
    if r == 0:
        (s1, o1), (s2, o2) = _random_term(rng, depth - 1), _random_term(rng, depth - 1)
        op = str(rng.choice(["<", "<=", ">", ">=", "!="]))
        fn = {
            "<": lambda u, v: u < v,
            "<=": lambda u, v: u <= v,
            ">": lambda u, v: u > v,
            ">=": lambda u, v: u >= v,
            "!=": lambda u, v: not (math.isnan(u) or math.isnan(v)) and u != v,
        }[op]
        return f"({s1}) {op} ({s2})", lambda tr, t: fn(o1(tr, t), o2(tr, t))
    s1, o1 = _random_prop(rng, depth - 1)
    if r == 1:
        return f"not ({s1})", lambda tr, t: not o1(tr, t)
    a = int(rng.integers(0, 8))
    b = a + int(rng.integers(0, 8))
    if r == 2:
        return f"F[{a},{b}] ({s1})", lambda tr, t: any(o1(tr, s) for s in _window(tr, t, a, b))
    if r == 3:
        return f"G[{a},{b}] ({s1})", lambda tr, t: all(o1(tr, s) for s in _window(tr, t, a, b))
    s2, o2 = _random_prop(rng, depth - 1)
    if r == 4:
        return f"({s1}) and ({s2})", lambda tr, t: o1(tr, t) and o2(tr, t)
    if r == 5:
        return f"({s1}) or ({s2})", lambda tr, t: o1(tr, t) or o2(tr, t)
    if r == 6:
        return f"({s1}) -> ({s2})", lambda tr, t: (not o1(tr, t)) or o2(tr, t)

    def until(tr, t):
        return any(o2(tr, s) and all(o1(tr, u) for u in range(t, s)) for s in _window(tr, t, a, b))

    return f"({s1}) U[{a},{b}] ({s2})", until


def _random_trace(rng: np.random.Generator, n: int | None = None) -> dict:
    n = int(rng.integers(1, 51)) if n is None else n
    x = rng.choice([0.0, 0.5, 1.0, 2.0, 3.0], size=n) + rng.normal(0, 0.1, n)
    y = rng.normal(1.0, 1.5, n)
    y[rng.random(n) < 0.1] = np.nan
    return {"x": x, "y": y}


def test_random_formulas_match_the_per_step_oracle():
    rng = np.random.default_rng(20240917)
    for _ in range(150):
        text, oracle = _random_prop(rng, 3)
        tr = _random_trace(rng)
        got = _p(text).evaluate_at(tr)
        want = [bool(oracle(tr, t)) for t in range(len(tr["x"]))]
        assert got.dtype == np.bool_ and got.shape == (len(want),)
        assert got.tolist() == want, text


def test_random_terms_match_the_per_step_oracle():
    rng = np.random.default_rng(5)
    for _ in range(150):
        text, oracle = _random_term(rng, 3)
        tr = _random_trace(rng)
        want = [oracle(tr, t) for t in range(len(tr["x"]))]
        np.testing.assert_allclose(_term(text, **tr), want, rtol=1e-12, atol=1e-12, err_msg=text)


def test_random_formulas_round_trip_through_str():
    rng = np.random.default_rng(7)
    for _ in range(200):
        text, _ = _random_prop(rng, 4)
        f = _p(text)
        again = _p(str(f))
        assert again == f and hash(again) == hash(f), text
        assert str(again) == str(f)


def test_evaluate_reads_only_the_horizon_and_agrees_with_evaluate_at():
    rng = np.random.default_rng(11)
    for _ in range(100):
        text, _ = _random_prop(rng, 3)
        f = _p(text)
        tr = _random_trace(rng, n=int(rng.integers(1, 80)))
        assert f.evaluate(tr) == bool(f.evaluate_at(tr)[0]), text


def _identity_cases(seed: int, count: int = 200):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        tr = _random_trace(rng)
        p, _ = _random_prop(rng, 1)
        q, _ = _random_prop(rng, 1)
        a, b, c = sorted(int(v) for v in rng.integers(0, 60, size=3))
        yield tr, p, q, a, b, c


def test_always_is_not_eventually_not():
    for tr, p, _, a, b, _ in _identity_cases(1):
        g = _p(f"G[{a},{b}] ({p})").evaluate_at(tr)
        nfn = _p(f"not F[{a},{b}] not ({p})").evaluate_at(tr)
        np.testing.assert_array_equal(g, nfn)


def test_windows_split():
    for tr, p, _, a, b, c in _identity_cases(2):
        for op, join in (("F", np.logical_or), ("G", np.logical_and)):
            whole = _p(f"{op}[{a},{c}] ({p})").evaluate_at(tr)
            parts = join(
                _p(f"{op}[{a},{b}] ({p})").evaluate_at(tr),
                _p(f"{op}[{b},{c}] ({p})").evaluate_at(tr),
            )
            np.testing.assert_array_equal(whole, parts)


def test_count_splits_and_equals_a_sum_of_indicators():
    for tr, p, _, a, b, c in _identity_cases(3):
        tr = dict(tr, e=_p(p).evaluate_at(tr).astype(float))
        whole = _term(f"count[{a},{c}]({p})", **tr)
        if b < c:
            parts = _term(f"count[{a},{b}]({p}) + count[{b + 1},{c}]({p})", **tr)
            np.testing.assert_array_equal(whole, parts)
        np.testing.assert_array_equal(whole, _term(f"sum[{a},{c}](e)", **tr))
        # count > 0 is F; count == window size is G.
        np.testing.assert_array_equal(whole > 0, _p(f"F[{a},{c}] ({p})").evaluate_at(tr))


def test_until_implies_eventually_and_zero_until_is_q():
    for tr, p, q, _, b, _ in _identity_cases(4):
        until = _p(f"({p}) U[0,{b}] ({q})").evaluate_at(tr)
        assert not np.any(until & ~_p(f"F[0,{b}] ({q})").evaluate_at(tr))
        np.testing.assert_array_equal(
            _p(f"({p}) U[0,0] ({q})").evaluate_at(tr), _p(q).evaluate_at(tr)
        )
        # true U q is F q
        np.testing.assert_array_equal(
            _p(f"true U[0,{b}] ({q})").evaluate_at(tr), _p(f"F[0,{b}] ({q})").evaluate_at(tr)
        )


# ------------------------------------------------------------------ precedence and printing
@pytest.mark.parametrize(
    ("loose", "explicit"),
    [
        ("x > 0 or x > 1 and x > 2", "x > 0 or (x > 1 and x > 2)"),
        ("x > 0 -> x > 1 -> x > 2", "x > 0 -> (x > 1 -> x > 2)"),
        ("x > 0 or x > 1 -> x > 2", "(x > 0 or x > 1) -> x > 2"),
        ("not x > 0 and x > 1", "(not (x > 0)) and x > 1"),
        ("not x > 0 U[0,2] x > 1", "(not x > 0) U[0,2] x > 1"),
        ("F[0,1] x > 0 U[0,2] x > 1", "(F[0,1] x > 0) U[0,2] x > 1"),
        ("x > 0 U[0,1] x > 1 U[0,2] x > 2", "x > 0 U[0,1] (x > 1 U[0,2] x > 2)"),
        ("x > 0 and x > 1 U[0,2] x > 2", "x > 0 and (x > 1 U[0,2] x > 2)"),
        ("G[0,4] not x > 0", "G[0,4] (not (x > 0))"),
        ("G[0,40] x >= 1 and F[0,40] y < 1e-3", "(G[0,40] (x >= 1)) and (F[0,40] (y < 0.001))"),
        ("-x * y < 1 + 2 * 3", "((-x) * y) < (1 + (2 * 3))"),
        ("x - y - 1 > 0", "(x - y) - 1 > 0"),
        ("!x > 0 && y > 0 || x < 0", "((not x > 0) and y > 0) or x < 0"),
    ],
)
def test_precedence(loose, explicit):
    assert _p(loose) == _p(explicit)


@pytest.mark.parametrize(
    ("text", "canonical"),
    [
        ("G[0,40]  mindist>=1 and F[0,40] J<1e-3", "G[0,40] mindist >= 1 and F[0,40] J < 0.001"),
        ("count[20, 40]((J >= 1e-3)) <= 5", "count[20,40](J >= 0.001) <= 5"),
        ("not (J < 1 and J > 0)", "not (J < 1 and J > 0)"),
        ("(J - (VM - CV)) * -(UB + 1) > .5", "(J - (VM - CV)) * -(UB + 1) > 0.5"),
        ("J < 1 -> (J < 2 -> J < 3)", "J < 1 -> J < 2 -> J < 3"),
        ("(J < 1 -> J < 2) -> J < 3", "(J < 1 -> J < 2) -> J < 3"),
        ("J / (VM * CV) < 1.5e-20", "J / (VM * CV) < 1.5e-20"),
    ],
)
def test_canonical_text(text, canonical):
    f = parse(text, GAME_SIGNALS)
    assert str(f) == canonical
    assert parse(canonical, GAME_SIGNALS) == f


def test_signals_and_horizon():
    f = parse("G[0,40] F[0,5] J < 1e-3 and abs(dheading) < 30", GAME_SIGNALS)
    assert f.signals == {"J", "dheading"}
    assert f.horizon == 45
    assert parse("count[20,40](J >= 1e-3) <= 5", GAME_SIGNALS).horizon == 40
    assert parse("J < 1", GAME_SIGNALS).horizon == 0
    # p is read on [t, t + b - 1]: max(5 + 0, 4 + 10)
    assert parse("F[0,10] J < 1 U[2,5] VM < 1", GAME_SIGNALS).horizon == 14
    assert parse("F[0,10] J < 1 U[0,0] VM < 1", GAME_SIGNALS).horizon == 0
    assert parse("true", GAME_SIGNALS).signals == frozenset()


# ------------------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    ("text", "position", "words"),
    [
        ("G[0,40 mindist >= 1", 6, "expected ']'"),
        ("", 0, "empty property"),
        ("   ", 0, "empty property"),
        ("foo < 1", 0, "unknown signal 'foo'"),
        ("J < 1 and Mindist > 2", 10, "did you mean 'mindist'"),
        ("F[5,3] J < 1", 2, "reversed window [5,3]"),
        ("F[-1,3] J < 1", 2, "negative window bound '-1'"),
        ("F[0.5,3] J < 1", 2, "'0.5' is not an integer"),
        ("F[0,1e2] J < 1", 4, "'1e2' is not an integer"),
        ("F[0 3] J < 1", 3, "expected ','"),
        ("F[,3] J < 1", 2, "expected a window bound"),
        ("F J < 1", 1, "expected '['"),
        ("count(J < 1) > 0", 5, "expected '['"),
        ("J >=", 4, "missing operand"),
        ("J < 1 and", 9, "missing operand"),
        ("and J < 1", 0, "missing operand"),
        ("G[0,4]", 6, "missing operand"),
        ("J < (1 +", 8, "missing operand"),
        ("(J < 1", 6, "unbalanced parentheses"),
        ("((J < 1) and J > 0", 18, "unbalanced parentheses"),
        ("J < 1)", 5, "no matching '('"),
        ("abs(J < 1", 9, "expected ')'"),
        ("J < 1 J", 6, "unexpected 'J'"),
        ("J < 1 2", 6, "unexpected '2'"),
        ("J + 1", 0, "must be a proposition, not a term"),
        ("(J)", 0, "must be a proposition, not a term"),
        ("G[0,40] mindist", 8, "expected a proposition"),
        ("J < 1 and VM", 10, "expected a proposition after 'and'"),
        ("not J", 4, "expected a proposition after 'not'"),
        ("count[0,4](J) > 1", 11, "expected a proposition inside"),
        ("sum[0,4](J < 1) > 1", 9, "expected a term"),
        ("(J < 1) + 1 > 0", 0, "expected a term"),
        ("abs(J < 1) > 0", 4, "expected a term"),
        ("true < 1", 0, "expected a term"),
        ("0 < J < 1", 6, "comparisons do not chain"),
        ("min(J) < 1", 0, "'min' takes 2 arguments, got 1"),
        ("abs(J, VM) < 1", 0, "'abs' takes 1 argument, got 2"),
        ("J = 1", 2, "'=' "),
        ("J < 1 & J > 0", 6, "'&'"),
        ("J < 1e", 4, "malformed number '1e'"),
        ("J < 2x", 4, "malformed number '2x'"),
        ("J < 1.5.2", 4, "malformed number '1.5.2'"),
        ("J < 1e999", 4, "too large"),
    ],
)
def test_parse_errors(text, position, words):
    with pytest.raises(PropertyError) as info:
        parse(text, GAME_SIGNALS)
    err = info.value
    assert err.position == position, str(err)
    assert words in str(err)
    head, shown, caret = str(err).split("\n")
    assert head.startswith(f"property '{text}': ")
    assert f"at position {position}" in head
    assert shown == "    " + "".join(" " if c.isspace() else c for c in text)
    assert caret == " " * (4 + position) + "^"


def test_unknown_signal_lists_the_allowed_ones():
    with pytest.raises(PropertyError, match="allowed: J, VM, mindist"):
        parse("G[0,4] speed > 1", ["J", "VM", "mindist"])


def test_error_example_from_the_issue():
    with pytest.raises(PropertyError) as info:
        parse("G[0,40 mindist >= 1", GAME_SIGNALS)
    assert str(info.value).startswith("property 'G[0,40 mindist >= 1': expected ']' at position 6")


def test_property_error_is_a_value_error_and_pickles():
    with pytest.raises(ValueError):
        parse("J <", GAME_SIGNALS)
    err = PropertyError("J <", 3, "missing operand", "found end of text")
    back = pickle.loads(pickle.dumps(err))
    assert (back.position, back.text, str(back)) == (3, "J <", str(err))


def test_names_are_case_sensitive_and_keywords_are_reserved():
    assert parse("f < 1", ["f"]).signals == {"f"}
    with pytest.raises(PropertyError, match="unknown signal 'j'"):
        parse("j < 1", GAME_SIGNALS)
    with pytest.raises(ValueError, match="keywords"):
        parse("F < 1", ["F"])
    with pytest.raises(ValueError, match="identifiers"):
        parse("x < 1", ["x-y"])
    with pytest.raises(TypeError, match="text"):
        parse(None, GAME_SIGNALS)  # type: ignore[arg-type]


# ------------------------------------------------------------------------- trace checks
@pytest.mark.parametrize(
    ("trace", "words"),
    [
        ({"x": np.ones(3)}, "lacks the signal(s) J"),
        ({"J": np.ones((3, 1))}, "must be 1-D"),
        ({"J": np.ones(3), "x": np.ones(4)}, "one length"),
        ({"J": np.ones(0)}, "at least one time step"),
        ({"J": np.array(["a", "b"])}, "real numbers"),
        ({"J": np.ones(3) + 1j}, "real numbers"),
    ],
)
def test_trace_validation(trace, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        parse("J < 1", ["J"]).evaluate(trace)


def test_trace_must_be_a_mapping():
    with pytest.raises(TypeError, match="mapping"):
        parse("J < 1", ["J"]).evaluate([1.0, 2.0])  # type: ignore[arg-type]


def test_formula_is_frozen_hashable_and_holds_a_proposition():
    f = parse("J < 1", ["J"])
    assert {f: 1}[parse("J<1", ["J"])] == 1
    with pytest.raises(AttributeError):
        f.root = None  # type: ignore[misc]
    with pytest.raises(ValueError, match="proposition"):
        Formula(properties.Signal("J"))
