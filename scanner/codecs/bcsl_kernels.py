"""Compiled per-row passes of the (b,s)-BCSL decoder (scanner.codecs.bcsl).

Input per slide k: ``diff`` = positive - negative and ``total`` = positive + negative,
(s, H, W, 3) float32 on an 8-bit scale. Per channel I = u + r p, so ``diff`` is
r (2p - 1): its sign says whether the stripe's colour has that primary, whatever the
surface colour and ambient light; ``total`` is 2u + r at every pixel, boundary or not.

``boundaries``: per camera row, classify each pixel's stripe code (the sign pattern of
each slide's three channels, a palette colour per slide), find runs of one code, and
between two neighbouring runs whose codes form a boundary of the code (``table``) find
where each channel that changes sign crosses zero, interpolated linearly between the two
pixels around the crossing; the boundary's position is their mean weighted by slope
squared (inverse variance). (The centroid of the edge's pixel differences, exact for
any symmetric blur, was tried: on the sim rig it doubled the noise, 0.034 px RMS on the
plane against 0.018.) The pixel nearest the boundary gets the boundary's projector column,
moved by the local slope (projector columns per camera pixel, from the neighbouring
boundaries along the row) to that pixel's centre.

``texture``: per pixel and channel, r and u from the slides whose ``diff`` keeps its sign
over a window around the pixel (no stripe edge blurs it there); where every slide has an
edge in that channel, u (smooth ambient light) is interpolated along the row from the
nearest clean pixels and r = total - 2u.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

MAX_SPREAD_PX = 1.5  # the channels' crossings of one boundary lie this close together
SLOPE_RATIO = 1.5  # the slopes to the two neighbouring boundaries agree within this factor
CHAIN_RATIO = 2.0  # ... and the stripes beyond them are as wide within this factor
CLEAN_PX = 3  # a channel's sign constant over +- this many pixels: no stripe edge there
FILL_PX = 12  # how far along the row u is interpolated from clean pixels


@njit(cache=True, inline="always")
def _similar(a, b, ratio):
    return a > 0 and b > 0 and a <= ratio * b and b <= ratio * a


@njit(cache=True, nogil=True, parallel=True)
def _accumulate(image, scale, sign, diff, total):
    h, w, _ = image.shape
    for y in prange(h):
        for x in range(w):
            for c in range(3):
                v = np.float32(image[y, x, c]) * scale
                diff[y, x, c] += sign * v
                total[y, x, c] += v


def accumulate(image: np.ndarray, scale: float, positive: bool, diff: np.ndarray,
               total: np.ndarray) -> None:
    """Add an (H, W, 3) frame (levels times ``scale``) to one slide's ``diff`` (with the
    sign of a positive or negative slide) and ``total`` planes, (H, W, 3) float32."""
    _accumulate(np.ascontiguousarray(image), np.float32(scale), np.float32(1.0 if positive else -1.0),
                diff, total)


@njit(cache=True, inline="always")
def _sum_total(total, y, x):
    out = 0.0
    for k in range(total.shape[0]):
        for c in range(3):
            out += total[k, y, x, c]
    return out


@njit(cache=True, nogil=True, parallel=True)
def _boundaries(diff, total, class_of, palette, table, n_colors, min_contrast, min_run,
                max_gap, max_step, boundary_u, stripe_px, u_out, valid, conf, index):
    s, h, w, _ = diff.shape
    for y in prange(h):
        code = np.empty(w, np.int64)
        for x in range(w):
            c_all = 0
            ok = True
            for k in range(s):
                pattern = 0
                for c in range(3):
                    d = diff[k, y, x, c]
                    if abs(d) < min_contrast:
                        ok = False
                    if d > 0:
                        pattern |= 1 << c
                col = class_of[pattern]
                if col < 0:
                    ok = False
                c_all = c_all * n_colors + col
            code[x] = c_all if ok else -1
            u_out[y, x] = np.nan
            valid[y, x] = False
            conf[y, x] = 0.0
            index[y, x] = -1
        # runs of one code, at least min_run pixels long
        rs = np.empty(w, np.int64)
        re = np.empty(w, np.int64)
        rc = np.empty(w, np.int64)
        nr = 0
        x = 0
        while x < w:
            if code[x] < 0:
                x += 1
                continue
            x1 = x
            while x1 + 1 < w and code[x1 + 1] == code[x]:
                x1 += 1
            if x1 - x + 1 >= min_run:
                rs[nr], re[nr], rc[nr] = x, x1, code[x]
                nr += 1
            x = x1 + 1
        # boundaries between neighbouring runs
        bx = np.empty(w, np.float64)
        bj = np.empty(w, np.int64)
        bc = np.empty(w, np.float32)
        br = np.empty(w, np.int64)  # the boundary's left run
        nb = 0
        for i in range(nr - 1):
            xa, xb = re[i], rs[i + 1]
            if xb - xa - 1 > max_gap:
                continue
            j = table[rc[i], rc[i + 1]]
            if j < 0:
                continue
            xl = max(rs[i], xa - 2)  # plateau samples for the confidence
            xr = min(re[i + 1], xb + 2)
            sw = 0.0
            swp = 0.0
            pmin = 1e30
            pmax = -1e30
            cmin = 1.0
            for k in range(s):
                place = n_colors ** (s - 1 - k)
                la = (rc[i] // place) % n_colors
                ra = (rc[i + 1] // place) % n_colors
                num = 0.0
                den = 0.0
                for c in range(3):
                    num += abs(diff[k, y, xl, c]) + abs(diff[k, y, xr, c])
                    den += total[k, y, xl, c] + total[k, y, xr, c]
                    if palette[la, c] == palette[ra, c]:
                        continue
                    cw = 0.0
                    cwp = 0.0
                    for xx in range(xa, xb):
                        d0 = diff[k, y, xx, c]
                        d1 = diff[k, y, xx + 1, c]
                        if (d0 > 0) != (d1 > 0) and d0 != d1:
                            slope = abs(d0 - d1)
                            cw += slope
                            cwp += slope * (xx + d0 / (d0 - d1))
                    if cw == 0.0:
                        continue
                    p = cwp / cw
                    pmin = min(pmin, p)
                    pmax = max(pmax, p)
                    sw += cw * cw
                    swp += cw * cw * p
                if den > 0:
                    cmin = min(cmin, num / den)
                else:
                    cmin = 0.0
            if sw == 0.0 or pmax - pmin > MAX_SPREAD_PX:
                continue
            # the same surface on both sides: positive + negative (every primary lit
            # once) has no edge at a stripe boundary but steps at a depth edge; each
            # side's trend (an albedo gradient) is extrapolated to the middle
            p1 = max(rs[i], xa - 1)
            p2 = max(rs[i], xa - 3)
            q1 = min(re[i + 1], xb + 1)
            q2 = min(re[i + 1], xb + 3)
            mid = 0.5 * (xa + xb + 1)
            sp1 = _sum_total(total, y, p1)
            sq1 = _sum_total(total, y, q1)
            left = sp1
            right = sq1
            if p2 < p1:
                left += (sp1 - _sum_total(total, y, p2)) / (p1 - p2) * (mid - p1)
            if q2 > q1:
                right += (_sum_total(total, y, q2) - sq1) / (q2 - q1) * (mid - q1)
            if abs(left - right) > max_step * 0.5 * (sp1 + sq1):
                continue
            bx[nb] = swp / sw
            bj[nb] = j
            bc[nb] = max(0.0, min(1.0, cmin))
            br[nb] = i
            nb += 1
        # each boundary's projector column at the nearest pixel centre; its neighbours
        # across the stripes either side (sharing a run with it) must be the next
        # boundaries of the code, and one of them gives the local slope
        for i in range(nb):
            j = bj[i]
            s1 = 0.0
            s2 = 0.0
            have1 = False
            have2 = False
            if i > 0 and br[i - 1] == br[i] - 1:
                if abs(bj[i - 1] - j) != 1 or bx[i] <= bx[i - 1]:
                    continue  # one stripe between two boundaries that are not neighbours
                s1 = (boundary_u[j] - boundary_u[bj[i - 1]]) / (bx[i] - bx[i - 1])
                have1 = True
            if i + 1 < nb and br[i + 1] == br[i] + 1:
                if abs(bj[i + 1] - j) != 1 or bx[i + 1] <= bx[i]:
                    continue
                s2 = (boundary_u[bj[i + 1]] - boundary_u[j]) / (bx[i + 1] - bx[i])
                have2 = True
            # the stripe beyond each neighbour as wide as the one next to this boundary
            # (within a factor of 2): a stripe cut short by a depth edge, on a surface
            # whose far part shows the next stripe of the code, fails it
            if have1 and i > 1 and br[i - 2] == br[i] - 2 and not _similar(
                    bx[i - 1] - bx[i - 2], bx[i] - bx[i - 1], CHAIN_RATIO):
                continue
            if have2 and i + 2 < nb and br[i + 2] == br[i] + 2 and not _similar(
                    bx[i + 2] - bx[i + 1], bx[i + 1] - bx[i], CHAIN_RATIO):
                continue
            if have1 and have2:
                ratio = s1 / s2
                if not (1.0 / SLOPE_RATIO <= ratio <= SLOPE_RATIO):
                    continue  # a depth edge beside it: no one slope
                d1 = bx[i] - bx[i - 1]
                d2 = bx[i + 1] - bx[i]
                slope = (s1 * d2 + s2 * d1) / (d1 + d2)  # the parabola's through all three
            elif have1:
                slope = s1
            elif have2:
                slope = s2
            else:
                continue
            # both stripes beside the boundary at least half as wide as the slope says
            # (a stripe cut short by a depth edge: the crossing may be that edge)
            r = br[i]
            half = 0.5 * stripe_px / abs(slope)
            if re[r] - rs[r] + 1 + max_gap < half or re[r + 1] - rs[r + 1] + 1 + max_gap < half:
                continue
            x0 = int(np.floor(bx[i] + 0.5))
            if x0 < 0 or x0 >= w:
                continue
            u_out[y, x0] = np.float32(boundary_u[j] + (x0 - bx[i]) * slope)
            valid[y, x0] = True
            conf[y, x0] = bc[i]
            index[y, x0] = j


def boundaries(diff: np.ndarray, total: np.ndarray, class_of: np.ndarray, palette: np.ndarray,
               table: np.ndarray, min_contrast: float, min_run: int, max_gap: int, max_step: float,
               boundary_u: np.ndarray, stripe_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, valid, confidence) per camera pixel: sub-pixel projector columns at the pixel
    nearest each identified boundary (NaN elsewhere). ``class_of`` (8,): palette colour of
    each sign pattern (bit c set where channel c is positive; -1: none), ``palette``
    (b, 3) 0/1, ``table`` the code's boundary table, ``boundary_u`` (boundaries,) the
    projector column of each boundary, ``stripe_px`` the stripes' width in projector
    columns. A boundary is kept when positive + negative steps by at most ``max_step``
    (a fraction of its mean) across it (more: a depth edge), when the runs beside it are each at least half a
    stripe wide (by the local slope) and any boundary across either run is its
    neighbour in the code, and when the same boundary is found within two pixels in the
    row above or below. Confidence: the weakest slide's |diff| over total
    on both sides of the boundary (1 without ambient light)."""
    _, h, w, _ = diff.shape
    u = np.empty((h, w), np.float32)
    ok = np.empty((h, w), bool)
    conf = np.empty((h, w), np.float32)
    index = np.empty((h, w), np.int32)
    _boundaries(diff, total, class_of.astype(np.int64), palette.astype(np.int64),
                table.astype(np.int64), np.int64(palette.shape[0]), np.float32(min_contrast),
                np.int64(min_run), np.int64(max_gap), np.float64(max_step), boundary_u.astype(np.float64),
                np.float64(stripe_px), u, ok, conf, index)
    lone = ok & ~_continued(index)
    u[lone] = np.nan
    ok &= ~lone
    conf[lone] = 0.0
    return u, ok, conf


def _continued(index: np.ndarray) -> np.ndarray:
    """Where the boundary found at a pixel is found again in the row above or below,
    within two pixels: a stripe boundary is a curve across rows; a coincidence of codes at
    a depth edge seldom lasts."""
    h, w = index.shape
    pad = np.full((h + 2, w + 4), -1, np.int32)
    pad[1:-1, 2:-2] = index
    hit = np.zeros((h, w), bool)
    for dy in (0, 2):
        for dx in range(5):
            hit |= pad[dy:dy + h, dx:dx + w] == index
    return hit & (index >= 0)


@njit(cache=True, nogil=True, parallel=True)
def _texture(diff, total, factor, out_scale, full, r_img, u_img):
    s, h, w, _ = diff.shape
    for y in prange(h):
        r_out = np.zeros((w, 3), np.float64)
        u_out = np.zeros((w, 3), np.float64)
        clean = np.zeros((w, 3), np.bool_)
        # per slide and channel: sign changes to the left of each pixel (prefix counts)
        cum = np.zeros((s, 3, w + 1), np.int32)
        for k in range(s):
            for c in range(3):
                for x in range(w - 1):
                    flip = (diff[k, y, x, c] > 0) != (diff[k, y, x + 1, c] > 0)
                    cum[k, c, x + 1] = cum[k, c, x] + (1 if flip else 0)
                cum[k, c, w] = cum[k, c, w - 1]
        for x in range(w):
            x0 = max(0, x - CLEAN_PX)
            x1 = min(w - 1, x + CLEAN_PX)
            for c in range(3):
                rsum = 0.0
                usum = 0.0
                n = 0
                for k in range(s):
                    if cum[k, c, x1] - cum[k, c, x0] != 0:
                        continue  # an edge in this channel within CLEAN_PX
                    pattern = 0
                    for cc in range(3):
                        if diff[k, y, x, cc] > 0:
                            pattern |= 1 << cc
                    r = abs(diff[k, y, x, c]) * factor[pattern, c]
                    rsum += r
                    usum += 0.5 * (total[k, y, x, c] - r)
                    n += 1
                if n > 0:
                    r_out[x, c] = rsum / n
                    u_out[x, c] = usum / n
                    clean[x, c] = True
        left = np.empty(w, np.int64)  # nearest clean pixel to the left (-1: none)
        right = np.empty(w, np.int64)
        for c in range(3):
            last = -1
            for x in range(w):
                left[x] = last
                if clean[x, c]:
                    last = x
            last = -1
            for x in range(w - 1, -1, -1):
                right[x] = last
                if clean[x, c]:
                    last = x
            for x in range(w):
                if clean[x, c]:
                    continue
                tsum = 0.0
                for k in range(s):
                    tsum += total[k, y, x, c]
                tmean = tsum / s
                xl = left[x] if left[x] >= 0 and x - left[x] <= FILL_PX else -1
                xr = right[x] if right[x] >= 0 and right[x] - x <= FILL_PX else -1
                if xl >= 0 and xr >= 0:
                    t = (x - xl) / (xr - xl)
                    amb = (1 - t) * u_out[xl, c] + t * u_out[xr, c]
                elif xl >= 0:
                    amb = u_out[xl, c]
                elif xr >= 0:
                    amb = u_out[xr, c]
                else:  # no clean pixel near: the slides' own |diff| (edge-blurred)
                    rsum = 0.0
                    for k in range(s):
                        rsum += abs(diff[k, y, x, c])
                    amb = 0.5 * (tmean - rsum / s)
                u_out[x, c] = amb
                r_out[x, c] = max(0.0, tmean - 2 * amb)
        for x in range(w):  # at the frames' depth, rounded half to even (halves are common)
            for c in range(3):
                r_img[y, x, c] = min(full, max(0.0, np.rint(r_out[x, c] * out_scale)))
                u_img[y, x, c] = min(full, max(0.0, np.rint(u_out[x, c] * out_scale)))


def texture(diff: np.ndarray, total: np.ndarray, factor: np.ndarray, dtype: np.dtype
            ) -> tuple[np.ndarray, np.ndarray]:
    """(r, u) per pixel and channel, (H, W, 3) images of ``dtype`` (uint8 or uint16, the
    frames'; ``diff`` and ``total`` are on an 8-bit scale): the light a full-white
    projection adds (white minus black) and the unlit level (ambient and the projector's
    black). ``factor`` (8, 3): r = |diff| * factor[sign pattern, c] (the colour mixing's
    correction; ones for pure primaries)."""
    _, h, w, _ = diff.shape
    dtype = np.dtype(dtype)
    full = float(np.iinfo(dtype).max)
    r = np.empty((h, w, 3), dtype)
    u = np.empty((h, w, 3), dtype)
    _texture(diff, total, factor.astype(np.float64), full / 255.0, full, r, u)
    return r, u
