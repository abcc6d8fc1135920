"""Bounded temporal properties over one game's finite trace: parse, print, evaluate.

A property is a formula of bounded temporal logic over the per-step signals of one
game (``J``, ``mindist``, ``dheading``, ...), judged once per game, so a sample of games
is a sample of Bernoulli trials (``docs/smc.md``, "Properties over traces", has the
grammar, the semantics and the UPPAAL/PRISM equivalents). A trace is a mapping
``{signal: ndarray of shape (n,)}``, time steps ``t = 0 .. n-1``.

Semantics, in brief (the docs have the full table):

- ``F[a,b] p`` at ``t``: ``p`` at some ``t'`` in ``[t+a, t+b]``; ``G[a,b] p``: at all;
  ``p U[a,b] q``: ``q`` at some ``t'`` in ``[t+a, t+b]`` and ``p`` at every ``t''`` in
  ``[t, t')`` (PRISM's interval until: ``p`` is required from ``t``, not from ``t+a``).
- Windows are clipped to the trace, ``[0, n-1]``: over an empty window ``F`` is false,
  ``G`` true, ``count`` and ``sum`` are 0, ``max``/``min``/``mean`` NaN. So
  ``G[a,b] p == not F[a,b] not p`` on every trace.
- NaN: arithmetic propagates it (IEEE); every comparison with a NaN side is false,
  ``!=`` included (``not (x == y)`` is IEEE's ``!=``).
- A property is evaluated at ``t = 0`` and must be a proposition.

Examples
--------
>>> import numpy as np
>>> f = parse("F[0,40] J < 0.001", signals=["J", "mindist"])
>>> f.evaluate({"J": np.array([0.5, 0.01, 0.0005]), "mindist": np.ones(3)})
True
>>> str(parse("G[0,40] (mindist >= 1) and F[0,40] J<1e-3", signals=["J", "mindist"]))
'G[0,40] mindist >= 1 and F[0,40] J < 0.001'
>>> parse("G[0,40] F[0,5] J < 1", signals=["J"]).horizon
45
"""

from __future__ import annotations

import difflib
import math
import operator
import re
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from typing import ClassVar, NamedTuple, NoReturn

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray

__all__ = ["KEYWORDS", "Formula", "Node", "PropertyError", "parse"]

#: Words of the language; no signal may be named by one. Case-sensitive (``f`` is free).
KEYWORDS = frozenset(
    {"not", "and", "or", "true", "false", "F", "G", "U"}
    | {"abs", "min", "max", "count", "sum", "mean"}
)

_AGGREGATES = ("count", "sum", "max", "min", "mean")
_FUNCTION_ARITY = {"abs": 1, "min": 2, "max": 2}
_COMPARISONS: dict[str, Callable[[NDArray, NDArray], NDArray]] = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
    "==": operator.eq,
    "!=": operator.ne,
}
_ARITHMETIC: dict[str, Callable[[NDArray, NDArray], NDArray]] = {
    "+": operator.add,
    "-": operator.sub,
    "*": operator.mul,
    "/": operator.truediv,
}

# Binding strength, low to high; a child printed where a stronger one is needed gets
# parentheses. The parser's levels are the same, one function each.
_IMPLIES, _OR, _AND, _UNTIL, _PREFIX, _CMP, _ADD, _MUL, _NEG, _ATOM = range(1, 11)


# ------------------------------------------------------------------------------- errors
_INDENT = "    "


class PropertyError(ValueError):
    """A property's text does not parse.

    Parameters
    ----------
    text : str
        The property as typed.
    position : int
        0-based character offset of the problem in ``text``.
    reason : str
        What is wrong, e.g. ``"expected ']'"``.
    hint : str, optional
        More detail, shown after the position (what was found, the allowed names).

    The message names the problem, then shows the text on a line of its own with a
    caret under ``position`` (so the caret lines up whatever prefix a command-line
    parser puts before the first line)::

        property 'G[0,40 mindist >= 1': expected ']' at position 6 (found 'mindist')
            G[0,40 mindist >= 1
                  ^
    """

    def __init__(self, text: str, position: int, reason: str, hint: str = "") -> None:
        self.text = text
        self.position = position
        self.reason = reason
        self.hint = hint
        # One display column per character, so the caret lines up under tabs/newlines.
        shown = "".join(" " if c.isspace() else c for c in text)
        head = f"property '{shown}': {reason} at position {position}"
        if hint:
            head += f" ({hint})"
        caret = " " * (len(_INDENT) + position) + "^"
        super().__init__(f"{head}\n{_INDENT}{shown}\n{caret}")

    def __reduce__(self):  # keeps the fields across pickling (process pools)
        return (type(self), (self.text, self.position, self.reason, self.hint))


# --------------------------------------------------------------------------- evaluation
class _Trace(NamedTuple):
    """A validated trace: float64 arrays of one length ``n``."""

    arrays: dict[str, NDArray[np.float64]]
    n: int

    def head(self, m: int) -> _Trace:
        """The first ``m`` steps (``m <= n``)."""
        return _Trace({k: v[:m] for k, v in self.arrays.items()}, m)


def _check_trace(trace: Mapping[str, ArrayLike], needed: frozenset[str]) -> _Trace:
    """Validate ``trace`` (every array 1-D, real, one length ``>= 1``; ``needed`` present)."""
    if not isinstance(trace, Mapping):
        raise TypeError(f"trace must be a mapping of signal name to array, got {type(trace)}")
    missing = sorted(needed.difference(trace.keys()))
    if missing:
        raise ValueError(
            f"trace lacks the signal(s) {', '.join(missing)} used by the property; "
            f"it has {', '.join(sorted(map(str, trace))) or 'none'}"
        )
    arrays: dict[str, NDArray[np.float64]] = {}
    n: int | None = None
    for name, values in trace.items():
        arr = np.asarray(values)
        if arr.ndim != 1:
            raise ValueError(f"trace[{name!r}] must be 1-D, shape (n,), got shape {arr.shape}")
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"trace[{name!r}] must hold real numbers, got dtype {arr.dtype}")
        if n is None:
            n = arr.shape[0]
        elif arr.shape[0] != n:
            raise ValueError(
                f"trace signals must all have one length: trace[{name!r}] has "
                f"{arr.shape[0]}, another has {n}"
            )
        if name in needed:
            arrays[name] = arr.astype(np.float64, copy=False)
    if not n:
        raise ValueError("trace must have at least one time step (length >= 1)")
    return _Trace(arrays, n)


def _limits(n: int, a: int, b: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Each ``t``'s window ``[t+a, t+b]`` clipped to ``[0, n-1]``: ``(lo, hi)``, shape (n,).

    Empty where ``lo > hi``. Bounds are capped at ``n`` first so that huge windows
    do not overflow int64.
    """
    t = np.arange(n, dtype=np.int64)
    return t + min(a, n), np.minimum(t + min(b, n), n - 1)


def _count(p: NDArray[np.bool_], lo: NDArray[np.int64], hi: NDArray[np.int64]) -> NDArray:
    """Number of ``t'`` in ``[lo, hi]`` with ``p[t']`` (0 where empty), by a cumulative sum."""
    n = p.shape[0]
    c = np.concatenate(([0], np.cumsum(p, dtype=np.int64)))
    inside = c[np.minimum(hi + 1, n)] - c[np.minimum(lo, n)]
    return np.where(lo <= hi, inside, 0)


def _windows(x: NDArray[np.float64], a: int, b: int, fill: float) -> NDArray[np.float64]:
    """Window ``[t+a, t+b]`` of ``x`` for every ``t``, shape (n, w), past the end ``fill``.

    ``w = min(b, n-1) - a + 1`` columns (a read-only view); ``a <= n-1`` is required.
    Sliding windows rather than cumulative sums: exact for NaN and inf values, and no
    cancellation between large partial sums.
    """
    n = x.shape[0]
    w = min(b, n - 1) - a + 1
    padded = np.concatenate((x[a:], np.full(a + w - 1, fill)))
    return sliding_window_view(padded, w)


def _eventually(p: NDArray[np.bool_], a: int, b: int) -> NDArray[np.bool_]:
    lo, hi = _limits(p.shape[0], a, b)
    return _count(p, lo, hi) > 0


def _until(p: NDArray[np.bool_], q: NDArray[np.bool_], a: int, b: int) -> NDArray[np.bool_]:
    """``p U[a,b] q`` at every ``t``: ``q`` at some ``t'`` in the window, ``p`` on ``[t, t')``."""
    n = p.shape[0]
    lo, hi = _limits(n, a, b)
    # First t'' >= t where p fails (n if none): q may be met at the latest there.
    fails = np.where(p, n, np.arange(n))
    first_fail = np.minimum.accumulate(fails[::-1])[::-1]
    return _count(q, lo, np.minimum(hi, first_fail)) > 0


def _aggregate(op: str, x: NDArray[np.float64], a: int, b: int) -> NDArray[np.float64]:
    """``sum``, ``max``, ``min`` or ``mean`` of ``x`` over each ``t``'s clipped window."""
    n = x.shape[0]
    lo, hi = _limits(n, a, b)
    size = np.maximum(hi - lo + 1, 0)
    if a >= n:  # every window is empty
        return np.zeros(n) if op == "sum" else np.full(n, np.nan)
    if op in ("sum", "mean"):
        total = _windows(x, a, b, 0.0).sum(axis=1)
        if op == "sum":
            return total
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(size > 0, total / np.maximum(size, 1), np.nan)
    fill = -np.inf if op == "max" else np.inf
    reduce = np.max if op == "max" else np.min
    return np.where(size > 0, reduce(_windows(x, a, b, fill), axis=1), np.nan)


# ---------------------------------------------------------------------------------- AST
def _number_text(value: float) -> str:
    """A float as the shortest text that reads back equal (``1``, ``0.001``, ``1e-20``)."""
    if value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


class Node:
    """A node of a property's syntax tree (frozen, hashable, compared by structure).

    ``is_prop`` tells a proposition (boolean per time step) from a term (a float per
    time step); :meth:`values` computes the node at every ``t`` of a validated trace.
    """

    is_prop: ClassVar[bool]
    precedence: ClassVar[int] = _ATOM

    def children(self) -> tuple[Node, ...]:
        return ()

    def values(self, tr: _Trace) -> NDArray:
        """Value at every ``t = 0 .. n-1``: bool (proposition) or float64 (term), shape (n,)."""
        raise NotImplementedError

    def reach(self) -> int:
        """The largest ``t`` this node looks at when evaluated at ``t = 0``."""
        return max((c.reach() for c in self.children()), default=0)

    def signals(self) -> frozenset[str]:
        return frozenset().union(*(c.signals() for c in self.children()))

    def text(self) -> str:
        """The canonical text, with only the parentheses the precedences need."""
        raise NotImplementedError

    def __str__(self) -> str:
        return self.text()


def _wrap(node: Node, at_least: int) -> str:
    s = node.text()
    return f"({s})" if node.precedence < at_least else s


@dataclass(frozen=True)
class Num(Node):
    value: float
    is_prop: ClassVar[bool] = False

    def values(self, tr: _Trace) -> NDArray:
        return np.full(tr.n, self.value)

    def text(self) -> str:
        return _number_text(self.value)


@dataclass(frozen=True)
class Signal(Node):
    name: str
    is_prop: ClassVar[bool] = False

    def values(self, tr: _Trace) -> NDArray:
        return tr.arrays[self.name]

    def signals(self) -> frozenset[str]:
        return frozenset((self.name,))

    def text(self) -> str:
        return self.name


@dataclass(frozen=True)
class Neg(Node):
    operand: Node
    is_prop: ClassVar[bool] = False
    precedence: ClassVar[int] = _NEG

    def children(self) -> tuple[Node, ...]:
        return (self.operand,)

    def values(self, tr: _Trace) -> NDArray:
        return -self.operand.values(tr)

    def text(self) -> str:
        return "-" + _wrap(self.operand, _NEG)


@dataclass(frozen=True)
class Arith(Node):
    op: str  # + - * /
    left: Node
    right: Node
    is_prop: ClassVar[bool] = False

    @property
    def precedence(self) -> int:  # type: ignore[override]
        return _ADD if self.op in "+-" else _MUL

    def children(self) -> tuple[Node, ...]:
        return (self.left, self.right)

    def values(self, tr: _Trace) -> NDArray:
        with np.errstate(all="ignore"):  # IEEE: x/0 = +-inf, 0/0 = NaN
            return _ARITHMETIC[self.op](self.left.values(tr), self.right.values(tr))

    def text(self) -> str:
        p = self.precedence
        return f"{_wrap(self.left, p)} {self.op} {_wrap(self.right, p + 1)}"


@dataclass(frozen=True)
class Call(Node):
    func: str  # abs, min, max
    args: tuple[Node, ...]
    is_prop: ClassVar[bool] = False

    def children(self) -> tuple[Node, ...]:
        return self.args

    def values(self, tr: _Trace) -> NDArray:
        vals = [a.values(tr) for a in self.args]
        if self.func == "abs":
            return np.abs(vals[0])
        return (np.minimum if self.func == "min" else np.maximum)(*vals)

    def text(self) -> str:
        return f"{self.func}({', '.join(a.text() for a in self.args)})"


@dataclass(frozen=True)
class Aggregate(Node):
    op: str  # count, sum, max, min, mean
    a: int
    b: int
    operand: Node
    is_prop: ClassVar[bool] = False

    def children(self) -> tuple[Node, ...]:
        return (self.operand,)

    def values(self, tr: _Trace) -> NDArray:
        inner = self.operand.values(tr)
        if self.op == "count":
            lo, hi = _limits(tr.n, self.a, self.b)
            return _count(inner, lo, hi).astype(np.float64)
        return _aggregate(self.op, inner, self.a, self.b)

    def reach(self) -> int:
        return self.b + self.operand.reach()

    def text(self) -> str:
        return f"{self.op}[{self.a},{self.b}]({self.operand.text()})"


@dataclass(frozen=True)
class Compare(Node):
    op: str  # < <= > >= == !=
    left: Node
    right: Node
    is_prop: ClassVar[bool] = True
    precedence: ClassVar[int] = _CMP

    def children(self) -> tuple[Node, ...]:
        return (self.left, self.right)

    def values(self, tr: _Trace) -> NDArray:
        x, y = self.left.values(tr), self.right.values(tr)
        with np.errstate(invalid="ignore"):
            out = _COMPARISONS[self.op](x, y)
        if self.op == "!=":  # no claim about a NaN holds, != included
            out &= ~(np.isnan(x) | np.isnan(y))
        return out

    def text(self) -> str:
        return f"{_wrap(self.left, _ADD)} {self.op} {_wrap(self.right, _ADD)}"


@dataclass(frozen=True)
class Truth(Node):
    value: bool
    is_prop: ClassVar[bool] = True

    def values(self, tr: _Trace) -> NDArray:
        return np.full(tr.n, self.value)

    def text(self) -> str:
        return "true" if self.value else "false"


@dataclass(frozen=True)
class Not(Node):
    operand: Node
    is_prop: ClassVar[bool] = True
    precedence: ClassVar[int] = _PREFIX

    def children(self) -> tuple[Node, ...]:
        return (self.operand,)

    def values(self, tr: _Trace) -> NDArray:
        return ~self.operand.values(tr)

    def text(self) -> str:
        return "not " + _wrap(self.operand, _PREFIX)


@dataclass(frozen=True)
class BoolOp(Node):
    op: str  # and, or, ->
    left: Node
    right: Node
    is_prop: ClassVar[bool] = True

    @property
    def precedence(self) -> int:  # type: ignore[override]
        return {"and": _AND, "or": _OR, "->": _IMPLIES}[self.op]

    def children(self) -> tuple[Node, ...]:
        return (self.left, self.right)

    def values(self, tr: _Trace) -> NDArray:
        x, y = self.left.values(tr), self.right.values(tr)
        if self.op == "and":
            return x & y
        if self.op == "or":
            return x | y
        return ~x | y

    def text(self) -> str:
        p = self.precedence
        # and/or associate to the left, -> to the right.
        lp, rp = (p + 1, p) if self.op == "->" else (p, p + 1)
        return f"{_wrap(self.left, lp)} {self.op} {_wrap(self.right, rp)}"


@dataclass(frozen=True)
class _Bounded(Node):
    """``F[a,b] p`` and ``G[a,b] p``: one operand over the window ``[t+a, t+b]``."""

    a: int
    b: int
    operand: Node
    is_prop: ClassVar[bool] = True
    precedence: ClassVar[int] = _PREFIX
    symbol: ClassVar[str] = ""

    def children(self) -> tuple[Node, ...]:
        return (self.operand,)

    def reach(self) -> int:
        return self.b + self.operand.reach()

    def text(self) -> str:
        return f"{self.symbol}[{self.a},{self.b}] {_wrap(self.operand, _PREFIX)}"


@dataclass(frozen=True)
class Eventually(_Bounded):
    symbol: ClassVar[str] = "F"

    def values(self, tr: _Trace) -> NDArray:
        return _eventually(self.operand.values(tr), self.a, self.b)


@dataclass(frozen=True)
class Always(_Bounded):
    symbol: ClassVar[str] = "G"

    def values(self, tr: _Trace) -> NDArray:
        # Defined as not F not, so the duality holds on clipped windows by construction.
        return ~_eventually(~self.operand.values(tr), self.a, self.b)


@dataclass(frozen=True)
class Until(Node):
    a: int
    b: int
    left: Node
    right: Node
    is_prop: ClassVar[bool] = True
    precedence: ClassVar[int] = _UNTIL

    def children(self) -> tuple[Node, ...]:
        return (self.left, self.right)

    def values(self, tr: _Trace) -> NDArray:
        return _until(self.left.values(tr), self.right.values(tr), self.a, self.b)

    def reach(self) -> int:
        # p is read on [t, t'), at most up to t + b - 1.
        if self.b == 0:
            return self.right.reach()
        return max(self.b + self.right.reach(), self.b - 1 + self.left.reach())

    def text(self) -> str:
        return f"{_wrap(self.left, _PREFIX)} U[{self.a},{self.b}] {_wrap(self.right, _UNTIL)}"


# ------------------------------------------------------------------------------ formula
@dataclass(frozen=True)
class Formula:
    """A parsed property: a proposition over a trace, evaluated at ``t = 0``.

    Frozen and hashable; two formulas are equal when their syntax trees are, and
    ``parse(str(f), signals) == f``. Build one with :func:`parse`.

    Parameters
    ----------
    root : Node
        The syntax tree; must be a proposition.
    """

    root: Node

    def __post_init__(self) -> None:
        if not isinstance(self.root, Node) or not self.root.is_prop:
            raise ValueError(f"root must be a proposition node, got {self.root!r}")

    @property
    def signals(self) -> frozenset[str]:
        """The signal names the formula reads."""
        return self.root.signals()

    @property
    def horizon(self) -> int:
        """The last time index the formula can look at from ``t = 0``.

        ``G[0,40] F[0,5] p`` has horizon 45; a trace of ``horizon + 1`` steps or more is
        never clipped.
        """
        return self.root.reach()

    def evaluate_at(self, trace: Mapping[str, ArrayLike]) -> NDArray[np.bool_]:
        """The formula's truth at every time step.

        Parameters
        ----------
        trace : Mapping[str, array_like]
            ``{signal: values}``, each 1-D of one length ``n >= 1`` (``t = 0 .. n-1``),
            real (bool and int arrays are read as floats); must hold every signal in
            :attr:`signals`.

        Returns
        -------
        ndarray of bool, shape (n,)
            Entry ``t``: the formula evaluated at ``t``, windows clipped to ``[0, n-1]``.

        Raises
        ------
        ValueError
            A used signal is missing, or an array is not 1-D, not real, or of another
            length.
        """
        return self.root.values(_check_trace(trace, self.signals))

    def evaluate(self, trace: Mapping[str, ArrayLike]) -> bool:
        """The formula's truth at ``t = 0`` (the property's verdict on one game).

        Same input and errors as :meth:`evaluate_at`; reads only the first
        ``horizon + 1`` steps, which gives the same value.
        """
        tr = _check_trace(trace, self.signals)
        return bool(self.root.values(tr.head(min(tr.n, self.horizon + 1)))[0])

    def __str__(self) -> str:
        return self.root.text()

    def __repr__(self) -> str:
        return f"Formula({self.root.text()!r})"


# -------------------------------------------------------------------------------- lexer
class _Token(NamedTuple):
    kind: str  # "num", "name", "op" or "end"
    text: str
    start: int
    end: int


_TOKEN = re.compile(
    r"(?P<space>\s+)"
    r"|(?P<num>(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op>->|<=|>=|==|!=|&&|\|\||[-+*/()\[\],<>!])"
)
_LONE = {"=": "use '==' to compare", "&": "use 'and' or '&&'", "|": "use 'or' or '||'"}


def _tokens(text: str) -> list[_Token]:
    out: list[_Token] = []
    pos = 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            ch = text[pos]
            raise PropertyError(text, pos, f"unexpected character {ch!r}", _LONE.get(ch, ""))
        kind = m.lastgroup
        assert kind is not None
        if kind == "num":
            # "1e", "2x", "1.5.3": a number running into letters or another point.
            if m.end() < len(text) and (text[m.end()].isalnum() or text[m.end()] in "._"):
                stop = m.end()
                while stop < len(text) and (text[stop].isalnum() or text[stop] in "._"):
                    stop += 1
                raise PropertyError(text, pos, f"malformed number '{text[pos:stop]}'")
            if math.isinf(float(m.group())):
                raise PropertyError(text, pos, f"number '{m.group()}' is too large")
        if kind != "space":
            out.append(_Token(kind, m.group(), pos, m.end()))
        pos = m.end()
    out.append(_Token("end", "", len(text), len(text)))
    return out


def _shown(tok: _Token) -> str:
    return "end of text" if tok.kind == "end" else f"'{tok.text}'"


# ------------------------------------------------------------------------------- parser
class _Parser:
    """Recursive descent, one method per precedence level (low to high).

    Every method returns ``(node, start)``, the node and the offset of its first
    character, for error messages. Levels are not typed: a proposition and a term can
    both come out of parentheses, and each operator checks its operands' kinds.
    """

    def __init__(self, text: str, signals: frozenset[str]) -> None:
        self.text = text
        self.signals = signals
        self.toks = _tokens(text)
        self.i = 0

    # ---- tokens
    def peek(self, k: int = 0) -> _Token:
        return self.toks[min(self.i + k, len(self.toks) - 1)]

    def advance(self) -> _Token:
        tok = self.toks[self.i]
        self.i += 1
        return tok

    def gap(self) -> int:
        """Where a missing piece belongs: just after the last token read."""
        return self.toks[self.i - 1].end if self.i else 0

    def at(self, *texts: str) -> bool:
        tok = self.peek()
        return tok.kind in ("op", "name") and tok.text in texts

    def fail(self, position: int, reason: str, hint: str = "") -> NoReturn:
        raise PropertyError(self.text, position, reason, hint)

    def expect(self, op: str, why: str = "") -> _Token:
        if not self.at(op):
            found = f"found {_shown(self.peek())}"
            self.fail(self.gap(), f"expected '{op}'{why}", found)
        return self.advance()

    # ---- kinds
    def need_prop(self, node: Node, start: int, where: str) -> None:
        if not node.is_prop:
            self.fail(
                start,
                f"expected a proposition {where}, found the term '{node}'",
                f"compare it, e.g. '{_wrap(node, _ADD)} >= 1'",
            )

    def need_term(self, node: Node, start: int, where: str) -> None:
        if node.is_prop:
            self.fail(start, f"expected a term (a number) {where}, found the proposition '{node}'")

    # ---- levels
    def formula(self) -> Formula:
        node, start = self.implies()
        tok = self.peek()
        if tok.kind != "end":
            if tok.text == ")":
                self.fail(tok.start, "unexpected ')' with no matching '('")
            self.fail(tok.start, f"unexpected {_shown(tok)} after a complete expression")
        if not node.is_prop:
            self.fail(
                start,
                "a property must be a proposition, not a term",
                f"compare it, e.g. '{_wrap(node, _ADD)} >= 1'",
            )
        return Formula(node)

    def implies(self) -> tuple[Node, int]:
        left, start = self.disjunction()
        if not self.at("->"):
            return left, start
        self.need_prop(left, start, "before '->'")
        self.advance()
        right, rstart = self.implies()
        self.need_prop(right, rstart, "after '->'")
        return BoolOp("->", left, right), start

    def _chain(self, words: tuple[str, ...], op: str, sub) -> tuple[Node, int]:
        left, start = sub()
        while self.at(*words):
            word = self.advance().text
            self.need_prop(left, start, f"before '{word}'")
            right, rstart = sub()
            self.need_prop(right, rstart, f"after '{word}'")
            left = BoolOp(op, left, right)
        return left, start

    def disjunction(self) -> tuple[Node, int]:
        return self._chain(("or", "||"), "or", self.conjunction)

    def conjunction(self) -> tuple[Node, int]:
        return self._chain(("and", "&&"), "and", self.until)

    def until(self) -> tuple[Node, int]:
        left, start = self.prefix()
        if not self.at("U"):
            return left, start
        self.need_prop(left, start, "before 'U'")
        self.advance()
        a, b = self.window("U")
        right, rstart = self.until()  # right-associative
        self.need_prop(right, rstart, "after 'U'")
        return Until(a, b, left, right), start

    def prefix(self) -> tuple[Node, int]:
        tok = self.peek()
        if self.at("not", "!"):
            self.advance()
            operand, ostart = self.prefix()
            self.need_prop(operand, ostart, f"after '{tok.text}'")
            return Not(operand), tok.start
        if self.at("F", "G"):
            self.advance()
            a, b = self.window(tok.text)
            operand, ostart = self.prefix()
            self.need_prop(operand, ostart, f"after '{tok.text}[{a},{b}]'")
            node = Eventually(a, b, operand) if tok.text == "F" else Always(a, b, operand)
            return node, tok.start
        return self.comparison()

    def comparison(self) -> tuple[Node, int]:
        left, start = self.additive()
        if not self.at(*_COMPARISONS):
            return left, start
        op = self.advance().text
        self.need_term(left, start, f"before '{op}'")
        right, rstart = self.additive()
        self.need_term(right, rstart, f"after '{op}'")
        if self.at(*_COMPARISONS):
            self.fail(self.peek().start, "comparisons do not chain", "write 'a < x and x < b'")
        return Compare(op, left, right), start

    def _arith(self, ops: tuple[str, ...], sub) -> tuple[Node, int]:
        left, start = sub()
        while self.at(*ops):
            op = self.advance().text
            self.need_term(left, start, f"before '{op}'")
            right, rstart = sub()
            self.need_term(right, rstart, f"after '{op}'")
            left = Arith(op, left, right)
        return left, start

    def additive(self) -> tuple[Node, int]:
        return self._arith(("+", "-"), self.multiplicative)

    def multiplicative(self) -> tuple[Node, int]:
        return self._arith(("*", "/"), self.negation)

    def negation(self) -> tuple[Node, int]:
        if not self.at("-"):
            return self.primary()
        start = self.advance().start
        operand, ostart = self.negation()
        self.need_term(operand, ostart, "after unary '-'")
        return Neg(operand), start

    def primary(self) -> tuple[Node, int]:
        tok = self.peek()
        if tok.kind == "num":
            self.advance()
            return Num(float(tok.text)), tok.start
        if tok.kind == "op" and tok.text == "(":
            self.advance()
            inner, _ = self.implies()
            if not self.at(")"):
                self.fail(
                    self.gap(),
                    "unbalanced parentheses: expected ')'",
                    f"the '(' at position {tok.start} is not closed; found {_shown(self.peek())}",
                )
            self.advance()
            return inner, tok.start
        if tok.kind == "name":
            if tok.text in ("true", "false"):
                self.advance()
                return Truth(tok.text == "true"), tok.start
            if tok.text in _AGGREGATES and self.peek(1).text == "[":
                return self.aggregate()
            if tok.text in _FUNCTION_ARITY:
                return self.call()
            if tok.text in _AGGREGATES:
                self.advance()
                self.fail(self.gap(), f"expected '[' after '{tok.text}' (a window [a,b])")
            if tok.text not in KEYWORDS:
                self.advance()
                if tok.text not in self.signals:
                    self.unknown_signal(tok)
                return Signal(tok.text), tok.start
        self.fail(self.gap(), "missing operand", f"found {_shown(tok)}")

    def unknown_signal(self, tok: _Token) -> NoReturn:
        allowed = sorted(self.signals)
        hint = "allowed: " + (", ".join(allowed) or "none")
        lowered = {s.lower(): s for s in allowed}
        close = difflib.get_close_matches(tok.text.lower(), list(lowered), n=1)
        if close:
            hint += f"; did you mean '{lowered[close[0]]}'?"
        self.fail(tok.start, f"unknown signal '{tok.text}'", hint)

    def call(self) -> tuple[Node, int]:
        tok = self.advance()
        self.expect("(", f" after '{tok.text}'")
        args: list[tuple[Node, int]] = [self.implies()]
        while self.at(","):
            self.advance()
            args.append(self.implies())
        self.expect(")", f" to close '{tok.text}('")
        arity = _FUNCTION_ARITY[tok.text]
        if len(args) != arity:
            self.fail(
                tok.start,
                f"'{tok.text}' takes {arity} argument{'s' * (arity > 1)}, got {len(args)}",
            )
        for node, start in args:
            self.need_term(node, start, f"as an argument of '{tok.text}'")
        return Call(tok.text, tuple(node for node, _ in args)), tok.start

    def aggregate(self) -> tuple[Node, int]:
        tok = self.advance()
        a, b = self.window(tok.text)
        self.expect("(", f" after '{tok.text}[{a},{b}]'")
        inner, istart = self.implies()
        self.expect(")", f" to close '{tok.text}[{a},{b}]('")
        where = f"inside '{tok.text}[{a},{b}](...)'"
        if tok.text == "count":
            self.need_prop(inner, istart, where)
        else:
            self.need_term(inner, istart, where)
        return Aggregate(tok.text, a, b, inner), tok.start

    def window(self, owner: str) -> tuple[int, int]:
        """``[a, b]`` with integers ``0 <= a <= b``, after ``F``, ``G``, ``U`` or an aggregate."""
        self.expect("[", f" after '{owner}' (a window [a,b] of integers)")
        a, a_pos = self.bound()
        self.expect(",", " between the window's bounds")
        b, _ = self.bound()
        self.expect("]", "")
        if a > b:
            self.fail(a_pos, f"reversed window [{a},{b}]", "need a <= b")
        return a, b

    def bound(self) -> tuple[int, int]:
        tok = self.peek()
        if tok.kind == "op" and tok.text == "-" and self.peek(1).kind == "num":
            self.fail(
                tok.start,
                f"negative window bound '-{self.peek(1).text}'",
                "window bounds are integers >= 0",
            )
        if tok.kind != "num":
            self.fail(
                self.gap(), "expected a window bound (an integer >= 0)", f"found {_shown(tok)}"
            )
        if not tok.text.isdigit():
            self.fail(tok.start, f"window bound '{tok.text}' is not an integer")
        self.advance()
        return int(tok.text), tok.start


def parse(text: str, signals: Collection[str]) -> Formula:
    """Parse a bounded temporal property.

    Parameters
    ----------
    text : str
        The property, e.g. ``"G[0,40] mindist >= 1 and F[0,40] J < 1e-3"``; grammar in
        ``docs/smc.md``, "Properties over traces".
    signals : Collection[str]
        The signal names the property may use (case-sensitive); each an identifier
        that is not one of :data:`KEYWORDS`.

    Returns
    -------
    Formula
        The frozen syntax tree; ``str()`` of it is the canonical text.

    Raises
    ------
    PropertyError
        The text does not parse: ``.position`` is the offending offset, the message
        quotes the text with a caret under it.
    ValueError
        ``signals`` holds a name that is not an identifier, or a keyword.
    TypeError
        ``text`` is not a string.
    """
    if not isinstance(text, str):
        raise TypeError(f"text must be a string, got {type(text).__name__}")
    names = frozenset(signals)
    for name in names:
        if not isinstance(name, str) or not name.isidentifier() or not name.isascii():
            raise ValueError(f"signals must be ASCII identifiers, got {name!r}")
        if name in KEYWORDS:
            raise ValueError(f"signals must not be keywords of the language, got {name!r}")
    if not text.strip():
        raise PropertyError(text, 0, "empty property", "write e.g. 'F[0,40] J < 0.001'")
    return _Parser(text, names).formula()
