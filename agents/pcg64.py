"""Uniform doubles from NumPy's ``PCG64`` generator, bit for bit, inside compiled code.

The particle swarm draws about a hundred uniforms per particle and iteration. NumPy's
``Generator.random`` (and numba's version of it) computes them one at a time, each step
of the generator waiting for the previous one. Here four steps run side by side: the
128-bit state is advanced with ``s -> a s + c`` (mod 2**128) by four at a time, from
four consecutive starting states, so the four chains are independent. Each state is
turned into a double exactly as NumPy does it (``pcg64.h``): the 64-bit XSL-RR output,
the top 53 bits of it, times ``2**-53``. The numbers and the final state are the ones
``Generator.random`` would give.

Other bit generators are not sped up: :func:`state_words` returns an empty array for
them and the callers draw through the ``Generator`` as before.
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

__all__ = ["fill_uniform", "restore_state", "skip_ahead", "state_words"]

_MASK64 = (1 << 64) - 1
_MULTIPLIER = 0x2360ED051FC65DA44385DF649FCCF645  # PCG_DEFAULT_MULTIPLIER_128


def _split(x: int) -> tuple[int, int]:
    return (x >> 64) & _MASK64, x & _MASK64


def _jump(inc: int, steps: int) -> tuple[int, int]:
    """``(A, C)`` with ``steps`` steps of the generator equal to ``s -> A s + C``."""
    mod = 1 << 128
    acc_a, acc_c = 1, 0
    cur_a, cur_c = _MULTIPLIER, inc
    while steps > 0:  # square and multiply on the affine maps
        if steps & 1:
            acc_a, acc_c = acc_a * cur_a % mod, (acc_c * cur_a + cur_c) % mod
        cur_a, cur_c = cur_a * cur_a % mod, (cur_a + 1) * cur_c % mod
        steps >>= 1
    return acc_a, acc_c


def state_words(gen: np.random.Generator, skip: int = 0) -> np.ndarray:
    """The state of ``gen``'s PCG64 and its jump constants, for :func:`fill_uniform`.

    Parameters
    ----------
    gen : numpy.random.Generator
    skip : int, default 0
        Steps that :func:`skip_ahead` jumps over, ``>= 0``.

    Returns
    -------
    ndarray of uint64, shape (16,) or (0,)
        ``state, increment, a**4, c_4, a, increment, a_skip, c_skip`` as (high, low)
        word pairs, where one step is ``s -> a s + increment``, four steps
        ``s -> a**4 s + c_4`` and ``skip`` steps ``s -> a_skip s + c_skip``; empty if
        the bit generator is not exactly ``numpy.random.PCG64``.
    """
    bitgen = gen.bit_generator
    if type(bitgen) is not np.random.PCG64:
        return np.empty(0, dtype=np.uint64)
    st = bitgen.state["state"]
    inc = st["inc"]
    parts = [st["state"], inc, *_jump(inc, 4), _MULTIPLIER, inc, *_jump(inc, skip)]
    return np.array([word for part in parts for word in _split(part)], dtype=np.uint64)


def restore_state(gen: np.random.Generator, words: np.ndarray) -> None:
    """Write the state that :func:`fill_uniform` advanced back into ``gen``."""
    if words.size == 0:
        return
    bitgen = gen.bit_generator
    state = bitgen.state
    state["state"]["state"] = (int(words[0]) << 64) | int(words[1])
    bitgen.state = state


@intrinsic
def _affine_128(typingctx, s_hi, s_lo, a_hi, a_lo, c_hi, c_lo):  # pragma: no cover
    """``a s + c`` mod 2**128 on (high, low) uint64 word pairs."""
    sig = types.UniTuple(types.uint64, 2)(*([types.uint64] * 6))

    def codegen(context, builder, signature, args):
        i128 = ir.IntType(128)
        i64 = ir.IntType(64)
        shift = ir.Constant(i128, 64)

        def join(hi, lo):
            return builder.or_(builder.shl(builder.zext(hi, i128), shift), builder.zext(lo, i128))

        s = join(args[0], args[1])
        a = join(args[2], args[3])
        c = join(args[4], args[5])
        r = builder.add(builder.mul(s, a), c)
        hi = builder.trunc(builder.lshr(r, shift), i64)
        lo = builder.trunc(r, i64)
        return context.make_tuple(builder, signature.return_type, (hi, lo))

    return sig, codegen


@intrinsic
def _output_double(typingctx, s_hi, s_lo):  # pragma: no cover - compiled
    """NumPy's ``next_double`` of a PCG64 state: XSL-RR output, top 53 bits, * 2**-53."""
    sig = types.float64(types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        hi, lo = args
        x = builder.xor(hi, lo)
        rot = builder.lshr(hi, ir.Constant(i64, 58))
        back = builder.and_(builder.sub(ir.Constant(i64, 64), rot), ir.Constant(i64, 63))
        out = builder.or_(builder.lshr(x, rot), builder.shl(x, back))  # rotate right
        top = builder.lshr(out, ir.Constant(i64, 11))
        d = builder.uitofp(top, ir.DoubleType())
        return builder.fmul(d, ir.Constant(ir.DoubleType(), 1.0 / 9007199254740992.0))

    return sig, codegen


@numba.njit(cache=True, nogil=True)
def fill_uniform(words, out):  # pragma: no cover - compiled
    """Fill the 1-D float64 array ``out`` with the next uniforms of the generator whose
    :func:`state_words` are ``words``, in order, and advance ``words`` past them."""
    n = out.shape[0]
    s_hi, s_lo, i_hi, i_lo = words[0], words[1], words[2], words[3]
    a4_hi, a4_lo, c4_hi, c4_lo = words[4], words[5], words[6], words[7]
    a_hi, a_lo = words[8], words[9]
    # four chains at the states after 1, 2, 3 and 4 steps
    h0, l0 = _affine_128(s_hi, s_lo, a_hi, a_lo, i_hi, i_lo)
    h1, l1 = _affine_128(h0, l0, a_hi, a_lo, i_hi, i_lo)
    h2, l2 = _affine_128(h1, l1, a_hi, a_lo, i_hi, i_lo)
    h3, l3 = _affine_128(h2, l2, a_hi, a_lo, i_hi, i_lo)
    last_hi, last_lo = s_hi, s_lo
    full = n - n % 4
    for t in range(0, full, 4):
        out[t] = _output_double(h0, l0)
        out[t + 1] = _output_double(h1, l1)
        out[t + 2] = _output_double(h2, l2)
        out[t + 3] = _output_double(h3, l3)
        last_hi, last_lo = h3, l3
        h0, l0 = _affine_128(h0, l0, a4_hi, a4_lo, c4_hi, c4_lo)
        h1, l1 = _affine_128(h1, l1, a4_hi, a4_lo, c4_hi, c4_lo)
        h2, l2 = _affine_128(h2, l2, a4_hi, a4_lo, c4_hi, c4_lo)
        h3, l3 = _affine_128(h3, l3, a4_hi, a4_lo, c4_hi, c4_lo)
    rest = n - full
    if rest > 0:
        out[full] = _output_double(h0, l0)
        last_hi, last_lo = h0, l0
    if rest > 1:
        out[full + 1] = _output_double(h1, l1)
        last_hi, last_lo = h1, l1
    if rest > 2:
        out[full + 2] = _output_double(h2, l2)
        last_hi, last_lo = h2, l2
    words[0] = last_hi
    words[1] = last_lo


@numba.njit(cache=True, nogil=True)
def skip_ahead(words):  # pragma: no cover - compiled
    """A copy of ``words`` whose state is ``skip`` steps further (see :func:`state_words`)."""
    out = words.copy()
    out[0], out[1] = _affine_128(words[0], words[1], words[12], words[13], words[14], words[15])
    return out
