"""Compiled per-row passes of the 4-frame stripe boundary decoder
(scanner.codecs.stripe_boundary).

``find_edges``: per camera row of one frame, the edges of the projected black and white
stripes. A candidate sits between pixels x and x + 1 where the step
S = I(x+1) + I(x+2) - I(x-1) - I(x) is a local extreme (over +-2 pixels); it is kept when
the plateaus 2.5 pixels either side (I(x-2), I(x+3)) differ by at least ``min_step`` grey
levels and ``min_contrast`` of their sum (albedo scales both sides alike, so the ratio
does not depend on it), in the direction of S. Its sub-pixel position is where the row
crosses the plateaus' mid level, interpolated linearly between the two pixels around it
(camera and projector blur are symmetric, so the blurred step crosses its mid level at
the edge). Polarity +1: dark to bright along the row.

``identify``: per row, the boundaries of a window of frames (oldest first). Each edge of
an anchor frame (not already tracked from an earlier anchor) starts a track; in each
other frame, walking away from the anchor in time, the track takes the nearest edge
within ``radius`` pixels (times the frames since its last edge: the object moves a
little between frames). No edge there is a ghost (the same colour on both sides), whose
colour is read a few pixels either side of the track's position against the mid level of
its own edges. The colours on both sides in every frame (by pattern) are the boundary's
left and right stripe codes, and the code's table names the boundary (-1: no boundary of
the code: two ghosts in a row, or a false edge); a boundary whose bright level differs
by more than ``max_step`` across it joins two surfaces (a depth edge) and is dropped.
Along the row, boundaries found from several anchors merge; a boundary is kept when a
neighbour along the row (no more than ``GAP_RATIO`` times as far as the one on its other
side) is the next boundary of the code, and, with neighbours both sides, both give the
same local slope within ``SLOPE_RATIO``. Its pixel is the one nearest its position, and
its projector column is moved to that pixel's centre by the local slope, as the (b,s)-BCSL
decoder does.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

CHUNK_ROWS = 16  # rows per parallel task (their scratch is allocated once)
GAP_RATIO = 3.0  # a neighbour at most this many times as far as the one on the other side
SLOPE_RATIO = 2.0  # the slopes to the two neighbouring boundaries agree within this factor
CONFLICT_PX = 2.0  # two different boundaries this close on a row: both dropped
GHOST_OFFSET_PX = 3.0  # a ghost's colour is read this far to either side (at most)
GHOST_MARGIN = 0.15  # ... where both sides are this fraction of the edges' step off their mid level


@njit(cache=True, nogil=True, parallel=True)
def _find_edges(image, scale, min_step, min_contrast, pos, pol, con, lev, cnt):
    h, w = image.shape
    cap = pos.shape[1]
    chunks = (h + CHUNK_ROWS - 1) // CHUNK_ROWS
    for chunk in prange(chunks):
        row = np.empty(w, np.float32)
        s = np.zeros(w, np.float32)
        for y in range(chunk * CHUNK_ROWS, min(h, (chunk + 1) * CHUNK_ROWS)):
            for x in range(w):
                row[x] = np.float32(image[y, x]) * scale
            for x in range(1, w - 2):
                s[x] = row[x + 1] + row[x + 2] - row[x - 1] - row[x]
            n = 0
            last = -1e9
            for x in range(2, w - 3):
                v = s[x]
                av = abs(v)
                if av < min_step:
                    continue
                peak = True
                for d in range(-2, 3):
                    if d == 0:
                        continue
                    xx = x + d
                    if xx < 1 or xx >= w - 2:
                        continue
                    other = abs(s[xx])
                    if other > av or (other == av and d < 0):
                        peak = False
                        break
                if not peak:
                    continue
                a = row[x - 2]
                b = row[x + 3]
                step = b - a
                if step * v <= 0 or abs(step) < min_step or abs(step) < min_contrast * (a + b):
                    continue
                mid = 0.5 * (a + b)
                best = -1.0
                bestd = 1e9
                for xx in range(x - 1, x + 2):
                    d0 = row[xx] - mid
                    d1 = row[xx + 1] - mid
                    if d0 != d1 and (d0 <= 0) != (d1 <= 0):
                        p = xx + d0 / (d0 - d1)
                        dist = abs(p - (x + 0.5))
                        if dist < bestd:
                            bestd = dist
                            best = p
                if bestd > 2.0 or best <= last + 1.0 or n >= cap:
                    continue
                pos[y, n] = best
                pol[y, n] = 1 if v > 0 else -1
                con[y, n] = min(1.0, abs(step) / (a + b))
                lev[y, n] = mid
                last = best
                n += 1
            cnt[y] = n


def find_edges(image: np.ndarray, scale: float, min_step: float, min_contrast: float,
               pos: np.ndarray, pol: np.ndarray, con: np.ndarray, lev: np.ndarray,
               cnt: np.ndarray) -> None:
    """Fill one frame's edge lists: ``pos`` (H, M) float32 sub-pixel x, ``pol`` (H, M) int8
    polarity, ``con`` (H, M) float32 step over the plateaus' sum, ``lev`` (H, M) float32
    the plateaus' mid level, ``cnt`` (H,) int32 edges per row (sorted by x, at most M).
    ``image`` (H, W) uint8 or uint16, its levels times ``scale`` in 8-bit grey levels."""
    _find_edges(np.ascontiguousarray(image), np.float32(scale), np.float32(min_step),
                np.float32(min_contrast), pos, pol, con, lev, cnt)


@njit(cache=True, inline="always")
def _nearest(pos, sl, y, n, x, radius, hint):
    """(index of the edge ``pos[sl, y, :n]`` nearest x within ``radius`` or -1, whether
    that is ambiguous: a second edge within the radius and not clearly farther, under
    twice as far plus a pixel; the first edge at or right of x, the next call's
    ``hint``: tracks start left to right, so a walk from the last place is short)."""
    lo = min(max(hint, 0), n)
    while lo < n and pos[sl, y, lo] < x:
        lo += 1
    while lo > 0 and pos[sl, y, lo - 1] >= x:
        lo -= 1
    best = -1
    d1 = 1e30
    d2 = 1e30
    for k in (lo - 2, lo - 1, lo, lo + 1):
        if 0 <= k < n:
            d = abs(pos[sl, y, k] - x)
            if d < d1:
                d2 = d1
                d1 = d
                best = k
            elif d < d2:
                d2 = d
    if d1 > radius:
        return -1, False, lo
    return best, d2 <= radius and d2 < 2.0 * d1 + 1.0, lo


@njit(cache=True, inline="always")
def _sample(frames, sl, y, x, scale):
    w = frames.shape[2]
    xi = int(np.floor(x + 0.5))
    xi = min(max(xi, 0), w - 1)
    return np.float32(frames[sl, y, xi]) * scale


@njit(cache=True, inline="always")
def _ghost_colour(frames, sl, y, x, offset, mid, margin, scale):
    """Colour (1 bright, 0 dark) of a ghost at x in a frame: both sides, ``offset`` pixels
    away, on the same side of the mid level of the boundary's edges in the other frames
    by ``margin``; -1 where they are not."""
    a = _sample(frames, sl, y, x - offset, scale)
    b = _sample(frames, sl, y, x + offset, scale)
    if a > mid + margin and b > mid + margin:
        return 1
    if a < mid - margin and b < mid - margin:
        return 0
    return -1


@njit(cache=True, inline="always")
def _newest(vx):
    """A track's position at the newest frame: its edge there, else extrapolated from its
    two newest edges (a ghost between edges moves on at their speed)."""
    n = vx.shape[0]
    f1 = -1
    f2 = -1
    for f in range(n - 1, -1, -1):
        if not np.isnan(vx[f]):
            if f1 < 0:
                f1 = f
            else:
                f2 = f
                break
    if f1 == n - 1 or f2 < 0:
        return vx[f1]
    return vx[f1] + (vx[f1] - vx[f2]) * (n - 1 - f1) / (f1 - f2)


@njit(cache=True, nogil=True, parallel=True)
def _identify(pos, pol, con, lev, cnt, frames, slot, scale, weight, anchors, table, radius, max_step,
              average, ghosts, boundary_u, u_out, valid, conf):
    nf = slot.shape[0]
    h = pos.shape[1]
    w = valid.shape[1]
    m = pos.shape[2]
    cap = m * anchors.shape[0]
    chunks = (h + CHUNK_ROWS - 1) // CHUNK_ROWS
    for chunk in prange(chunks):  # scratch once per band of rows
        cj = np.empty(cap, np.int64)
        cx = np.empty(cap, np.float64)
        cc = np.empty(cap, np.float32)
        cl = np.empty(cap, np.bool_)  # visible in the newest frame
        order = np.empty(cap, np.int64)
        bj = np.empty(cap, np.int64)
        bx = np.empty(cap, np.float64)
        bc = np.empty(cap, np.float32)
        bl = np.empty(cap, np.bool_)
        bad = np.empty(cap, np.bool_)
        gf = np.empty(nf, np.int64)  # a track's ghost frames and positions there
        gx = np.empty(nf, np.float64)
        vx = np.empty(nf, np.float64)  # a track's edge position in each frame (NaN: ghost)
        hint = np.empty(nf, np.int64)  # where the last search in each frame ended
        for y in range(chunk * CHUNK_ROWS, min(h, (chunk + 1) * CHUNK_ROWS)):
            for x in range(w):
                u_out[y, x] = np.nan
                valid[y, x] = False
                conf[y, x] = 0.0
            nc = 0
            for f in range(nf):
                hint[f] = 0
            for ai in range(anchors.shape[0]):
                a = anchors[ai]
                sa = slot[a]
                for e in range(cnt[sa, y]):
                    x0 = pos[sa, y, e]
                    seen = False  # tracked already from an earlier anchor
                    for pi in range(ai):
                        pa = anchors[pi]
                        k, _, hint[pa] = _nearest(pos, slot[pa], y, cnt[slot[pa], y], x0,
                                                  radius * abs(a - pa), hint[pa])
                        if k >= 0:
                            seen = True
                            break
                    if seen:
                        continue
                    left = 0
                    right = 0
                    if pol[sa, y, e] > 0:
                        right |= weight[a]
                    else:
                        left |= weight[a]
                    xsum = np.float64(x0)
                    nvis = 1
                    for f in range(nf):
                        vx[f] = np.nan
                    vx[a] = x0
                    cmin = con[sa, y, e]
                    mids = lev[sa, y, e]
                    steps = 2.0 * con[sa, y, e] * lev[sa, y, e]
                    # the bright level on each side (where that side is lit): one surface
                    # across a stripe boundary, two at a depth edge
                    bright_l = 0.0
                    bright_r = 0.0
                    n_l = 0
                    n_r = 0
                    if pol[sa, y, e] > 0:
                        bright_r += lev[sa, y, e] * (1.0 + con[sa, y, e])
                        n_r += 1
                    else:
                        bright_l += lev[sa, y, e] * (1.0 + con[sa, y, e])
                        n_l += 1
                    ng = 0
                    ok = True
                    for direction in (-1, 1):
                        guess = np.float64(x0)
                        gap = 1
                        f = a + direction
                        while 0 <= f < nf:
                            sf = slot[f]
                            k, twice, hint[f] = _nearest(pos, sf, y, cnt[sf, y], guess, radius * gap,
                                                         hint[f])
                            if twice:
                                ok = False
                                break
                            if k >= 0:
                                p = pos[sf, y, k]
                                hi = lev[sf, y, k] * (1.0 + con[sf, y, k])
                                if pol[sf, y, k] > 0:
                                    right |= weight[f]
                                    bright_r += hi
                                    n_r += 1
                                else:
                                    left |= weight[f]
                                    bright_l += hi
                                    n_l += 1
                                guess = p
                                gap = 1
                                xsum += p
                                nvis += 1
                                cmin = min(cmin, con[sf, y, k])
                                mids += lev[sf, y, k]
                                steps += 2.0 * con[sf, y, k] * lev[sf, y, k]
                                vx[f] = p
                            else:  # a ghost here: its colour once the edges' levels are known
                                gf[ng] = f
                                gx[ng] = guess
                                ng += 1
                                gap += 1
                            f += direction
                        if not ok:
                            break
                    if not ok:
                        continue
                    # a ghost's colour: both sides against the mid level of its edges, half
                    # a stripe away at most (the nearest other edge of the anchor frame)
                    spacing = 1e9
                    if e > 0:
                        spacing = x0 - pos[sa, y, e - 1]
                    if e + 1 < cnt[sa, y]:
                        spacing = min(spacing, pos[sa, y, e + 1] - x0)
                    offset = min(GHOST_OFFSET_PX, max(1.5, 0.3 * spacing))
                    mid = mids / nvis
                    margin = GHOST_MARGIN * steps / nvis
                    for g in range(ng):
                        colour = _ghost_colour(frames, slot[gf[g]], y, gx[g], offset, mid, margin, scale)
                        if colour < 0:
                            ok = False
                            break
                        if colour == 1:
                            left |= weight[gf[g]]
                            right |= weight[gf[g]]
                            bright_l += _sample(frames, slot[gf[g]], y, gx[g] - offset, scale)
                            bright_r += _sample(frames, slot[gf[g]], y, gx[g] + offset, scale)
                            n_l += 1
                            n_r += 1
                    if not ok:
                        continue
                    if n_l > 0 and n_r > 0:
                        bl_mean = bright_l / n_l
                        br_mean = bright_r / n_r
                        if abs(bl_mean - br_mean) > max_step * 0.5 * (bl_mean + br_mean):
                            continue
                    j = table[left, right]
                    if j < 0:
                        continue
                    cj[nc] = j
                    cx[nc] = xsum / nvis if average else _newest(vx)
                    cc[nc] = cmin
                    cl[nc] = not np.isnan(vx[nf - 1])
                    nc += 1
            if nc == 0:
                continue
            for i in range(nc):  # insertion sort by x: the anchors' runs are each sorted
                k = i
                while k > 0 and cx[order[k - 1]] > cx[i]:
                    order[k] = order[k - 1]
                    k -= 1
                order[k] = i
            # merge one boundary found from several anchors; drop two different ones too close
            nb = 0
            for oi in range(nc):
                i = order[oi]
                if nb > 0 and bj[nb - 1] == cj[i] and cx[i] - bx[nb - 1] <= radius:
                    bl[nb - 1] = bl[nb - 1] or cl[i]
                    continue
                bj[nb] = cj[i]
                bx[nb] = cx[i]
                bc[nb] = cc[i]
                bl[nb] = cl[i]
                nb += 1
            for i in range(nb):
                bad[i] = False
            for i in range(nb - 1):
                if bx[i + 1] - bx[i] < CONFLICT_PX:
                    bad[i] = True
                    bad[i + 1] = True
            for i in range(nb):
                if bad[i] or (not ghosts and not bl[i]):
                    continue
                j = bj[i]
                s1 = 0.0
                s2 = 0.0
                # a neighbour counts where it is the next boundary of the code, and no more
                # than GAP_RATIO times as far as the nearest boundary on the other side (two
                # false boundaries far apart, at shadow edges, may happen to be neighbours)
                gap1 = bx[i] - bx[i - 1] if i > 0 else 1e30
                gap2 = bx[i + 1] - bx[i] if i + 1 < nb else 1e30
                have1 = i > 0 and not bad[i - 1] and abs(bj[i - 1] - j) == 1 and gap1 <= GAP_RATIO * gap2
                have2 = i + 1 < nb and not bad[i + 1] and abs(bj[i + 1] - j) == 1 and gap2 <= GAP_RATIO * gap1
                if have1:
                    s1 = (boundary_u[j] - boundary_u[bj[i - 1]]) / (bx[i] - bx[i - 1])
                if have2:
                    s2 = (boundary_u[bj[i + 1]] - boundary_u[j]) / (bx[i + 1] - bx[i])
                if have1 and have2:
                    ratio = s1 / s2
                    if not (1.0 / SLOPE_RATIO <= ratio <= SLOPE_RATIO):
                        continue  # a depth edge beside it: no one slope
                    d1 = bx[i] - bx[i - 1]
                    d2 = bx[i + 1] - bx[i]
                    slope = (s1 * d2 + s2 * d1) / (d1 + d2)
                elif have1:
                    slope = s1
                elif have2:
                    slope = s2
                else:
                    continue
                x0 = int(np.floor(bx[i] + 0.5))
                if x0 < 0 or x0 >= w:
                    continue
                u_out[y, x0] = np.float32(boundary_u[j] + (x0 - bx[i]) * slope)
                valid[y, x0] = True
                conf[y, x0] = bc[i]


def identify(pos: np.ndarray, pol: np.ndarray, con: np.ndarray, lev: np.ndarray,
             cnt: np.ndarray, frames: np.ndarray, slots: np.ndarray, scale: float,
             patterns: np.ndarray, anchors: np.ndarray, table: np.ndarray, radius: float, max_step: float,
             average: bool, ghosts: bool, boundary_u: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, valid, confidence) per camera pixel from the edge lists of a
    window of frames, (F, H, M), and those frames (F, H, W) grey, levels times ``scale``
    in 8-bit grey levels, held in the ring slots ``slots`` (F,), oldest frame first (the
    window's frames are numbered in that order); ``patterns`` (F,) the pattern each frame
    showed (a code's bit: pattern 0 most significant), ``anchors`` the window frames whose
    edges start tracks, ``table`` the code's (2^F, 2^F) boundary table, ``radius`` how far
    (camera pixels) a boundary may move from one frame to the next, ``max_step`` how much
    the bright level may differ either side of it (a fraction of their mean; more: a
    depth edge), ``boundary_u`` each boundary's projector column. ``average``: a
    boundary's position is the mean over the frames it is seen in (a static scene), else
    its position at the newest frame's time (seen there: its edge; a ghost there: moved
    on from its two newest edges at their speed); ``ghosts``: also the boundaries that
    are ghosts in the newest frame (else only those seen in it). Confidence: the smallest
    step over the sum of an edge's two sides among its frames."""
    nf = len(slots)
    h = pos.shape[1]
    width = frames.shape[2]
    weight = (1 << (nf - 1 - np.asarray(patterns, np.int64))).astype(np.int64)
    u = np.empty((h, width), np.float32)
    ok = np.empty((h, width), bool)
    conf = np.empty((h, width), np.float32)
    _identify(pos, pol, con, lev, cnt, frames, np.asarray(slots, np.int64), np.float32(scale), weight,
              np.asarray(anchors, np.int64), table.astype(np.int64), np.float64(radius),
              np.float64(max_step), bool(average), bool(ghosts), boundary_u.astype(np.float64),
              u, ok, conf)
    return u, ok, conf
