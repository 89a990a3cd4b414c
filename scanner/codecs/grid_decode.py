"""Decoding one colour frame of the single-shot grid (``salvi1998``): slits, their
colours, cross-points, and which projector row and column each is.

1. Slits: the centre lines of vertical slits along each row and of horizontal slits along
   each column (``grid_kernels.ridges``), each centre's colour classified by hue: a
   horizontal slit is R, G or B (the hue sector of the largest channel), a vertical one
   cyan, magenta or yellow (the sector of the missing, smallest channel), kept where the
   colour is saturated enough to tell. Centres of one colour that touch (8-connected)
   form one slit piece; a piece ends where the slit breaks, bends away (a depth edge) or
   changes colour.
2. Cross-points: where a vertical and a horizontal piece meet, refined to the centroid
   of the pixels brighter than about both slits together (``grid_kernels.cross_centroids``).
3. Identification: along each horizontal piece the cross-points in order name the
   vertical pieces they lie on; every three in a row form a window of colours that occurs
   once in the projected sequence and so votes for those three pieces' columns (weighted
   by how many windows beside it agree). A piece takes the column most of its votes name;
   rows likewise from the vertical pieces. A step between cross-points much wider than its
   neighbours' (a slit missed in between) breaks the run, so no window spans it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from . import grid_kernels
from .grid_pattern import COLOURS, GridLayout, sequence
from .sequences import window_index


@dataclass(frozen=True)
class Slits:
    """Slit centres of one family (vertical or horizontal) in camera coordinates: ``mask``
    (H, W) centre pixels, ``centre`` their sub-pixel position across the slit (x for
    vertical, y for horizontal), ``strength`` their line response, ``labels`` (H, W) int32
    their piece (0: none), ``symbol`` (pieces + 1,) each piece's colour symbol."""

    mask: np.ndarray
    centre: np.ndarray
    strength: np.ndarray
    labels: np.ndarray
    symbol: np.ndarray

    @property
    def pieces(self) -> int:
        return len(self.symbol) - 1


@dataclass(frozen=True)
class Crossings:
    """Cross-points: ``vert`` and ``horz`` the pieces they join, ``xy`` (n, 2) sub-pixel
    camera position; ``col`` / ``row`` their projector slit index (-1: not identified)."""

    vert: np.ndarray
    horz: np.ndarray
    xy: np.ndarray
    col: np.ndarray
    row: np.ndarray


def _family(intensity: np.ndarray, smooth: np.ndarray, frame: np.ndarray, vertical: bool,
            d: int, half: int, threshold: float, threshold_rel: float, flank_ratio: float,
            min_saturation: float, min_pixels: int) -> Slits:
    """The slits of one family (vertical slits cross rows; horizontal ones, columns: the
    kernel runs on the transposed frame and its results are transposed back)."""
    if not vertical:
        intensity, smooth = intensity.T.copy(), smooth.T.copy()
        frame = np.ascontiguousarray(frame.transpose(1, 0, 2))
    h, w = intensity.shape
    mask = np.zeros((h, w), np.bool_)
    centre = np.zeros((h, w), np.float32)
    colour = np.zeros((h, w, 3), np.float32)
    strength = np.zeros((h, w), np.float32)
    grid_kernels.ridges(intensity, smooth, frame, d, half, threshold, threshold_rel, flank_ratio, mask,
                        centre, colour, strength)
    if not vertical:
        mask, centre, strength = mask.T, centre.T, strength.T
        colour = colour.transpose(1, 0, 2)
    # hue sector: horizontal slits by their largest channel, vertical by their smallest
    order = np.sort(colour, axis=2)
    top = np.maximum(order[..., 2], 1e-6)
    if vertical:
        symbol = np.argmin(colour, axis=2)
        saturation = (order[..., 1] - order[..., 0]) / top
    else:
        symbol = np.argmax(colour, axis=2)
        saturation = (order[..., 2] - order[..., 1]) / top
    good = mask & (saturation >= min_saturation)
    labels = np.zeros(mask.shape, np.int32)
    symbols = [np.int64(-1)]
    for s in range(COLOURS):
        n, lab, stats, _ = cv2.connectedComponentsWithStats((good & (symbol == s)).astype(np.uint8),
                                                            connectivity=8, ltype=cv2.CV_32S)
        keep = stats[:, cv2.CC_STAT_AREA] >= min_pixels
        keep[0] = False
        new = np.zeros(n, np.int32)
        new[keep] = np.arange(1, int(keep.sum()) + 1) + len(symbols) - 1
        labels = np.where(lab > 0, np.maximum(labels, new[lab]), labels)
        symbols += [s] * int(keep.sum())
    mask = labels > 0
    return Slits(mask, np.where(mask, centre, 0).astype(np.float32), strength, labels,
                 np.array(symbols, np.int64))


def detect_slits(frame: np.ndarray, line_px: int, centroid_half_px: int, threshold: float,
                 threshold_rel: float, flank_ratio: float, min_saturation: float, min_pixels: int
                 ) -> tuple[Slits, Slits, np.ndarray]:
    """Vertical and horizontal slits of an RGB frame (float32, 8-bit scale), and its
    intensity (the sum of the channels)."""
    intensity = np.ascontiguousarray(frame.sum(axis=2, dtype=np.float32))
    smooth = cv2.GaussianBlur(intensity, (0, 0), 1.0)
    args = (line_px, centroid_half_px, threshold, threshold_rel, flank_ratio, min_saturation, min_pixels)
    return (_family(intensity, smooth, frame, True, *args),
            _family(intensity, smooth, frame, False, *args), intensity)


def find_crossings(vert: Slits, horz: Slits, intensity: np.ndarray, radius: int, reach: int = 1) -> Crossings:
    """Where vertical and horizontal pieces meet, to a pixel, then refined to the
    cross-point's centroid; one cross-point per pair of pieces."""
    near = cv2.dilate(horz.labels.astype(np.float32), np.ones((2 * reach + 1, 2 * reach + 1), np.uint8))  # < 2^24 pieces
    ys, xs = np.nonzero(vert.mask & (near > 0))
    empty = np.zeros(0, np.int64)
    if len(ys) == 0:
        return Crossings(empty, empty, np.zeros((0, 2)), empty, empty)
    pv = vert.labels[ys, xs].astype(np.int64)
    ph = near[ys, xs].astype(np.int64)
    key = pv * (horz.pieces + 1) + ph
    uniq, inv = np.unique(key, return_inverse=True)
    cnt = np.bincount(inv).astype(np.float64)
    seeds = np.stack([np.bincount(inv, vert.centre[ys, xs]) / cnt,
                      np.bincount(inv, ys.astype(np.float64)) / cnt], axis=1)
    pairs = np.stack([uniq // (horz.pieces + 1), uniq % (horz.pieces + 1)], axis=1)
    xy = np.full_like(seeds, np.nan)
    grid_kernels.cross_centroids(intensity, seeds, pairs, vert.labels, vert.strength, horz.labels,
                                 horz.strength, radius, xy)
    ok = np.isfinite(xy).all(axis=1)
    n = int(ok.sum())
    return Crossings(pairs[ok, 0], pairs[ok, 1], xy[ok], np.full(n, -1, np.int64),
                     np.full(n, -1, np.int64))


def _runs_votes(line: np.ndarray, other: np.ndarray, pos: np.ndarray, symbols: np.ndarray,
                index: np.ndarray, max_step_ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Votes (piece of ``other``, slit index, weight) from every window of three
    consecutive cross-points along each piece of ``line`` (ordered by ``pos``)."""
    order = np.lexsort((pos, line))
    ln, ot, ps = line[order], other[order], pos[order]
    n = len(ln)
    if n < 3:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    step = np.diff(ps)
    same = ln[1:] == ln[:-1]
    # a step much wider than the steps before and after it skips a slit: break there
    prev = np.concatenate([[np.inf], step[:-1]])
    nxt = np.concatenate([step[1:], [np.inf]])
    prev = np.where(np.concatenate([[False], same[:-1]]), prev, np.inf)
    nxt = np.where(np.concatenate([same[1:], [False]]), nxt, np.inf)
    local = np.minimum(prev, nxt)
    linked = same & (step > 0) & ~(step > max_step_ratio * local)
    # windows i, i+1, i+2 linked twice in a row
    win = linked[:-1] & linked[1:]
    s = symbols[ot]
    code = s[:-2] * COLOURS ** 2 + s[1:-1] * COLOURS + s[2:]
    first = np.where(win, index[code], -1)
    # a window agreeing with the one before or after it (a run of four slits) counts more
    agree = np.zeros(len(first), np.float64)
    ok = first >= 0
    agree[1:] += ok[1:] & ok[:-1] & (first[1:] == first[:-1] + 1)
    agree[:-1] += ok[:-1] & ok[1:] & (first[:-1] == first[1:] - 1)
    weight = 1.0 + 2.0 * agree
    i = np.nonzero(ok)[0]
    pieces = np.concatenate([ot[i], ot[i + 1], ot[i + 2]])
    slits = np.concatenate([first[i], first[i] + 1, first[i] + 2])
    weights = np.tile(weight[i], 3)
    return pieces, slits, weights


PROPAGATION_PASSES = 3  # slits named from a neighbour named from a neighbour ...
NEAR_PITCH = 3.0  # a short run's place: within this many pitches of where its row puts it
APART_PITCH = 3.0  # ... and every other place this many pitches farther (parallax: a body
#                    in front of the others shifts by up to about two pitches)


def _elect(pieces: np.ndarray, slits: np.ndarray, weights: np.ndarray, n_pieces: int,
           n_slits: int, min_weight: float, min_share: float) -> tuple[np.ndarray, np.ndarray]:
    """Each piece's slit index (-1 where its votes are too few or split) and the share
    of its votes that name it."""
    out = np.full(n_pieces + 1, -1, np.int64)
    share = np.zeros(n_pieces + 1)
    if len(pieces) == 0:
        return out, share
    tally = np.zeros((n_pieces + 1, n_slits))
    np.add.at(tally, (pieces, slits), weights)
    best = tally.argmax(axis=1)
    total = tally.sum(axis=1)
    top = tally[np.arange(n_pieces + 1), best]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(total > 0, top / total, 0.0)
    ok = (top >= min_weight) & (frac >= min_share)
    out[ok] = best[ok]
    share[ok] = frac[ok]
    return out, share


def _propagate(line: np.ndarray, other: np.ndarray, pos: np.ndarray, ident: np.ndarray,
               share: np.ndarray, symbols: np.ndarray, seq: np.ndarray, max_step_ratio: float,
               min_share: float) -> bool:
    """Slit indices (in place in ``ident``, ``share``) for pieces of ``other`` that no
    window of three named: next to an identified piece along a ``line`` piece, one slit
    on, where the step between their cross-points is within ``max_step_ratio`` of the
    step between that neighbour and the identified piece beyond it (so no slit was
    skipped), and the piece's colour is that slit's. Each cross-point votes; a piece
    takes the slit ``min_share`` of its votes name. Returns whether any piece was named."""
    order = np.lexsort((pos, line))
    ln, ot, ps = line[order], other[order], pos[order]
    if len(ln) < 3:
        return False
    known = ident[ot]
    step = np.diff(ps)
    same = (ln[1:] == ln[:-1]) & (step > 0)
    # a pair of identified neighbours one slit apart: its step is a reference
    ref = np.where(same & (known[:-1] >= 0) & (known[1:] == known[:-1] + 1), step, np.nan)
    pieces, slits = [], []
    for d in (1, -1):  # from the left neighbour (slit + 1), from the right one (slit - 1)
        if d == 1:  # pair (j, j + 1): j known, j + 1 not; the reference is pair (j - 1, j)
            src, dst = np.arange(len(step)), np.arange(1, len(step) + 1)
            r = np.concatenate([[np.nan], ref[:-1]])
            link = np.concatenate([[False], same[:-1]])
        else:  # pair (j, j + 1): j + 1 known, j not; the reference is pair (j + 1, j + 2)
            src, dst = np.arange(1, len(step) + 1), np.arange(len(step))
            r = np.concatenate([ref[1:], [np.nan]])
            link = np.concatenate([same[1:], [False]])
        with np.errstate(invalid="ignore"):
            ok = same & link & (known[src] >= 0) & (known[dst] < 0) & np.isfinite(r) \
                & (step <= max_step_ratio * r) & (step * max_step_ratio >= r)
        slit = known[src] + d
        ok &= (slit >= 0) & (slit < len(seq))
        ok &= seq[np.clip(slit, 0, len(seq) - 1)] == symbols[ot[dst]]
        pieces.append(ot[dst][ok])
        slits.append(slit[ok])
    pieces, slits = np.concatenate(pieces), np.concatenate(slits)
    if len(pieces) == 0:
        return False
    named, frac = _elect(pieces, slits, np.ones(len(pieces)), len(ident) - 1, len(seq), 1.0, min_share)
    new = (named >= 0) & (ident < 0)
    ident[new] = named[new]
    share[new] = frac[new]
    return bool(new.any())


def _locate_short_runs(cross: Crossings, col: np.ndarray, col_share: np.ndarray, row: np.ndarray,
                       symbols: np.ndarray, seq: np.ndarray, min_share: float) -> None:
    """Columns (in place) for vertical pieces on a horizontal piece of a known row whose
    unidentified cross-points run too short for a window of three (a small body, cut off
    by its edges): where the run's colours occur along the sequence, the place whose
    columns lie nearest where that row's identified cross-points put them (interpolated
    along the row, extrapolated beyond them), if it is within ``NEAR_PITCH`` slit pitches
    there and every other place is at least ``APART_PITCH`` pitches farther. Parallax
    moves a body nearer than the rest off that line by up to a few pitches; the places a
    run's colours allow are many slits apart, or the run is left unnamed."""
    cur, cur_row = col[cross.vert], row[cross.horz]
    known = (cur >= 0) & (cur_row >= 0)
    pieces, slits = [], []
    for hp in np.unique(cross.horz[(cur < 0) & (row[cross.horz] >= 0)]):
        r = row[hp]
        ref = known & (cur_row == r)
        if ref.sum() < 2:
            continue
        rc, rx = cur[ref], cross.xy[ref, 0]
        o = np.argsort(rc)
        rc, rx = rc[o], rx[o]
        pitch = float(np.median(np.diff(rx) / np.maximum(np.diff(rc), 1)))
        if not pitch > 0:
            continue
        on = np.nonzero(cross.horz == hp)[0]
        on = on[np.argsort(cross.xy[on, 0])]
        unknown = col[cross.vert[on]] < 0
        # runs of consecutive unidentified cross-points one pitch apart
        start = 0
        while start < len(on):
            if not unknown[start]:
                start += 1
                continue
            end = start + 1
            while end < len(on) and unknown[end] and \
                    0.5 * pitch < cross.xy[on[end], 0] - cross.xy[on[end - 1], 0] < 1.6 * pitch:
                end += 1
            run = on[start:end]
            sym = symbols[cross.vert[run]]
            n = len(run)
            places = [p for p in range(len(seq) - n + 1) if np.array_equal(seq[p:p + n], sym)]
            x = cross.xy[run, 0]
            err = []
            for p in places:
                c = np.arange(p, p + n)
                err.append(np.mean(np.abs(_along_row(c, rc, rx) - x)) / pitch)
            err = np.array(err)
            if len(err) and np.isfinite(err.min()):
                best = int(np.argmin(err))
                rest = np.delete(err, best)
                if err[best] <= NEAR_PITCH and (len(rest) == 0 or rest.min() >= err[best] + APART_PITCH):
                    pieces.append(cross.vert[run])
                    slits.append(np.arange(places[best], places[best] + n))
            start = end
    if not pieces:
        return
    named, frac = _elect(np.concatenate(pieces), np.concatenate(slits),
                         np.ones(sum(len(p) for p in pieces)), len(col) - 1, len(seq), 1.0, min_share)
    new = (named >= 0) & (col < 0)
    col[new] = named[new]
    col_share[new] = frac[new]


def _along_row(c: np.ndarray, rc: np.ndarray, rx: np.ndarray) -> np.ndarray:
    """Camera x of columns ``c`` on a row whose identified columns ``rc`` (ascending, two
    or more) lie at ``rx``: interpolated, and beyond them extrapolated from the two
    nearest."""
    out = np.interp(c, rc, rx)
    lo, hi = c < rc[0], c > rc[-1]
    out[lo] = rx[0] + (c[lo] - rc[0]) * (rx[1] - rx[0]) / max(rc[1] - rc[0], 1)
    out[hi] = rx[-1] + (c[hi] - rc[-1]) * (rx[-1] - rx[-2]) / max(rc[-1] - rc[-2], 1)
    return out


def identify(vert: Slits, horz: Slits, cross: Crossings, max_step_ratio: float,
             min_weight: float, min_share: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Projector column of every vertical piece and row of every horizontal piece (-1:
    unknown), with the share of votes behind each; fills ``cross.col`` and ``cross.row``."""
    seq = sequence()
    index = window_index(seq, COLOURS, 3)
    n = len(seq)
    pv, sv, wv = _runs_votes(cross.horz, cross.vert, cross.xy[:, 0], vert.symbol, index, max_step_ratio)
    ph, sh, wh = _runs_votes(cross.vert, cross.horz, cross.xy[:, 1], horz.symbol, index, max_step_ratio)
    col, col_share = _elect(pv, sv, wv, vert.pieces, n, min_weight, min_share)
    row, row_share = _elect(ph, sh, wh, horz.pieces, n, min_weight, min_share)
    # a piece's colour must be its slit's
    col[(col >= 0) & (seq[np.maximum(col, 0)] != vert.symbol)] = -1
    row[(row >= 0) & (seq[np.maximum(row, 0)] != horz.symbol)] = -1
    for _ in range(PROPAGATION_PASSES):  # pieces in no window of three: from identified neighbours
        grown = _propagate(cross.horz, cross.vert, cross.xy[:, 0], col, col_share, vert.symbol, seq,
                           max_step_ratio, min_share)
        grown |= _propagate(cross.vert, cross.horz, cross.xy[:, 1], row, row_share, horz.symbol, seq,
                            max_step_ratio, min_share)
        if not grown:
            break
    _locate_short_runs(cross, col, col_share, row, vert.symbol, seq, min_share)
    cross.col[:] = col[cross.vert]
    cross.row[:] = row[cross.horz]
    return col, col_share, row, row_share


def fallback_slopes(vert: Slits, col: np.ndarray, grid: GridLayout) -> np.ndarray:
    """(pieces + 1,) du/dx of each vertical piece from the cross-points' spacing: the
    projector pitch over the mean camera distance to the identified neighbours' centres
    on the same rows (0 where it has none)."""
    out = np.zeros(vert.pieces + 1)
    ys, xs = np.nonzero(vert.mask)
    c = col[vert.labels[ys, xs]]
    keep = c >= 0
    ys, xs, c = ys[keep], xs[keep], c[keep]
    if len(ys) < 2:
        return out
    order = np.lexsort((xs, ys))
    ys, xs, c = ys[order], xs[order], c[order]
    xc = vert.centre[ys, xs]
    nxt = (ys[1:] == ys[:-1]) & (c[1:] == c[:-1] + 1)
    slope = (grid.col_centre[c[1:]] - grid.col_centre[c[:-1]]) / np.maximum(xc[1:] - xc[:-1], 1e-6)
    lab = vert.labels[ys[:-1], xs[:-1]][nxt]
    lab2 = vert.labels[ys[1:], xs[1:]][nxt]
    s = slope[nxt]
    num = np.bincount(lab, s, vert.pieces + 1) + np.bincount(lab2, s, vert.pieces + 1)
    den = np.bincount(lab, None, vert.pieces + 1) + np.bincount(lab2, None, vert.pieces + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(den > 0, num / den, 0.0)
    return out
