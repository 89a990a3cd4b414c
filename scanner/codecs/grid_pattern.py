"""The pattern of Salvi, Batlle and Mouaddib's 1998 single-shot grid: where its slits lie
on a projector and which colour each has.

Horizontal slits are red, green or blue (one primary each), vertical slits cyan, magenta
or yellow (two primaries each, one missing), both in the order of ``window_sequence(3)``:
every run of three neighbouring slits occurs once along its axis, so a slit is told by
its own colour and its two neighbours' (29 slits a side for 3 colours). A horizontal
slit's symbol is the primary it lights (0 R, 1 G, 2 B); a vertical slit's the primary it
leaves out (0 cyan, 1 magenta, 2 yellow). The 29 x 29 grid is centred on the projector.

Each slit lights its primaries at ``level``; where two slits cross, a primary both light
is at full level (255) and the others at ``level``. At the default level (186: 46 % of
full light through a gamma 2.2 projector) a crossing is then about as bright as both
slits together, so cross-points are the grid's brightest spots, as the paper's detector
expects."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .sequences import window_sequence

COLOURS = 3  # symbols per axis: three primaries (horizontal), three complements (vertical)
WINDOW = 3  # a slit with its two neighbours


def sequence() -> np.ndarray:
    """The slit symbols along either axis (29 for three colours)."""
    return window_sequence(COLOURS, WINDOW)


def horizontal_rgb(symbol: np.ndarray) -> np.ndarray:
    """(..., 3) bool: the primaries a horizontal slit of ``symbol`` lights (R, G or B)."""
    return np.asarray(symbol)[..., None] == np.arange(3)


def vertical_rgb(symbol: np.ndarray) -> np.ndarray:
    """(..., 3) bool: the primaries a vertical slit of ``symbol`` lights (all but one)."""
    return np.asarray(symbol)[..., None] != np.arange(3)


@dataclass(frozen=True)
class GridLayout:
    """Where the slits lie on one projector: slit k of an axis covers projector pixels
    ``first[k] .. first[k] + width - 1``; its centre line is ``centre[k]``."""

    size_wh: tuple[int, int]
    pitch_px: tuple[int, int]  # between vertical slits (columns), between horizontal (rows)
    width_px: int
    col_first: np.ndarray
    row_first: np.ndarray

    @property
    def col_centre(self) -> np.ndarray:
        return self.col_first + (self.width_px - 1) / 2.0

    @property
    def row_centre(self) -> np.ndarray:
        return self.row_first + (self.width_px - 1) / 2.0


def layout(size_wh: tuple[int, int], pitch_px: tuple[int, int] | None, width_px: int) -> GridLayout:
    """The centred grid of ``sequence()`` slits on a projector of ``size_wh``; ``pitch_px``
    None: the widest pitch that fits each axis. Raises ValueError where it cannot fit."""
    n = len(sequence())
    w, h = int(size_wh[0]), int(size_wh[1])
    if pitch_px is None:
        pitch_px = ((w - width_px) // (n - 1), (h - width_px) // (n - 1))
    px, py = int(pitch_px[0]), int(pitch_px[1])
    for name, p, side in (("columns", px, w), ("rows", py, h)):
        if p < width_px + 2:
            raise ValueError(f"the salvi1998 grid needs {n} slits of {width_px} px with at least "
                             f"2 dark px between them across the projector's {side} {name} "
                             f"(pitch {p} px): use a larger projector or narrower slits")
        if (n - 1) * p + width_px > side:
            raise ValueError(f"the salvi1998 grid's {n} slits at a pitch of {p} px need "
                             f"{(n - 1) * p + width_px} projector {name}; it has {side}")
    cols = (w - ((n - 1) * px + width_px)) // 2 + px * np.arange(n)
    rows = (h - ((n - 1) * py + width_px)) // 2 + py * np.arange(n)
    return GridLayout((w, h), (px, py), int(width_px), cols.astype(np.int64), rows.astype(np.int64))


def render(grid: GridLayout, level: int) -> np.ndarray:
    """(H, W, 3) uint8: the grid pattern (see the module's docstring)."""
    w, h = grid.size_wh
    seq = sequence()
    col_sym = np.full(w, -1, np.int64)
    row_sym = np.full(h, -1, np.int64)
    for k in range(grid.width_px):
        col_sym[grid.col_first + k] = seq
        row_sym[grid.row_first + k] = seq
    vert = np.where((col_sym >= 0)[:, None], vertical_rgb(np.maximum(col_sym, 0)), False)  # (W, 3)
    horz = np.where((row_sym >= 0)[:, None], horizontal_rgb(np.maximum(row_sym, 0)), False)  # (H, 3)
    count = vert[None, :, :].astype(np.uint8) + horz[:, None, :].astype(np.uint8)
    lut = np.array([0, level, 255], np.uint8)
    return lut[count]
