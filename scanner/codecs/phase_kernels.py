"""Compiled per-pixel passes of the phase-shifting codec (numba).

``decode`` is the batch decoder: parallel over bands of image rows, it reads each
frame's row once and turns it, in row buffers that stay in cache, into the wrapped phase
of each fringe set (least squares over the N steps), its amplitude and modulation, the
Gray code of the periods, the unwrapped projector position (complementary Gray code or
heterodyne beats), the validity mask with its 3x3 neighbourhood tests and the
confidence; nothing whole-image is written but the results. ``finish`` does the same
from the sums and codes that ``fold`` and ``gray_bit`` accumulate frame by frame (the
live decoder). The rules are ``phaseshift``'s (its module docstring). Both paths
unwrap and mask through the same row passes; their sums differ in rounding only (the
batch pass combines symmetric steps first), and a 16-bit Gray code level exactly at the
threshold may read differently. ``complementary`` and ``heterodyne`` are the per-image
passes of ``phaseshift.complementary_unwrap`` and ``heterodyne_unwrap``.

``fold`` and ``gray_bit`` run on one thread: a frame is too little work for a parallel
loop on a busy machine (measured on the 2-core machine under load: 0.6 ms a fold serial,
6 ms parallel). ``decode`` and ``finish`` are parallel over rows and take
``kernels.PARALLEL_LOCK``. All of them let go of the GIL."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..kernels import PARALLEL_LOCK

GRAYCODE, MULTIFREQUENCY = 0, 1
BAND = 32  # image rows a decode task takes (plus one above and below for the 3x3 tests)
_FAR = 1e6  # stands for an unlit neighbour in the edge test (projector positions are smaller)
# prm: the float32 parameters of decode and finish, by index
MIN_MOD, SHADOW, SHADOW_REL, EDGE, PERIOD, LIMIT, INV_N = range(7)


# ---------------------------------------------------------------- live accumulation
@njit(cache=True, nogil=True)
def _fold(frame, scale, sums, j, sin_n, cos_n):
    for y in range(frame.shape[0]):
        s = sums[y, j, 0]
        c = sums[y, j, 1]
        m = sums[y, j, 2]
        row = frame[y]
        for x in range(frame.shape[1]):
            g = np.float32(row[x]) * scale
            s[x] += g * sin_n
            c[x] += g * cos_n
            m[x] += g


def new_sums(shape: tuple[int, int], nsets: int) -> np.ndarray:
    """Zeroed (H, sets, 3, W) float32 sine, cosine and plain sums for ``fold``: each
    image row's sums of every set lie together, as ``finish`` reads them."""
    h, w = shape
    return np.zeros((h, nsets, 3, w), np.float32)


def fold(frame: np.ndarray, scale: float, sums: np.ndarray, set_index: int, sin_n: float,
         cos_n: float) -> None:
    """Add one (H, W) grey frame times ``scale`` (to an 8-bit scale), times its step's
    sine and cosine and plain, to fringe set ``set_index`` of ``sums`` (``new_sums``)."""
    _fold(frame, np.float32(scale), sums, np.int64(set_index), np.float32(sin_n),
          np.float32(cos_n))


@njit(cache=True, nogil=True)
def _gray_bit(frame, scale, thr, codes, a, one):
    for y in range(frame.shape[0]):
        code = codes[y, a]
        for x in range(frame.shape[1]):
            code[x] |= one if np.float32(frame[y, x]) * scale > thr[y, x] else np.uint16(0)


def gray_bit(frame: np.ndarray, scale: float, thr: np.ndarray, codes: np.ndarray, axis: int,
             pos: int) -> None:
    """Set bit ``pos`` of axis ``axis`` of ``codes`` ((H, axes, W) uint16) where the grey
    frame times ``scale`` is above ``thr`` (float32, an 8-bit scale)."""
    _gray_bit(frame, np.float32(scale), thr, codes, np.int64(axis), np.uint16(1 << pos))


# ---------------------------------------------------------------- per-row passes
@njit(cache=True, inline="always")
def _atan2(y, x):
    """float32 atan2 within 2e-6 rad: octant reduction and a minimax polynomial on [0, 1]
    (libm's atan2 costs 40 times as much per pixel here)."""
    ax = abs(x)
    ay = abs(y)
    a = min(ax, ay) / max(max(ax, ay), np.float32(1e-30))
    z = a * a
    r = np.float32(-0.0117212)
    r = r * z + np.float32(0.05265332)
    r = r * z - np.float32(0.11643287)
    r = r * z + np.float32(0.19354346)
    r = r * z - np.float32(0.33262347)
    r = (r * z + np.float32(0.99997726)) * a
    if ay > ax:
        r = np.float32(0.5 * math.pi) - r
    if x < 0:
        r = np.float32(math.pi) - r
    return -r if y < 0 else r


@njit(cache=True, nogil=True)
def _fold_row(frames, y, idx, scale, sin, cos, s, c, m):
    """Sine, cosine and plain sums of row ``y`` of the frames ``idx`` (one per step of
    ``sin``, ``cos``), times ``scale``. Steps half a period apart have opposite sine and
    cosine, and with N a multiple of 4 steps mirrored about a quarter period the same
    sine and opposite cosine: their grey levels are combined first (whole numbers below
    2^24, exact in float32), so a 16-step set costs six multiplications a pixel, not 32."""
    n = idx.shape[0]
    w = s.shape[0]
    h = n // 2
    if n % 4 == 0:
        q = n // 4
        r0 = frames[idx[0], y]
        r1 = frames[idx[h], y]
        r2 = frames[idx[q], y]
        r3 = frames[idx[h + q], y]
        for x in range(w):  # steps 0, N/2: cosine +-1, sine 0; N/4, 3N/4: the other way
            a = np.float32(r0[x])
            b = np.float32(r1[x])
            cc = np.float32(r2[x])
            d = np.float32(r3[x])
            c[x] = a - b
            s[x] = cc - d
            m[x] = (a + b) + (cc + d)
        for j in range(1, q):  # steps j, N/2 - j, N/2 + j, N - j
            ra = frames[idx[j], y]
            rb = frames[idx[h - j], y]
            rc = frames[idx[h + j], y]
            rd = frames[idx[n - j], y]
            sj = sin[j]
            cj = cos[j]
            for x in range(w):
                a = np.float32(ra[x])
                b = np.float32(rb[x])
                cc = np.float32(rc[x])
                d = np.float32(rd[x])
                p = a - cc
                r = b - d
                s[x] += (p + r) * sj
                c[x] += (p - r) * cj
                m[x] += (a + b) + (cc + d)
    else:
        for x in range(w):
            s[x] = np.float32(0.0)
            c[x] = np.float32(0.0)
            m[x] = np.float32(0.0)
        if n % 2 == 0:
            for j in range(h):  # steps j, N/2 + j
                ra = frames[idx[j], y]
                rb = frames[idx[j + h], y]
                sj = sin[j]
                cj = cos[j]
                for x in range(w):
                    a = np.float32(ra[x])
                    b = np.float32(rb[x])
                    s[x] += (a - b) * sj
                    c[x] += (a - b) * cj
                    m[x] += a + b
        else:
            for j in range(n):
                ra = frames[idx[j], y]
                sj = sin[j]
                cj = cos[j]
                for x in range(w):
                    a = np.float32(ra[x])
                    s[x] += a * sj
                    c[x] += a * cj
                    m[x] += a
    if scale != 1:
        for x in range(w):
            s[x] *= scale
            c[x] *= scale
            m[x] *= scale


@njit(cache=True, nogil=True)
def _binary_row(gray, out):
    """Binary codes (float32) of a row of Gray codes (uint16)."""
    for x in range(gray.shape[0]):
        g = np.int64(gray[x])
        b = g ^ (g >> 1)
        b ^= b >> 2
        b ^= b >> 4
        b ^= b >> 8
        out[x] = np.float32(b)


@njit(cache=True, nogil=True)
def _code_row(frames, y, idx, nbits, thr, gray, code):
    """Binary code (float32) of the Gray code in row ``y`` of frames ``idx`` (most
    significant bit first; ``gray`` uint16 scratch): a bit is set where twice the grey
    level is above ``thr`` (white + black; for 8-bit frames exactly the live decoder's
    ``level > (white + black) / 2``)."""
    w = code.shape[0]
    for x in range(w):
        gray[x] = np.uint16(0)
    for k in range(nbits):
        ra = frames[idx[k], y]
        one = np.uint16(1 << (nbits - 1 - k))
        for x in range(w):
            gray[x] |= one if np.float32(2.0) * np.float32(ra[x]) > thr[x] else np.uint16(0)
    _binary_row(gray, code)


@njit(cache=True, inline="always")
def _phase_px(sx, cx, m, inv_n):
    """(wrapped phase in [0, 2 pi), amplitude B, modulation B / A) of a pixel's sine,
    cosine and plain sums."""
    two_pi = np.float32(2.0 * math.pi)
    p = _atan2(sx, cx)
    if p < 0:
        p += two_pi
    if p >= two_pi:
        p = np.float32(0.0)
    a = np.float32(2.0) * inv_n * np.sqrt(sx * sx + cx * cx)
    return p, a, a / max(m * inv_n, np.float32(1e-6))


@njit(cache=True, nogil=True)
def _phase_row(s, c, m, inv_n, min_mod, shadow, phase, amp, lit, conf):
    """Wrapped phase and amplitude B of one set's sums; ``lit`` loses the pixels with
    too little modulation B / A or fringe, ``conf`` keeps the weakest B / A."""
    for x in range(s.shape[0]):
        p, a, mod = _phase_px(s[x], c[x], m[x], inv_n)
        phase[x] = p
        amp[x] = a
        lit[x] &= (mod >= min_mod) & (np.float32(2.0) * a >= shadow)
        conf[x] = min(conf[x], mod)


@njit(cache=True, inline="always")
def _beat(a, b, sign):
    """Wrapped phase of the beat of two wrapped phases, in [0, 2 pi)."""
    d = (a - b) * sign
    return d + np.float32(2.0 * math.pi) if d < 0 else d


@njit(cache=True, inline="always")
def _nearest(est, phase):
    """The unwrapped phase nearest ``est`` of a wrapped ``phase``. (A product with 1 / 2 pi,
    not a division by 2 pi: they round apart only where ``est`` misses by half a turn,
    far beyond any tolerance.)"""
    two_pi = np.float32(2.0 * math.pi)
    return phase + two_pi * np.float32(np.rint((est - phase) * np.float32(1.0 / (2.0 * math.pi))))


@njit(cache=True, nogil=True)
def _heterodyne3_row(phases, sign, ratio, down, scales, top_cut, limit, u, ok):
    """``_heterodyne_row`` for three periods (the default) in one pass, the same
    arithmetic without per-pixel loops."""
    p0, p1, p2 = phases[0], phases[1], phases[2]
    g00, g01, g10 = sign[0, 0], sign[0, 1], sign[1, 0]
    r0, r1 = ratio[0], ratio[1]
    d1, d2 = down[1], down[2]
    w0, w1, w2 = scales[0], scales[1], scales[2]
    two_pi = np.float32(2.0 * math.pi)
    for x in range(u.shape[0]):
        e0 = _beat(p0[x], p1[x], g00)  # level 1
        e1 = _beat(p1[x], p2[x], g01)
        t = _beat(e0, e1, g10)  # level 2: spans the projector
        t = t - two_pi if t > top_cut else t  # noise below 0
        est = t * r1
        v = _nearest(est, e0)
        good = abs(est - v) <= limit
        est = v * r0
        v = _nearest(est, p0[x])
        good &= abs(est - v) <= limit
        acc = v * w0
        est = v * d1
        vi = _nearest(est, p1[x])
        good &= abs(est - vi) <= limit
        acc += vi * w1
        est = v * d2
        vi = _nearest(est, p2[x])
        good &= abs(est - vi) <= limit
        acc += vi * w2
        u[x] = acc - np.float32(0.5)
        ok[x] &= good


@njit(cache=True, inline="always")
def _unwrap_px(f, v2, period):
    """(position, inconsistent) of a pixel from its wrapped phase in periods ``f`` and
    the binary code ``v2`` of its half period (a whole number in float32): the period
    code ``k1`` or, in a period's first and last quarter, that of the complementary
    code ``k2``; inconsistent where they disagree where both are sure."""
    k1 = np.floor(v2 * np.float32(0.5))
    k2 = np.floor((v2 + np.float32(1.0)) * np.float32(0.5))  # period of x + P / 2
    k = k2 if f < np.float32(0.25) else (k2 - np.float32(1.0) if f > np.float32(0.75) else k1)
    d = k2 - k1
    bad = (((f > np.float32(0.125)) & (f < np.float32(0.375)) & (d != np.float32(0.0)))
           | ((f > np.float32(0.625)) & (f < np.float32(0.875)) & (d != np.float32(1.0))))
    return (k + f) * period - np.float32(0.5), bad


@njit(cache=True, nogil=True)
def _complementary_row(phase, code, period, u, ok):
    """Positions from a row of wrapped phases and Gray codes of half periods (uint16)
    into ``u`` (which holds the binary codes first); ``ok`` loses the inconsistent
    pixels."""
    inv = np.float32(1.0 / (2.0 * math.pi))
    _binary_row(code, u)
    for x in range(phase.shape[0]):
        uu, bad = _unwrap_px(phase[x] * inv, u[x], period)
        u[x] = uu
        ok[x] &= not bad


@njit(cache=True, nogil=True)
def _heterodyne_row(phases, sign, ratio, down, scales, top_cut, limit, beats, first, u, ok):
    """Positions from the wrapped phases (K, W) of the periods sorted ascending (beats
    up the pyramid, then unwrapped down it); ``ok`` loses the pixels where a level's
    estimate misses its wrapped phase by more than ``limit``. ``beats`` and ``first``
    are (K, W) scratch."""
    k, w = phases.shape
    two_pi = np.float32(2.0 * math.pi)
    for i in range(k):
        for x in range(w):
            beats[i, x] = phases[i, x]
    for x in range(w):
        first[0, x] = phases[0, x]
    for lv in range(1, k):  # beats of neighbours, level by level
        for i in range(k - lv):
            sg = sign[lv - 1, i]
            for x in range(w):
                d = (beats[i, x] - beats[i + 1, x]) * sg
                beats[i, x] = d + two_pi if d < 0 else d
        for x in range(w):
            first[lv, x] = beats[0, x]
    for x in range(w):  # u holds the unwrapped phase of the level on the way down
        a = first[k - 1, x]
        u[x] = a - two_pi if a > top_cut else a  # noise below 0
    for lv in range(k - 2, -1, -1):  # down to the finest period
        r = ratio[lv]
        for x in range(w):
            est = u[x] * r
            f = first[lv, x]
            a = _nearest(est, f)
            ok[x] &= abs(est - a) <= limit
            u[x] = a
    for x in range(w):  # beats holds the weighted sum of the periods' positions
        beats[0, x] = u[x] * scales[0]
    for i in range(1, k):  # the other periods, unwrapped from the finest
        dn = down[i]
        sc = scales[i]
        for x in range(w):
            est = u[x] * dn
            p = phases[i, x]
            ai = _nearest(est, p)
            ok[x] &= abs(est - ai) <= limit
            beats[0, x] += ai * sc
    for x in range(w):
        u[x] = beats[0, x] - np.float32(0.5)


@njit(cache=True, nogil=True)
def _graycode_row(s, c, m, code, inv_n, min_mod, shadow, period, top, amp, u, lit, ok, conf):
    """One axis of a row from its sums and binary codes, Gray-code unwrapped, in one pass
    (``_phase_row`` and ``_unwrap_px``); positions outside [-0.5, ``top``] are unlit."""
    inv = np.float32(1.0 / (2.0 * math.pi))
    for x in range(s.shape[0]):
        p, a, mod = _phase_px(s[x], c[x], m[x], inv_n)
        amp[x] = a
        uu, bad = _unwrap_px(p * inv, code[x], period)
        u[x] = uu
        ok[x] &= not bad
        lit[x] &= ((mod >= min_mod) & (np.float32(2.0) * a >= shadow)
                   & (uu >= np.float32(-0.5)) & (uu <= top))
        conf[x] = min(conf[x], mod)


@njit(cache=True, nogil=True)
def _unwrap_row(sums, codes, mode, sets, prm, axis_hi, top_cut, sign, ratio, down, scales,
                amp, u, lit, ok, conf, phases, beats, first):
    """One row from its sums (sets, 3, W) and binary codes (axes, W, float32):
    amplitudes (sets, W), positions (axes, W), lit, ok and the weakest modulation."""
    naxes, k = sets.shape
    w = lit.shape[0]
    for x in range(w):
        lit[x] = True
        ok[x] = True
        conf[x] = np.float32(np.inf)
    for a in range(naxes):
        if mode == GRAYCODE:
            j = sets[a, 0]
            _graycode_row(sums[j, 0], sums[j, 1], sums[j, 2], codes[a], prm[INV_N], prm[MIN_MOD],
                          prm[SHADOW], prm[PERIOD], axis_hi[a], amp[j], u[a], lit, ok, conf)
            continue
        for i in range(k):
            j = sets[a, i]
            _phase_row(sums[j, 0], sums[j, 1], sums[j, 2], prm[INV_N], prm[MIN_MOD], prm[SHADOW],
                       phases[i], amp[j], lit, conf)
        if k == 3:
            _heterodyne3_row(phases, sign, ratio, down, scales, top_cut[a], prm[LIMIT], u[a], ok)
        else:
            _heterodyne_row(phases, sign, ratio, down, scales, top_cut[a], prm[LIMIT], beats,
                            first, u[a], ok)
        ua = u[a]
        top = axis_hi[a]
        for x in range(w):
            lit[x] &= (ua[x] >= np.float32(-0.5)) & (ua[x] <= top)


@njit(cache=True, inline="always")
def _max3(t, x, w):
    return max(max(t[max(x - 1, 0)], t[x]), t[min(x + 1, w - 1)])


@njit(cache=True, inline="always")
def _min3(t, x, w):
    return min(min(t[max(x - 1, 0)], t[x]), t[min(x + 1, w - 1)])


@njit(cache=True, nogil=True)
def _emit_row(y, h, prm, amp, u, lit, ok, conf, big, small, out_u, out_valid, out_conf):
    """The results of image row ``y`` from the ring of three rows (``y % 3`` its slot):
    valid where lit and ok, as bright as ``SHADOW_REL`` of its brightest 3x3 neighbour
    and not at a depth edge (the positions of its lit 3x3 neighbours within ``EDGE``);
    NaN where not. Neighbours outside the image do not count."""
    s = y % 3
    sa = (y - 1) % 3 if y > 0 else s
    sb = (y + 1) % 3 if y < h - 1 else s
    w = lit.shape[1]
    valid = out_valid[y]
    for x in range(w):
        valid[x] = lit[s, x] & ok[s, x]
    rel = prm[SHADOW_REL]
    if rel > 0:
        for j in range(amp.shape[1]):
            a0 = amp[sa, j]
            a1 = amp[s, j]
            a2 = amp[sb, j]
            for x in range(w):
                big[x] = max(max(a0[x], a1[x]), a2[x])
            for x in range(1, w - 1):
                valid[x] &= a1[x] >= max(max(big[x - 1], big[x]), big[x + 1]) * rel
            for x in (0, w - 1):
                valid[x] &= a1[x] >= _max3(big, x, w) * rel
    edge = prm[EDGE]
    if edge > 0:
        far = np.float32(_FAR)
        l0 = lit[sa]
        l1 = lit[s]
        l2 = lit[sb]
        for a in range(u.shape[1]):
            u0 = u[sa, a]
            u1 = u[s, a]
            u2 = u[sb, a]
            for x in range(w):
                big[x] = max(max(u0[x] if l0[x] else -far, u1[x] if l1[x] else -far),
                             u2[x] if l2[x] else -far)
                small[x] = min(min(u0[x] if l0[x] else far, u1[x] if l1[x] else far),
                               u2[x] if l2[x] else far)
            for x in range(1, w - 1):
                valid[x] &= (max(max(big[x - 1], big[x]), big[x + 1])
                             - min(min(small[x - 1], small[x]), small[x + 1])) <= edge
            for x in (0, w - 1):
                valid[x] &= _max3(big, x, w) - _min3(small, x, w) <= edge
    nan = np.float32(np.nan)
    for a in range(u.shape[1]):
        ua = u[s, a]
        oa = out_u[a, y]
        for x in range(w):
            oa[x] = ua[x] if valid[x] else nan
    cf = out_conf[y]
    cs = conf[s]
    for x in range(w):
        cf[x] = min(max(cs[x], np.float32(0.0)), np.float32(1.0))


# ---------------------------------------------------------------- whole views
@njit(cache=True, nogil=True, parallel=True)
def _decode(frames, scale, white, black, fidx, gidx, nbits, sin, cos, mode, sets, prm, axis_hi,
            top_cut, sign, ratio, down, scales, out_u, out_valid, out_conf):
    h, w = white.shape
    nsets = fidx.shape[0]
    naxes, k = sets.shape
    for band in prange((h + BAND - 1) // BAND):
        y0 = band * BAND
        y1 = min(h, y0 + BAND)
        sums = np.empty((nsets, 3, w), np.float32)
        codes = np.zeros((naxes, w), np.float32)
        gray = np.empty(w, np.uint16)
        thr = np.empty(w, np.float32)
        amp = np.empty((3, nsets, w), np.float32)
        u = np.empty((3, naxes, w), np.float32)
        lit = np.empty((3, w), np.bool_)
        ok = np.empty((3, w), np.bool_)
        conf = np.empty((3, w), np.float32)
        phases = np.empty((k, w), np.float32)
        beats = np.empty((k, w), np.float32)
        first = np.empty((k, w), np.float32)
        big = np.empty(w, np.float32)
        small = np.empty(w, np.float32)
        for y in range(max(y0 - 1, 0), min(y1 + 1, h)):
            for j in range(nsets):
                _fold_row(frames, y, fidx[j], scale, sin, cos, sums[j, 0], sums[j, 1], sums[j, 2])
            if mode == GRAYCODE:
                wr = white[y]
                br = black[y]
                for x in range(w):  # twice the bit threshold, halfway between white and black
                    thr[x] = np.float32(wr[x]) + np.float32(br[x])
                for a in range(naxes):
                    _code_row(frames, y, gidx[a], nbits[a], thr, gray, codes[a])
            s = y % 3
            _unwrap_row(sums, codes, mode, sets, prm, axis_hi, top_cut, sign, ratio, down, scales,
                        amp[s], u[s], lit[s], ok[s], conf[s], phases, beats, first)
            if y - 1 >= y0:
                _emit_row(y - 1, h, prm, amp, u, lit, ok, conf, big, small, out_u, out_valid,
                          out_conf)
        if y1 == h:
            _emit_row(h - 1, h, prm, amp, u, lit, ok, conf, big, small, out_u, out_valid,
                      out_conf)


@njit(cache=True, nogil=True, parallel=True)
def _finish(sums, codes, mode, sets, prm, axis_hi, top_cut, sign, ratio, down, scales, out_u,
            out_valid, out_conf):
    h = sums.shape[0]
    w = sums.shape[3]
    nsets = sums.shape[1]
    naxes, k = sets.shape
    for band in prange((h + BAND - 1) // BAND):
        y0 = band * BAND
        y1 = min(h, y0 + BAND)
        amp = np.empty((3, nsets, w), np.float32)
        u = np.empty((3, naxes, w), np.float32)
        lit = np.empty((3, w), np.bool_)
        ok = np.empty((3, w), np.bool_)
        conf = np.empty((3, w), np.float32)
        phases = np.empty((k, w), np.float32)
        beats = np.empty((k, w), np.float32)
        first = np.empty((k, w), np.float32)
        big = np.empty(w, np.float32)
        small = np.empty(w, np.float32)
        binary = np.zeros((naxes, w), np.float32)
        for y in range(max(y0 - 1, 0), min(y1 + 1, h)):
            s = y % 3
            if mode == GRAYCODE:
                for a in range(naxes):
                    _binary_row(codes[y, a], binary[a])
            _unwrap_row(sums[y], binary, mode, sets, prm, axis_hi, top_cut, sign, ratio, down,
                        scales, amp[s], u[s], lit[s], ok[s], conf[s], phases, beats, first)
            if y - 1 >= y0:
                _emit_row(y - 1, h, prm, amp, u, lit, ok, conf, big, small, out_u, out_valid,
                          out_conf)
        if y1 == h:
            _emit_row(h - 1, h, prm, amp, u, lit, ok, conf, big, small, out_u, out_valid,
                      out_conf)


class Plan:
    """What ``decode`` and ``finish`` need to know of a codec's layout, as arrays: the
    fringe sets of each axis (sorted by period), the unwrapping and its constants, the
    mask parameters and each axis's extent."""

    def __init__(self, unwrap: str, steps: int, periods: tuple[float, ...],
                 levels: list[list[float]], extents: list[int], min_modulation: float,
                 shadow_threshold: float, shadow_threshold_rel: float, edge_px: float,
                 tolerance: float) -> None:
        k = len(periods)
        order = np.argsort(periods)
        self.mode = np.int64(GRAYCODE if unwrap == "graycode" else MULTIFREQUENCY)
        self.sets = np.array([[a * k + int(i) for i in order] for a in range(len(extents))], np.int64)
        delta = 2 * math.pi * np.arange(steps) / steps
        self.sin = np.sin(delta).astype(np.float32)
        self.cos = np.cos(delta).astype(np.float32)
        lam = levels[0]
        self.sign = np.zeros((max(1, k - 1), k), np.float32)
        for lv in range(1, len(levels)):
            below = levels[lv - 1]
            for i in range(len(levels[lv])):
                self.sign[lv - 1, i] = 1.0 if below[i] < below[i + 1] else -1.0
        self.ratio = np.array([levels[lv + 1][0] / levels[lv][0] for lv in range(len(levels) - 1)]
                              or [1.0], np.float32)
        self.down = np.array([lam[0] / p for p in lam], np.float32)
        weights = np.array([1.0 / p**2 for p in lam])
        self.scales = (weights / weights.sum() * np.array(lam) / (2 * math.pi)).astype(np.float32)
        top = levels[-1][0]
        self.top_cut = np.array([0.5 * (2 * math.pi * e / top + 2 * math.pi) for e in extents],
                                np.float32)
        self.axis_hi = np.array([e - 0.5 for e in extents], np.float32)
        prm = np.zeros(7, np.float32)
        prm[MIN_MOD], prm[SHADOW], prm[SHADOW_REL] = min_modulation, shadow_threshold, shadow_threshold_rel
        prm[EDGE], prm[PERIOD], prm[LIMIT] = edge_px, periods[0], 2 * math.pi * tolerance
        prm[INV_N] = 1.0 / steps
        self.prm = prm

    def outputs(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Empty (axes, H, W) positions, (H, W) validity and confidence."""
        h, w = shape
        return (np.empty((self.sets.shape[0], h, w), np.float32), np.empty((h, w), np.bool_),
                np.empty((h, w), np.float32))


def decode(frames: np.ndarray, scale: float, fidx: np.ndarray, gidx: np.ndarray,
           nbits: np.ndarray, plan: Plan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u (axes, H, W) NaN where invalid, valid, confidence) of an (N, H, W) grey stack
    (levels times ``scale`` on an 8-bit scale; white frame 0, black 1): ``fidx`` (sets,
    steps) are each fringe set's frames by step, ``gidx`` (axes, bits) each axis's Gray
    code frames most significant first, ``nbits`` how many (0 for multifrequency)."""
    u, valid, conf = plan.outputs(frames.shape[1:])
    with PARALLEL_LOCK:
        _decode(frames, np.float32(scale), frames[0], frames[1], fidx, gidx, nbits, plan.sin,
                plan.cos, plan.mode, plan.sets, plan.prm, plan.axis_hi, plan.top_cut, plan.sign,
                plan.ratio, plan.down, plan.scales, u, valid, conf)
    return u, valid, conf


def finish(sums: np.ndarray, codes: np.ndarray, plan: Plan
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``decode``'s results from the sums (``new_sums``) and the (H, axes, W) codes that
    ``fold`` and ``gray_bit`` accumulated."""
    u, valid, conf = plan.outputs((sums.shape[0], sums.shape[3]))
    with PARALLEL_LOCK:
        _finish(sums, codes, plan.mode, plan.sets, plan.prm, plan.axis_hi, plan.top_cut,
                plan.sign, plan.ratio, plan.down, plan.scales, u, valid, conf)
    return u, valid, conf


# ---------------------------------------------------------------- per-image passes
@njit(cache=True, nogil=True)
def _complementary(phase, code, period, u, ok):
    for y in range(phase.shape[0]):
        _complementary_row(phase[y], code[y], period, u[y], ok[y])


def complementary(phase: np.ndarray, code: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """The compiled ``phaseshift.complementary_unwrap`` of (H, W) planes: (u, consistent)."""
    u = np.empty(phase.shape, np.float32)
    ok = np.ones(phase.shape, np.bool_)
    _complementary(phase, code, np.float32(period), u, ok)
    return u, ok


@njit(cache=True, nogil=True)
def _heterodyne(phases, sign, ratio, down, scales, top_cut, limit, u, ok):
    k, h, w = phases.shape
    row = np.empty((k, w), np.float32)
    beats = np.empty((k, w), np.float32)
    first = np.empty((k, w), np.float32)
    for y in range(h):
        for i in range(k):
            row[i] = phases[i, y]
        _heterodyne_row(row, sign, ratio, down, scales, top_cut, limit, beats, first, u[y], ok[y])


def heterodyne(phases: list[np.ndarray], periods: tuple[float, ...], levels: list[list[float]],
               extent: int, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """The compiled ``phaseshift.heterodyne_unwrap`` of (H, W) planes: (u, consistent);
    ``levels`` is ``phaseshift.beat_pyramid(periods)``."""
    plan = Plan("multifrequency", 3, periods, levels, [extent], 0.0, 0.0, 0.0, 0.0, tolerance)
    stack = np.ascontiguousarray(np.stack([phases[i] for i in plan.sets[0]]))
    u = np.empty(stack.shape[1:], np.float32)
    ok = np.ones(stack.shape[1:], np.bool_)
    _heterodyne(stack, plan.sign, plan.ratio, plan.down, plan.scales, plan.top_cut[0],
                plan.prm[LIMIT], u, ok)
    return u, ok
