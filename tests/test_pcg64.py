"""agents.pcg64: the compiled PCG64 fill gives NumPy's numbers and NumPy's final state."""

from __future__ import annotations

import numpy as np
import pytest

from agents.pcg64 import fill_uniform, restore_state, state_words


@pytest.mark.parametrize("n", [0, 1, 2, 3, 4, 5, 7, 8, 9, 63, 1000, 72_601])
def test_fill_gives_the_numbers_and_state_of_generator_random(n):
    ours = np.random.default_rng(n)
    numpy = np.random.default_rng(n)
    ours.random(5)
    numpy.random(5)
    words = state_words(ours)
    out = np.empty(n)
    fill_uniform(words, out)
    restore_state(ours, words)
    np.testing.assert_array_equal(out, numpy.random(n))
    assert ours.bit_generator.state == numpy.bit_generator.state
    assert ours.random() == numpy.random()


def test_consecutive_fills_continue_the_stream():
    ours = np.random.default_rng(7)
    words = state_words(ours)
    parts = [np.empty(k) for k in (3, 10, 1, 64)]
    for part in parts:
        fill_uniform(words, part)
    expected = np.random.default_rng(7).random(78)
    np.testing.assert_array_equal(np.concatenate(parts), expected)


def test_buffered_32_bit_draw_survives_restore():
    ours = np.random.default_rng(3)
    numpy = np.random.default_rng(3)
    ours.integers(0, 2**31, dtype=np.uint32)  # leaves half a 64-bit output buffered
    numpy.integers(0, 2**31, dtype=np.uint32)
    words = state_words(ours)
    out = np.empty(11)
    fill_uniform(words, out)
    restore_state(ours, words)
    np.testing.assert_array_equal(out, numpy.random(11))
    assert ours.integers(0, 2**31, dtype=np.uint32) == numpy.integers(0, 2**31, dtype=np.uint32)
    assert ours.bit_generator.state == numpy.bit_generator.state


@pytest.mark.parametrize("bitgen", [np.random.MT19937, np.random.Philox, np.random.PCG64DXSM])
def test_other_bit_generators_are_left_to_numpy(bitgen):
    gen = np.random.Generator(bitgen(1))
    words = state_words(gen)
    assert words.size == 0
    restore_state(gen, words)
    np.testing.assert_array_equal(gen.random(3), np.random.Generator(bitgen(1)).random(3))
