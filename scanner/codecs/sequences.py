"""The combinatorial codes behind the single-shot and boundary codecs.

- ``window_sequence``: the colour sequence of Salvi, Batlle and Mouaddib's 1998 grid, in
  which every run of ``n`` neighbouring slits (a triplet for n = 3) occurs once, so a slit
  is identified by its own colour and its neighbours'. The longest such sequence over
  ``p`` colours has p^n + n - 1 slits (29 for p = 3): a Hamiltonian path through the
  graph of n-windows (window w -> w' where w' is w shifted on by one slit), found as an
  Eulerian circuit of the graph of (n-1)-windows, whose edges are the n-windows.
- ``boundary_code``: the stripes of Sá, Carvalho and Velho's (b,s)-BCSL: b colours in s
  slides, each stripe an s-tuple of colours (a vertex of the (b,s)-graph), each boundary
  between neighbouring stripes an edge. An edge joins two stripes that differ in every
  slide (no ghost boundary: each is seen in every slide), and an Eulerian circuit from
  a chosen vertex uses each edge once, so each boundary is told by the two stripes
  beside it: b^s (b-1)^s boundaries (36 for b = 3, s = 2).
- ``stripe_boundary_code``: Hall-Holt and Rusinkiewicz's binary stripe boundary code
  over ``frames`` frames (4 in the paper): ghost boundaries allowed, but never in two
  consecutive frames (cyclically), so a boundary can be tracked from frame to frame.

Pure functions of their parameters (deterministic), computed in well under a second.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np


def _euler_circuit(out_edges: list[list[int]], start: int) -> list[int]:
    """Vertices of an Eulerian circuit from ``start`` (Hierholzer): each vertex's edges
    are taken in the order listed. Raises ValueError when the edges form no circuit."""
    remaining = [list(reversed(e)) for e in out_edges]  # pop() takes them in order
    n_edges = sum(len(e) for e in out_edges)
    stack, circuit = [start], []
    while stack:
        v = stack[-1]
        if remaining[v]:
            stack.append(remaining[v].pop())
        else:
            circuit.append(stack.pop())
    circuit.reverse()
    if len(circuit) != n_edges + 1:
        raise ValueError("the graph's edges do not form one circuit (it is not connected)")
    return circuit


def window_sequence(p: int, n: int = 3) -> np.ndarray:
    """(p^n + n - 1,) int8 symbols in [0, p): every window of ``n`` consecutive symbols
    occurs exactly once (a De Bruijn sequence, cut open). Starts with n - 1 zeros."""
    if p < 2 or n < 1:
        raise ValueError(f"a window sequence needs at least 2 symbols and windows of 1 or more (got p={p}, n={n})")
    if p ** n > 10**6:
        raise ValueError(f"p^n = {p ** n} windows is too many")
    if n == 1:
        return np.arange(p, dtype=np.int8)
    k = p ** (n - 1)  # vertices: (n-1)-windows as base-p numbers; edge v -> (v * p + c) mod k
    edges = [[(v * p + c) % k for c in range(p)] for v in range(k)]
    circuit = _euler_circuit(edges, 0)
    symbols = [0] * (n - 1) + [v % p for v in circuit[1:]]  # each step appends one symbol
    return np.array(symbols, np.int8)


def window_index(sequence: np.ndarray, p: int, n: int = 3) -> np.ndarray:
    """(p^n,) int: for each window, read as a base-p number (first symbol most
    significant), the index of its first symbol in ``sequence``; -1 where absent. A
    decoder reads a slit's position from its window this way."""
    seq = np.asarray(sequence, np.int64)
    index = np.full(p ** n, -1, np.int64)
    if len(seq) < n:
        return index
    codes = np.zeros(len(seq) - n + 1, np.int64)
    for j in range(n):
        codes = codes * p + seq[j:len(seq) - n + 1 + j]
    if len(np.unique(codes)) != len(codes):
        raise ValueError("a window occurs twice in the sequence")
    index[codes] = np.arange(len(codes))
    return index


@dataclass(frozen=True)
class BoundaryCode:
    """Stripes of a boundary code and the table that identifies each boundary.

    ``stripes[i, k]`` is the colour (0 .. colours - 1) of stripe i in slide (frame) k;
    boundary i lies between stripes i and i + 1. ``table[u, v]`` is the boundary whose
    left stripe has code u and right stripe code v (codes: the s-tuple read as a base-b
    number, first slide most significant), -1 for pairs the code never uses."""

    colours: int
    slides: int
    stripes: np.ndarray
    table: np.ndarray

    @property
    def boundaries(self) -> int:
        return len(self.stripes) - 1

    def codes(self) -> np.ndarray:
        """(stripes,) each stripe's code as a base-``colours`` number."""
        weights = self.colours ** np.arange(self.slides - 1, -1, -1)
        return self.stripes.astype(np.int64) @ weights

    def ghosts(self) -> np.ndarray:
        """(boundaries, slides) bool: where a boundary is invisible in a slide (the same
        colour on both sides)."""
        return self.stripes[1:] == self.stripes[:-1]


def _tuples(b: int, s: int) -> np.ndarray:
    return np.array(list(itertools.product(range(b), repeat=s)), np.int8).reshape(b ** s, s)


def _code_of(edges_ok, b: int, s: int, start: int) -> BoundaryCode:
    vertices = _tuples(b, s)
    m = len(vertices)
    if not 0 <= start < m:
        raise ValueError(f"the start stripe code {start} is not in 0..{m - 1}")
    out = [[v for v in range(m) if edges_ok(vertices[u], vertices[v])] for u in range(m)]
    circuit = _euler_circuit(out, start)
    table = np.full((m, m), -1, np.int64)
    table[circuit[:-1], circuit[1:]] = np.arange(len(circuit) - 1)
    return BoundaryCode(b, s, vertices[circuit], table)


def boundary_code(b: int, s: int, start: int = 0) -> BoundaryCode:
    """The (b,s)-BCSL code: stripes along an Eulerian circuit of the ghost-free
    (b,s)-graph from stripe code ``start``; every boundary is visible in every slide
    and no two boundaries have the same pair of stripe codes."""
    if b < 2 or s < 1:
        raise ValueError(f"(b,s)-BCSL needs at least 2 colours and 1 slide (got b={b}, s={s})")
    if b == 2 and s > 1:
        raise ValueError("with 2 colours each stripe code has one neighbour (its complement): "
                         "the (2,s)-graph has no circuit for s > 1; use 3 or more colours")
    if b ** s > 4096:
        raise ValueError(f"b^s = {b ** s} stripe codes is too many")
    return _code_of(lambda u, v: bool(np.all(u != v)), b, s, start)


def stripe_boundary_code(frames: int = 4, start: int = 0) -> BoundaryCode:
    """Hall-Holt and Rusinkiewicz's binary stripe boundary code over ``frames`` frames:
    each boundary changes in at least one frame of every two consecutive ones (cyclically,
    as the frames repeat), so a ghost never lasts two frames; along an Eulerian circuit
    of those edges (7 per stripe code at 4 frames: 112 boundaries)."""
    if not 3 <= frames <= 10:
        raise ValueError(f"a stripe boundary code has 3 to 10 frames (got {frames}; with 2, "
                         "every boundary would have to change in both)")

    def ok(u: np.ndarray, v: np.ndarray) -> bool:
        same = u == v
        return not bool(np.any(same & np.roll(same, -1)))

    return _code_of(ok, 2, frames, start)
