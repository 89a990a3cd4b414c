"""The combinatorial codes of scanner.codecs.sequences: every window unique and the
sequence as long as possible; every (b,s)-BCSL and stripe boundary code complete,
ghost-free where it must be, and decodable from the stripes beside each boundary."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scanner.codecs.sequences import boundary_code, stripe_boundary_code, window_index, window_sequence


def windows(seq: np.ndarray, n: int) -> list[tuple[int, ...]]:
    return [tuple(int(x) for x in seq[i:i + n]) for i in range(len(seq) - n + 1)]


@pytest.mark.parametrize("p", [2, 3, 4, 5, 6])
def test_triplet_sequence_is_maximal_and_every_triplet_unique(p):
    seq = window_sequence(p)
    assert len(seq) == p**3 + 2 and set(seq.tolist()) == set(range(p))
    w = windows(seq, 3)
    assert len(set(w)) == len(w) == p**3  # every triplet once: none can be added
    index = window_index(seq, p)
    assert (index >= 0).all()
    for i, (a, b, c) in enumerate(w):
        assert index[(a * p + b) * p + c] == i


def test_salvi_grid_has_29_slits_for_three_colours():
    assert len(window_sequence(3)) == 29


@settings(max_examples=40, deadline=None)
@given(p=st.integers(2, 7), n=st.integers(1, 4))
def test_any_window_length(p, n):
    if p**n > 3000:
        return
    seq = window_sequence(p, n)
    w = windows(seq, n)
    assert len(seq) == p**n + n - 1 and len(set(w)) == len(w) == p**n


def test_window_index_refuses_a_sequence_with_a_repeated_window():
    with pytest.raises(ValueError, match="twice"):
        window_index(np.array([0, 1, 0, 1, 0]), 2, 2)


@settings(max_examples=30, deadline=None)
@given(b=st.integers(3, 5), s=st.integers(1, 3), data=st.data())
def test_bcsl_code_is_complete_ghost_free_and_decodable(b, s, data):
    start = data.draw(st.integers(0, b**s - 1))
    code = boundary_code(b, s, start)
    assert code.boundaries == b**s * (b - 1) ** s  # every edge of the (b,s)-graph once
    assert not code.ghosts().any()  # every boundary changes colour in every slide
    codes = code.codes()
    assert codes[0] == start and codes[-1] == start  # a circuit from the chosen stripe
    pairs = list(zip(codes[:-1].tolist(), codes[1:].tolist()))
    assert len(set(pairs)) == len(pairs)
    for i, (u, v) in enumerate(pairs):
        assert code.table[u, v] == i  # the decoding table names each boundary
    assert (code.table >= 0).sum() == code.boundaries


def test_bcsl_three_colours_two_slides_has_36_boundaries():
    code = boundary_code(3, 2)
    assert code.boundaries == 36 and code.stripes.shape == (37, 2)
    # V(00): the boundaries whose left stripe is 00, one to each of 11, 12, 21, 22
    row = code.table[0]
    assert sorted(np.flatnonzero(row >= 0).tolist()) == [4, 5, 7, 8]


def test_codes_that_cannot_exist_are_refused_in_one_line():
    with pytest.raises(ValueError, match="no circuit"):
        boundary_code(2, 2)
    assert boundary_code(2, 1).boundaries == 2  # black-white-black
    with pytest.raises(ValueError, match="start stripe"):
        boundary_code(3, 2, start=9)
    with pytest.raises(ValueError, match="3 to 10"):
        stripe_boundary_code(2)


@pytest.mark.parametrize("frames", [3, 4, 5])
def test_stripe_boundary_code_never_ghosts_twice_running(frames):
    code = stripe_boundary_code(frames)
    ghosts = code.ghosts()
    assert not (ghosts & np.roll(ghosts, -1, axis=1)).any()  # cyclically, frame to frame
    assert not ghosts.all(axis=1).any()  # and every boundary shows somewhere
    codes = code.codes()
    pairs = list(zip(codes[:-1].tolist(), codes[1:].tolist()))
    assert len(set(pairs)) == len(pairs)
    if frames == 4:  # 7 allowed changes per stripe code, 16 codes
        assert code.boundaries == 112
