"""Compiled per-pixel kernels of the hot path: Gray code decoding and triangulation.

numpy needs about ten whole-array passes per Gray code bit pair and some twenty-five per
triangulated point, each reading and writing memory; these kernels do each pixel's work
in one pass, compiled to machine code by numba (no interpreter in any pixel loop) and
parallel over image rows. bench/decode.py measures them against the floor (one read of
the frame stack).

Calls are serialised by one lock (``PARALLEL_LOCK``, which other compiled modules take
too): the kernels already use every core, and numba's default thread pool must not be
entered from two Python threads at once.
"""

from __future__ import annotations

import os
import threading

import numba
import numpy as np
from numba import njit, prange

from .point_buffers import PointBuffers

if "NUMBA_THREADING_LAYER_PRIORITY" not in os.environ:
    # OpenMP (libgomp, installed by setup) first: a bundled older TBB only earns a warning
    numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]
_LOCK = threading.Lock()
PARALLEL_LOCK = _LOCK  # held by every parallel numba call in the process (sim.raycast too)

RAY_RAY, RAY_PLANE = 0, 1
MAX_PIXELS = 2**31 - 1  # camera pixels: a flat pixel index (PointCloud.pixels) is an int32
MAX_CODE = 2**15  # projector columns and rows: the codes run in 16-bit lanes (_binary_code)
BAND = 32  # image rows a decode task takes through all bit pairs: long reads, state in cache


# ------------------------------------------------------------------ Gray code decoding
@njit(cache=True, inline="always")
def _accumulate_row(pat, inv, thr, code, unrel, minc, one):
    """Fold one bit pair of one row into its code, unreliable-bit and weakest-contrast rows."""
    for x in range(pat.shape[0]):
        a = pat[x]
        b = inv[x]
        d = np.uint8(max(a, b) - min(a, b))
        code[x] |= one & np.uint16(-np.int16(a > b))
        unrel[x] |= one & np.uint16(-np.int16(d < thr[x]))
        minc[x] = min(minc[x], d)


@njit(cache=True, inline="always")
def _binary_code(gray, unrel, size, robust):
    """Binary code of a Gray code (16 bits: the code planes are uint16, ``size`` too) and
    whether the pixel is kept by the reliability rule.

    ``robust``: a pixel whose only unreliable bit is the one that flips between its code
    and the neighbouring code (a stripe-boundary pixel) is kept, as either value of that
    bit gives one of the two; otherwise any unreliable bit rejects it (OpenCV's rule).
    Every step is cast back to uint16 (numba widens integer arithmetic to 64 bits), so
    that a row of these vectorises in 16-bit lanes, four times as many a vector."""
    u16 = np.uint16
    b = u16(gray)
    b = u16(b ^ u16(b >> u16(1)))
    b = u16(b ^ u16(b >> u16(2)))
    b = u16(b ^ u16(b >> u16(4)))
    b = u16(b ^ u16(b >> u16(8)))
    m = u16(unrel)
    low = u16(b & u16(u16(m + m) - u16(1)))  # m = 0: all ones
    boundary = robust & (u16(m & u16(m - u16(1))) == u16(0)) & ((low == u16(m - u16(1))) | (low == m))
    return b, ((m == u16(0)) | boundary) & (b < size)


@njit(cache=True, inline="always")
def _finish_row(code, unrel, minc, lit, contrast, sizes, robust, u, v, valid, conf):
    """Codes, validity (shadow mask, reliability rule, code range) and confidence (the
    weakest bit's contrast over white - black) of one row."""
    nan = np.float32(np.nan)
    two_axes = sizes.shape[0] > 1
    size0 = np.uint16(sizes[0])
    size1 = np.uint16(sizes[1] if two_axes else 0)
    for x in range(code.shape[1]):
        b0, ok = _binary_code(code[0, x], unrel[0, x], size0, robust)
        ok &= lit[x]
        if two_axes:
            b1, ok1 = _binary_code(code[1, x], unrel[1, x], size1, robust)
            ok &= ok1
            v[x] = np.float32(b1) if ok else nan
        valid[x] = ok
        u[x] = np.float32(b0) if ok else nan
        c = np.float32(max(contrast[x], 1))
        conf[x] = min(np.float32(minc[x]) / c, np.float32(1.0)) if ok else np.float32(0.0)


@njit(cache=True, nogil=True, parallel=True)
def _gray_decode(frames, pair_frame, pair_axis, pair_bit, thr, lit, contrast, sizes, robust,
                 u, v, valid, conf):
    h, w = thr.shape
    naxes = sizes.shape[0]
    for block in prange((h + BAND - 1) // BAND):
        y0 = block * BAND
        n = min(h, y0 + BAND) - y0
        code = np.zeros((naxes, n, w), np.uint16)
        unrel = np.zeros((naxes, n, w), np.uint16)
        minc = np.full((n, w), 255, np.uint8)
        for p in range(pair_frame.shape[0]):
            i = pair_frame[p]
            ax = pair_axis[p]
            one = np.uint16(pair_bit[p])
            for r in range(n):
                y = y0 + r
                _accumulate_row(frames[i, y], frames[i + 1, y], thr[y], code[ax, r], unrel[ax, r],
                                minc[r], one)
        for r in range(n):
            y = y0 + r
            _finish_row(code[:, r], unrel[:, r], minc[r], lit[y], contrast[y], sizes, robust, u[y],
                        v[y], valid[y], conf[y])


@njit(cache=True, nogil=True, parallel=True)
def _gray_accumulate(pat, inv, thr, code, unrel, minc, one):
    for y in prange(thr.shape[0]):
        _accumulate_row(pat[y], inv[y], thr[y], code[y], unrel[y], minc[y], np.uint16(one))


@njit(cache=True, nogil=True, parallel=True)
def _gray_finish(code, unrel, minc, lit, contrast, sizes, robust, u, v, valid, conf):
    for y in prange(lit.shape[0]):
        _finish_row(code[:, y], unrel[:, y], minc[y], lit[y], contrast[y], sizes, robust, u[y],
                    v[y], valid[y], conf[y])


def gray_decode(frames: np.ndarray, pair_frame: np.ndarray, pair_axis: np.ndarray,
                pair_bit: np.ndarray, thr: np.ndarray, lit: np.ndarray, contrast: np.ndarray,
                sizes: np.ndarray, robust: bool, u: np.ndarray, v: np.ndarray, valid: np.ndarray,
                conf: np.ndarray) -> None:
    """Decode a whole (N, H, W) uint8 stack row by row into ``u, v, valid, conf``.

    Pair ``p`` is frames ``pair_frame[p]`` (pattern) and ``+1`` (inverse), giving bit
    ``pair_bit[p]`` of the Gray code of axis ``pair_axis[p]``; ``thr`` is each pixel's
    bit threshold, ``lit`` its shadow mask, ``contrast`` white - black; ``sizes`` the
    projector size per axis (codes at or beyond it are invalid)."""
    with _LOCK:
        _gray_decode(frames, pair_frame, pair_axis, pair_bit, thr, lit, contrast, sizes, robust,
                     u, v, valid, conf)


def gray_accumulate(pat: np.ndarray, inv: np.ndarray, thr: np.ndarray, code: np.ndarray,
                    unrel: np.ndarray, minc: np.ndarray, one: int) -> None:
    """Fold one (pattern, inverse) frame pair into whole-image uint16 code and
    unreliable-bit planes (bit ``one``) and the uint8 weakest-contrast plane."""
    with _LOCK:
        _gray_accumulate(pat, inv, thr, code, unrel, minc, one)


def gray_finish(code: np.ndarray, unrel: np.ndarray, minc: np.ndarray, lit: np.ndarray,
                contrast: np.ndarray, sizes: np.ndarray, robust: bool, u: np.ndarray,
                v: np.ndarray, valid: np.ndarray, conf: np.ndarray) -> None:
    """Finish whole-image (axes, H, W) code planes accumulated by ``gray_accumulate``."""
    with _LOCK:
        _gray_finish(code, unrel, minc, lit, contrast, sizes, robust, u, v, valid, conf)


# ------------------------------------------------------------------ triangulation
# Geometry is float64 where it cancels: the cross products of nearly parallel rays, the
# depth along the camera ray, the Newton steps onto curved columns. Tables and outputs
# stay float32. A product of two float32 numbers is exact in float64, so a cross product
# of float32 rays computed in float64 keeps every digit the tables hold.
# fastmath: fused multiply-add only (exact products stay exact; NaN and infinity keep
# their meaning). error_model="numpy": a division by zero gives inf or NaN, rejected as
# such, instead of raising, and without that per-division check loops can vectorise.
FASTMATH = {"contract"}
NEWTON_STEPS = 2  # ray-plane on a curved column, see _column_newton


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _closest(d0, d1, d2, p0, p1, p2, c0, c1, c2, max_gap2):
    """Camera ray d (from the origin, unit) against the projector ray p from C (any
    length): (kept, s, gap) with s the distance along d of its point closest to the
    projector ray (float32) and gap the rays' distance there, |C . (d x p)| / |d x p|
    (float32, 0 where not kept); kept where the rays cross (d x p != 0: p = 0 is no
    ray), ahead of the camera and within ``max_gap2`` (the squared largest gap).

    Cross-product form, s = ((C x p) . (d x p)) / |d x p|^2, float64: no 1 - (d . p)^2
    cancellation for nearly parallel rays. One division a point (the reciprocal of
    |d x p|^2, for s and the squared gap) and the gap's root in float32, where it ends:
    division and root are the slow vector operations of this loop."""
    x0 = d1 * p2 - d2 * p1
    x1 = d2 * p0 - d0 * p2
    x2 = d0 * p1 - d1 * p0
    w0 = c1 * p2 - c2 * p1
    w1 = c2 * p0 - c0 * p2
    w2 = c0 * p1 - c1 * p0
    den = x0 * x0 + x1 * x1 + x2 * x2
    num = c0 * x0 + c1 * x1 + c2 * x2
    num2 = num * num
    inv = 1.0 / den
    s = (w0 * x0 + w1 * x1 + w2 * x2) * inv
    kept = (den > 0.0) & (num2 <= max_gap2 * den) & (s > 0.0)
    gap = np.sqrt(np.float32(num2 * inv)) if kept else np.float32(0.0)
    return kept, np.float32(s), gap


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _cell(n, x):
    """Left table index and fraction of coordinate ``x`` on an axis of ``n`` samples:
    clamped to half a pixel beyond the outer centres (the projector image's edge), and
    interpolated linearly, extrapolated in that outer half pixel."""
    x = min(max(np.float64(x), -0.5), n - 0.5)
    i0 = min(max(np.int64(np.floor(x)), 0), max(n - 2, 0))
    return i0, x - i0


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _cell32(n, x):
    """``_cell`` in float32 (column planes)."""
    x = min(max(x, np.float32(-0.5)), np.float32(n - 0.5))
    i0 = min(max(np.int64(np.floor(x)), 0), max(n - 2, 0))
    return i0, x - np.float32(i0)


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _ray(x, y, lens):
    """The projector ray (float64, camera frame, unit projector depth) of projector-frame
    coordinates (x', y'): x' times the projector's x axis plus y' times its y axis plus
    its z axis (the rows of proj_from_cam's rotation, ``lens[:9]``). The one form both
    triangulation paths use, so they round alike."""
    return (x * lens[0] + y * lens[3] + lens[6], x * lens[1] + y * lens[4] + lens[7],
            x * lens[2] + y * lens[5] + lens[8])


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _bilinear_ray(rays, x, y, lens):
    """Projector ray (float64; only its direction matters) at sub-pixel (x, y) of an
    (H, W, 2) table of (x', y') (``_ray``); rays of unit projector depth make this exact
    for a pinhole (the ray is affine in (x', y'), so interpolating them is interpolating
    the rays)."""
    h, w = rays.shape[0], rays.shape[1]
    x0, fx = _cell(w, x)
    y0, fy = _cell(h, y)
    x1 = min(x0 + 1, w - 1)
    y1 = min(y0 + 1, h - 1)
    r0 = np.float64(rays[y0, x0, 0]) * (1 - fx) + np.float64(rays[y0, x1, 0]) * fx
    r1 = np.float64(rays[y0, x0, 1]) * (1 - fx) + np.float64(rays[y0, x1, 1]) * fx
    q0 = np.float64(rays[y1, x0, 0]) * (1 - fx) + np.float64(rays[y1, x1, 0]) * fx
    q1 = np.float64(rays[y1, x0, 1]) * (1 - fx) + np.float64(rays[y1, x1, 1]) * fx
    return _ray(r0 + (q0 - r0) * fy, r1 + (q1 - r1) * fy, lens)


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _column_newton(d0, d1, d2, s, u, lens):
    """Distance along the camera ray d where the projector's (distorted) column
    coordinate is ``u``: ``NEWTON_STEPS`` Newton steps from ``s``, the point on the
    column's best-fit plane (off the curved column by up to about a pixel; on the sim
    rig the first step leaves under 1e-3 pixel, the second reaches float32's resolution;
    tests/test_triangulation.py finds it converged down to a 0.6 degree triangulation
    angle).

    ``lens`` (a tuple: no array a loop writes can alias it) holds the projector:
    proj_from_cam R (row-major) and t, fx, cx and OpenCV's k1 k2 p1 p2 k3 (the model
    ``scanner.optics.Lens.project`` evaluates). No branches and no table reads, so a
    row of these vectorises."""
    q0 = lens[0] * d0 + lens[1] * d1 + lens[2] * d2  # the ray in the projector frame
    q1 = lens[3] * d0 + lens[4] * d1 + lens[5] * d2
    q2 = lens[6] * d0 + lens[7] * d1 + lens[8] * d2
    k1, k2, p1, p2, k3 = lens[14], lens[15], lens[16], lens[17], lens[18]
    xu = (u - lens[13]) * (1.0 / lens[12])  # the column's distorted normalised x (the
    # reciprocal is the same for every pixel: a loop computes it once, no division a pixel)
    for _ in range(NEWTON_STEPS):
        iz = 1.0 / (s * q2 + lens[11])
        x = (s * q0 + lens[9]) * iz
        y = (s * q1 + lens[10]) * iz
        dx = (q0 - x * q2) * iz  # d(x, y)/ds
        dy = (q1 - y * q2) * iz
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dradial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)  # d radial / d r2
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        dxd = ((radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x) * dx
               + (2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y) * dy)
        s -= (xd - xu) / dxd
    return s


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _plane(d0, d1, d2, planes, u):
    """Distance along the camera ray d (float32) to the plane of column ``u``, the
    planes of its two neighbouring columns interpolated linearly (exact for a pinhole
    projector, see ``Triangulator``). float32 suffices: the ray meets the plane at a
    large angle, nothing cancels."""
    i0, f = _cell32(planes.shape[1], u)
    i1 = min(i0 + 1, planes.shape[1] - 1)
    e = np.float32(1.0) - f
    n0 = planes[0, i0] * e + planes[0, i1] * f
    n1 = planes[1, i0] * e + planes[1, i1] * f
    n2 = planes[2, i0] * e + planes[2, i1] * f
    n3 = planes[3, i0] * e + planes[3, i1] * f
    return _plane_distance(d0, d1, d2, n0, n1, n2, n3)


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _plane_distance(d0, d1, d2, n0, n1, n2, n3):
    """Distance along the camera ray d (float32) to the plane n . x + n3 = 0."""
    return -n3 / (d0 * n0 + d1 * n1 + d2 * n2)


@njit(cache=True, nogil=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _meet(w, method, cam0, cam1, cam2, proj, proj_rays, planes, center, lens, u, v, valid,
          max_gap2, subpixel, curved, keep, dist, gap):
    """Every pixel's point; returns the kept count per row.

    Each row runs in passes: table lookups (scalar: they gather) into a row of scratch,
    then the float64 geometry, branch-free over 1-d row slices so that LLVM vectorises
    it (2-d indexing, a branch, or writing an array the loop reads keeps it from that).
    Ray-ray: the closest point of the camera ray d to the projector ray p; the gap is
    |C . (d x p)| / |d x p| (C: the projector centre). Ray-plane: the camera ray meets
    the decoded column's plane (``_plane``); ``curved``: that point then moves onto the
    column's curved surface (``_column_newton``).

    Decoded coordinates are not trusted: a pixel counts only where it is valid and its
    (u, v) (ray-plane: its u) lies on the projector image, -0.5 to size - 0.5 (NaN does
    not); any other is dropped, so no table is read out of bounds (numba does not check
    indices) and no edge ray stands in for a coordinate beyond the edge."""
    rows = valid.shape[0] // w
    hp, wp = proj_rays.shape[0], proj_rays.shape[1]
    u_mid, v_mid = np.float32((wp - 1) / 2), np.float32((hp - 1) / 2)  # |x - mid| <= size / 2
    u_half, v_half = np.float32(wp / 2), np.float32(hp / 2)
    counts = np.zeros(rows, np.int64)
    c0, c1, c2 = center[0], center[1], center[2]
    for r in prange(rows):
        a, b = r * w, (r + 1) * w
        d0, d1, d2 = cam0[a:b], cam1[a:b], cam2[a:b]
        ok, ur, vr = valid[a:b], u[a:b], v[a:b]
        kr, sr, gr = keep[a:b], dist[a:b], gap[a:b]
        n = 0
        if method == RAY_RAY:
            p = np.zeros((3, w))  # the projector ray of each pixel (zero where not used)
            for j in range(w):
                x, y = ur[j], vr[j]
                if ok[j] & (abs(x - u_mid) <= u_half) & (abs(y - v_mid) <= v_half):
                    if subpixel:
                        p[0, j], p[1, j], p[2, j] = _bilinear_ray(proj_rays, x, y, lens)
                    else:  # truncation maps -0.5 .. size - 0.5 onto 0 .. size - 1
                        k = np.int64(y) * wp + np.int64(x)
                        p[0, j], p[1, j], p[2, j] = _ray(np.float64(proj[k, 0]),
                                                         np.float64(proj[k, 1]), lens)
            p0, p1, p2 = p[0], p[1], p[2]
            for j in range(w):
                k, sr[j], gr[j] = _closest(np.float64(d0[j]), np.float64(d1[j]), np.float64(d2[j]),
                                           p0[j], p1[j], p2[j], c0, c1, c2, max_gap2)
                kr[j] = k
                n += k
        else:
            s0 = np.empty(w)  # where the camera ray meets the column's plane
            for j in range(w):
                x = ur[j]
                used = ok[j] & (abs(x - u_mid) <= u_half)
                s0[j] = _plane(d0[j], d1[j], d2[j], planes, x) if used else -1.0
            if curved:
                for j in range(w):
                    sr[j] = np.float32(_column_newton(np.float64(d0[j]), np.float64(d1[j]),
                                                      np.float64(d2[j]), s0[j],
                                                      np.float64(ur[j]), lens))
            else:
                for j in range(w):
                    sr[j] = np.float32(s0[j])
            for j in range(w):
                k = (s0[j] > 0.0) & (sr[j] > 0.0) & (abs(sr[j]) < np.inf)
                kr[j] = k
                gr[j] = 0.0
                n += k
        counts[r] = n
    return counts


@njit(cache=True, nogil=True, parallel=True)
def _compact(w, offsets, keep, dist, gap, cam, texture, points, colors, pixels, gaps):
    """Kept points, in pixel order, at each row's offset."""
    for r in prange(offsets.shape[0] - 1):
        j = offsets[r]
        for i in range(r * w, (r + 1) * w):
            if keep[i]:
                s = dist[i]
                for k in range(3):
                    points[j, k] = cam[k, i] * s
                    colors[j, k] = texture[i, k]
                pixels[j] = np.int32(i)
                gaps[j] = gap[i]
                j += 1


_scratch: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def triangulate_pixels(width: int, method: int, cam: np.ndarray, proj: np.ndarray,
                       proj_rays: np.ndarray, planes: np.ndarray, center: np.ndarray,
                       lens: tuple[float, ...], u: np.ndarray, v: np.ndarray, valid: np.ndarray,
                       texture: np.ndarray, max_gap_mm: float, subpixel: bool, curved: bool
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Points (n, 3) float32, colours (n, 3) uint8, int32 camera pixel indices and ray
    gaps, in pixel order.

    ``cam`` (3, H*W): unit camera ray per pixel; ``proj`` (Hp*Wp, 2): projector ray per
    integer pixel, of unit depth along the projector's optical axis, as its (x', y') in
    the projector frame (``_ray``); ``proj_rays`` (Hp, Wp, 2) the same, for sub-pixel codes; ``planes``
    (4, Wp): plane (n, -n . C) of each projector column, oriented and scaled alike;
    ``center`` C (float64), the projector centre; all in the camera frame. ``curved``:
    the projector lens distorts, so ray-plane corrects the plane's point onto the
    column's curved surface with the projector model ``lens`` (19 floats: proj_from_cam
    R row-major and t, fx, cx, k1 k2 p1 p2 k3). ``u, v, valid``: flat, per
    camera pixel; ``texture`` is (H*W, 3) uint8 (for grey images a broadcast view: no
    copy). Every array's length is checked against the others first: the compiled
    kernels index without bounds checks."""
    size = valid.shape[0]
    hp, wp = proj_rays.shape[0], proj_rays.shape[1]
    if width <= 0 or size % width or u.shape != (size,) or v.shape != (size,) \
            or cam.shape != (3, size) or texture.shape != (size, 3):
        raise ValueError(f"triangulate_pixels: u {u.shape}, v {v.shape}, valid {valid.shape}, "
                         f"camera rays {cam.shape}, texture {texture.shape} do not fit width {width}")
    if size > MAX_PIXELS:
        raise ValueError(f"triangulate_pixels: {size} camera pixels; at most {MAX_PIXELS} (int32 pixel indices)")
    if proj.shape != (hp * wp, 2) or planes.shape != (4, wp):
        raise ValueError(f"triangulate_pixels: projector tables {proj.shape} and {planes.shape} "
                         f"do not fit its {wp}x{hp} rays")
    gap2 = np.float64(max_gap_mm) ** 2
    with _LOCK:
        if size not in _scratch:  # per-pixel work planes, kept for the next view
            _scratch.clear()
            _scratch[size] = (np.empty(size, np.bool_), np.empty(size, np.float32),
                              np.empty(size, np.float32))
        keep, dist, gap = _scratch[size]
        counts = _meet(width, method, cam[0], cam[1], cam[2], proj, proj_rays, planes, center,
                       lens, u, v, valid, gap2, subpixel, curved, keep, dist, gap)
        offsets = np.zeros(len(counts) + 1, np.int64)
        np.cumsum(counts, out=offsets[1:])
        n = int(offsets[-1])
        points = np.empty((n, 3), np.float32)
        colors = np.empty((n, 3), np.uint8)
        pixels = np.empty(n, np.int32)
        gaps = np.empty(n, np.float32)
        _compact(width, offsets, keep, dist, gap, cam, texture, points, colors, pixels, gaps)
    return points, colors, pixels, gaps


# ------------------------------------------------------------------ fused Gray code -> points
# One pass from a plain Gray code stack to its compacted points (``gray_points``): each
# task takes a band of rows through the shadow mask, every bit pair (four at a time, in
# 8-bit lanes), the reliability rule and the ray geometry, with its state in cache; once
# the bands of a step are done their kept counts give each band its place, and the bands
# write their kept points there. No plane of the whole image is kept between decoding
# and triangulation: the stack is read once, each output written once.

@njit(cache=True, inline="always")
def _scale_row(c, rel, exact, lut, floor, out):
    """max(OpenCV's uint8 ``c * rel``, ``floor``) per pixel (``cv2.multiply(...,
    dtype=CV_8U)``): where ``exact`` (the caller found this arithmetic equal to ``lut``,
    OpenCV's own products of every level) computed in float64, rounded to nearest even
    and saturated, a loop that vectorises; else looked up in ``lut``."""
    if exact:
        for x in range(c.shape[0]):
            out[x] = max(np.uint8(min(np.rint(np.float64(c[x]) * rel), 255.0)), floor)
    else:
        for x in range(c.shape[0]):
            out[x] = max(lut[c[x]], floor)


@njit(cache=True, inline="always")
def _reference_band(white, black, y0, n, absdiff, shadow_min, neighbours, lit_rel, lit_exact,
                    lit_lut, thr_rel, thr_min, thr_exact, thr_lut, contrast, lit, thr, bright):
    """Contrast (white - black saturated; ``absdiff``: |white - black|), shadow mask and
    per-pixel bit threshold of rows ``y0 .. y0 + n``, as ``GrayCodeDecoder._set_reference``
    gives them: lit = contrast > ``shadow_min`` and, with ``neighbours``, contrast >=
    ``lit_rel`` x the brightest contrast of the 3x3 neighbours (borders replicated); thr
    = max(``thr_rel`` x contrast, ``thr_min``) (products as ``_scale_row``). ``contrast``
    holds rows y0 - 1 .. y0 + n (the halo); ``bright`` is a row of scratch."""
    h, w = white.shape
    for k in range(n + 2):
        y = min(max(y0 - 1 + k, 0), h - 1)
        if (not neighbours) and (k == 0 or k == n + 1):
            continue
        wr, br, cr = white[y], black[y], contrast[k]
        if absdiff:
            for x in range(w):
                cr[x] = max(wr[x], br[x]) - min(wr[x], br[x])
        else:
            for x in range(w):
                cr[x] = wr[x] - min(wr[x], br[x])
    for r in range(n):
        cr, lr, tr = contrast[r + 1], lit[r], thr[r]
        if neighbours:
            up, down = contrast[r], contrast[r + 2]
            for x in range(w):
                lr[x] = max(max(up[x], cr[x]), down[x])  # the column's brightest, for now
            bright[0] = max(lr[0], lr[min(1, w - 1)])
            for x in range(1, w - 1):
                bright[x] = max(max(lr[x - 1], lr[x]), lr[x + 1])
            if w > 1:
                bright[w - 1] = max(lr[w - 2], lr[w - 1])
            _scale_row(bright, lit_rel, lit_exact, lit_lut, np.uint8(0), lr)  # the minimum
            for x in range(w):
                lr[x] = (cr[x] > shadow_min) & (cr[x] >= lr[x])
        else:
            for x in range(w):
                lr[x] = cr[x] > shadow_min
        _scale_row(cr, thr_rel, thr_exact, thr_lut, thr_min, tr)


@njit(cache=True, inline="always")
def _accumulate_group(frames, group, bits, y0, n, thr, code, unrel, minc):
    """Fold four bit pairs (frames ``group[k]`` and ``+ 1``, bit ``bits[k]`` of one byte
    of the code) of rows ``y0 .. y0 + n`` into that byte's code and unreliable-bit planes
    and the weakest-contrast plane: ``_accumulate_row`` four pairs at a time, in 8-bit
    lanes, so each plane is read and written once per four pairs. A group of fewer pairs
    repeats one with bit 0 (it changes nothing)."""
    i0, i1, i2, i3 = group[0], group[1], group[2], group[3]
    o0, o1, o2, o3 = bits[0], bits[1], bits[2], bits[3]
    for r in range(n):
        y = y0 + r
        p0, q0, p1, q1 = frames[i0, y], frames[i0 + 1, y], frames[i1, y], frames[i1 + 1, y]
        p2, q2, p3, q3 = frames[i2, y], frames[i2 + 1, y], frames[i3, y], frames[i3 + 1, y]
        tr, cr, ur, mr = thr[r], code[r], unrel[r], minc[r]
        for x in range(tr.shape[0]):
            t = tr[x]
            a, b = p0[x], q0[x]
            d = np.uint8(max(a, b) - min(a, b))
            c = o0 & np.uint8(-np.int8(a > b))
            u = o0 & np.uint8(-np.int8(d < t))
            m = d
            a, b = p1[x], q1[x]
            d = np.uint8(max(a, b) - min(a, b))
            c |= o1 & np.uint8(-np.int8(a > b))
            u |= o1 & np.uint8(-np.int8(d < t))
            m = min(m, d)
            a, b = p2[x], q2[x]
            d = np.uint8(max(a, b) - min(a, b))
            c |= o2 & np.uint8(-np.int8(a > b))
            u |= o2 & np.uint8(-np.int8(d < t))
            m = min(m, d)
            a, b = p3[x], q3[x]
            d = np.uint8(max(a, b) - min(a, b))
            c |= o3 & np.uint8(-np.int8(a > b))
            u |= o3 & np.uint8(-np.int8(d < t))
            m = min(m, d)
            cr[x] |= np.uint8(c)
            ur[x] |= np.uint8(u)
            mr[x] = min(mr[x], np.uint8(m))


@njit(cache=True, inline="always")
def _codes_row(lo0, hi0, ulo0, uhi0, lo1, hi1, ulo1, uhi1, two_axes, size0, size1, wp, robust,
               lit, ok, cu, index):
    """``_finish_row`` from byte planes, with integer codes: per pixel whether it is
    valid, its uint16 column code and its int32 projector pixel index (row * ``wp`` +
    column; ``wp`` int32, ``size0`` and ``size1`` uint16). No count here (``_meet_row``
    counts the valid pixels by their runs): a sum would hold the loop to 64-bit lanes,
    and the codes run in 16-bit ones (``_binary_code``). Confidences are worked out for
    kept pixels only, as they are written (``_write_row``)."""
    u16, eight = np.uint16, np.uint16(8)
    for x in range(lit.shape[0]):
        b0, good = _binary_code(u16(u16(u16(hi0[x]) << eight) | u16(lo0[x])),
                                u16(u16(u16(uhi0[x]) << eight) | u16(ulo0[x])), size0, robust)
        b1, good1 = _binary_code(u16(u16(u16(hi1[x]) << eight) | u16(lo1[x])),
                                 u16(u16(u16(uhi1[x]) << eight) | u16(ulo1[x])), size1, robust)
        good &= (lit[x] != 0) & (good1 | (not two_axes))
        ok[x] = good
        cu[x] = b0
        index[x] = np.int32(np.int32(b1) * wp if two_axes else np.int32(0)) + np.int32(b0)


@njit(cache=True, inline="always")
def _row_runs(flags, runs):
    """Cut a row of flags into its runs of set ones: their start and end columns in
    ``runs`` (start, end, start, end, ...); returns how many entries. ``flags``: a bool
    row padded with False to a whole number of 8-byte words, read a word at a time:
    runs on a scanned surface are long, so most words hold no change and are skipped
    whole (byte by byte this was a sixth of the pass)."""
    words = flags.view(np.uint64)
    ones, zero = np.uint64(0x0101010101010101), np.uint64(0)
    nr = 0
    prev = False
    for i in range(words.shape[0]):
        if words[i] == (ones if prev else zero):
            continue
        for x in range(8 * i, 8 * i + 8):
            k = flags[x]
            if k != prev:
                runs[nr] = x
                nr += 1
                prev = k
    if prev:
        runs[nr] = flags.shape[0]
        nr += 1
    return nr


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _meet_row(method, a, ok, cu, index, cam0, cam1, cam2, proj, plane_cols, c0, c1, c2, lens,
              max_gap2, curved, q, runs, s0, sv, gv, kv):
    """``_meet`` for one row of integer codes (flat offset ``a``): per pixel whether it
    is kept, its distance along the camera ray and its gap (only kept pixels' are
    written); returns the kept and the valid counts. ``proj``: the (x', y') table with
    each float32 pair as one float64 (moved by one load and one store into ``q``);
    ``plane_cols``: the column planes, a column's four float32 as two float64 (the
    plane of an integer code is its column's: ``_plane`` with no fraction).
    Only the row's valid pixels are worked on, run by
    run (``runs``: scratch for ``_row_runs``; valid pixels come in long runs, a quarter
    of a view's pixels are not valid): within a run, table lookups (scalar: they
    gather) into scratch, then the float64 geometry over contiguous slices, branch-free,
    so that it vectorises. Ray-ray reads the two floats (x', y') of each pixel's entry
    and forms the ray in the vectorised loop (``_ray``), as ``_meet`` does; the
    arithmetic is ``_meet``'s, so both give the same points."""
    kv[:] = False
    m = 0
    nvalid = 0
    nr = _row_runs(ok, runs)
    for r in range(0, nr, 2):
        x0, x1 = runs[r], runs[r + 1]
        n = x1 - x0
        nvalid += n
        e0, e1, e2 = cam0[a + x0:a + x1], cam1[a + x0:a + x1], cam2[a + x0:a + x1]
        sr, gr, kr, cr = sv[x0:x1], gv[x0:x1], kv[x0:x1], cu[x0:x1]
        if method == RAY_RAY:
            ir, qr = index[x0:x1], q[:n]
            for j in range(n):
                qr[j] = proj[ir[j]]
            xy = q.view(np.float32)
            for j in range(n):
                p0, p1, p2 = _ray(np.float64(xy[2 * j]), np.float64(xy[2 * j + 1]), lens)
                k, sr[j], gr[j] = _closest(np.float64(e0[j]), np.float64(e1[j]), np.float64(e2[j]),
                                           p0, p1, p2, c0, c1, c2, max_gap2)
                kr[j] = k
                m += k
        else:
            t0, qr = s0[:n], q[:2 * n]
            for j in range(n):
                k = cr[j]
                qr[2 * j] = plane_cols[k, 0]
                qr[2 * j + 1] = plane_cols[k, 1]
            nv = q.view(np.float32)
            for j in range(n):
                t0[j] = _plane_distance(e0[j], e1[j], e2[j], nv[4 * j], nv[4 * j + 1], nv[4 * j + 2],
                                        nv[4 * j + 3])
            if curved:
                for j in range(n):
                    sr[j] = np.float32(_column_newton(np.float64(e0[j]), np.float64(e1[j]),
                                                      np.float64(e2[j]), t0[j],
                                                      np.float64(np.float32(cr[j])), lens))
            else:
                for j in range(n):
                    sr[j] = np.float32(t0[j])
            for j in range(n):
                k = (t0[j] > 0.0) & (sr[j] > 0.0) & (abs(sr[j]) < np.inf)
                kr[j] = k
                gr[j] = np.float32(0.0)
                m += k
    return m, nvalid


@njit(cache=True, inline="always")
def _confidence(minc, contrast):
    """The weakest bit's contrast over white - black, at most 1 (``_finish_row``'s)."""
    return min(np.float32(minc) / np.float32(max(contrast, 1)), np.float32(1.0))


RUN = 16  # kept runs at least this long are written by vectorised loops, shorter point by point


@njit(cache=True, inline="always")
def _write_row(a, kv, sv, gv, minc, contrast, cam0, cam1, cam2, texture, runs, points, colors,
               pixels, gaps, confidence, o):
    """``_compact`` for one row (flat offset ``a``): its kept pixels' points, colours,
    pixels, gaps and confidences written straight to the outputs from index ``o``;
    returns the new end. Kept pixels come in runs (a surface seen without a break: on the
    sim scene some 640 pixels long), so the row is cut into its runs first (``runs``:
    their start and end columns) and each long run is written by one loop per output over
    contiguous slices, which vectorise; a short run point by point. Confidences come from
    the band's weakest-contrast and contrast rows (``minc``, ``contrast``). ``texture``: (H*W, 3)
    colours, or (H*W, 1) grey levels, each repeated three times."""
    w = sv.shape[0]  # kv is padded (_row_runs)
    d0, d1, d2 = cam0[a:a + w], cam1[a:a + w], cam2[a:a + w]
    grey = texture.shape[1] == 1
    k1, k2 = (0, 0) if grey else (1, 2)
    nr = _row_runs(kv, runs)
    for r in range(0, nr, 2):
        x0, x1 = runs[r], runs[r + 1]
        m = x1 - x0
        pts, col, pix = points[o:o + m], colors[o:o + m], pixels[o:o + m]
        gap, cf = gaps[o:o + m], confidence[o:o + m]
        s, e0, e1, e2 = sv[x0:x1], d0[x0:x1], d1[x0:x1], d2[x0:x1]
        g, mn, cn, tex = gv[x0:x1], minc[x0:x1], contrast[x0:x1], texture[a + x0:a + x1]
        first = np.int32(a + x0)
        if m >= RUN:
            for j in range(m):
                pts[j, 0] = e0[j] * s[j]
                pts[j, 1] = e1[j] * s[j]
                pts[j, 2] = e2[j] * s[j]
            for j in range(m):
                pix[j] = first + np.int32(j)
            for j in range(m):
                gap[j] = g[j]
            for j in range(m):
                cf[j] = _confidence(mn[j], cn[j])
            if grey:
                for j in range(m):
                    col[j, 0] = tex[j, 0]
                    col[j, 1] = tex[j, 0]
                    col[j, 2] = tex[j, 0]
            else:
                for j in range(m):
                    col[j, 0] = tex[j, 0]
                    col[j, 1] = tex[j, 1]
                    col[j, 2] = tex[j, 2]
        else:
            for j in range(m):
                pts[j, 0] = e0[j] * s[j]
                pts[j, 1] = e1[j] * s[j]
                pts[j, 2] = e2[j] * s[j]
                pix[j] = first + np.int32(j)
                gap[j] = g[j]
                cf[j] = _confidence(mn[j], cn[j])
                col[j, 0] = tex[j, 0]
                col[j, 1] = tex[j, k1]
                col[j, 2] = tex[j, k2]
        o += m
    return o


@njit(cache=True, nogil=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _gray_points(frames, groups, group_bits, group_plane, sizes, robust, absdiff, shadow_min,
                 neighbours, lit_rel, lit_exact, lit_lut, thr_rel, thr_min, thr_exact, thr_lut,
                 method, cam0, cam1, cam2, proj, plane_cols, center, lens, max_gap2, curved, texture,
                 tasks, points, colors, pixels, gaps, confidence):
    """Points of a plain Gray code stack; returns (points written, pixels decoded valid).

    Each step takes ``tasks`` bands (one per thread) in parallel through decoding and
    the ray geometry into per-band planes of each pixel's keep flag, distance and gap
    (with the band's reference and code planes, about a megabyte, in cache), counting
    the kept points; the counts in band order give each band its offset, and the bands
    then write their kept points, with their confidences from the band's weakest-contrast
    and contrast planes, straight into the outputs, in parallel (no intermediate lists,
    no copy). Group ``g`` holds four bit pairs of byte plane ``group_plane[g]`` (axis * 2
    + high byte). ``proj`` and ``plane_cols`` are the projector tables as ``_meet_row``
    reads them (float32 pairs as float64: ``gray_points`` makes these views)."""
    _, h, w = frames.shape
    two_axes = sizes.shape[0] > 1
    size0 = np.uint16(sizes[0])
    size1 = np.uint16(sizes[1] if two_axes else 1)
    wp = np.int32(plane_cols.shape[0])
    c0, c1, c2 = center[0], center[1], center[2]
    white, black = frames[0], frames[1]
    nbands = (h + BAND - 1) // BAND
    # per task: its band's reference, accumulators and per-pixel results, a row's scratch
    contrast = np.empty((tasks, BAND + 2, w), np.uint8)
    lit = np.empty((tasks, BAND, w), np.uint8)  # 0 or 1
    thr = np.empty((tasks, BAND, w), np.uint8)
    code = np.empty((tasks, 4, BAND, w), np.uint8)
    unrel = np.empty((tasks, 4, BAND, w), np.uint8)
    minc = np.empty((tasks, BAND, w), np.uint8)
    bright = np.empty((tasks, w), np.uint8)
    wpad = (w + 7) // 8 * 8  # flag rows in whole 8-byte words (_row_runs), the pad False
    ok = np.zeros((tasks, wpad), np.bool_)
    cu = np.empty((tasks, w), np.uint16)
    index = np.empty((tasks, w), np.int32)
    q = np.empty((tasks, 2 * w), np.float64)  # a pixel's (x', y') or column plane
    s0 = np.empty((tasks, w))
    runs = np.empty((tasks, w + 1), np.int64)
    sv = np.empty((tasks, BAND, w), np.float32)
    gv = np.empty((tasks, BAND, w), np.float32)
    kv = np.zeros((tasks, BAND, wpad), np.bool_)
    counts = np.zeros(tasks, np.int64)
    valid_counts = np.zeros(tasks, np.int64)
    offsets = np.zeros(tasks, np.int64)
    written = 0
    a1 = 2 if two_axes else 0
    for step in range((nbands + tasks - 1) // tasks):
        for t in prange(tasks):
            band = step * tasks + t
            counts[t] = 0
            if band < nbands:
                y0 = band * BAND
                n = min(h, y0 + BAND) - y0
                ct, lt, tt, mt, codet, unrelt = contrast[t], lit[t], thr[t], minc[t], code[t], unrel[t]
                _reference_band(white, black, y0, n, absdiff, shadow_min, neighbours, lit_rel,
                                lit_exact, lit_lut, thr_rel, thr_min, thr_exact, thr_lut, ct, lt,
                                tt, bright[t])
                codet[:] = 0
                unrelt[:] = 0
                mt[:] = 255
                for g in range(groups.shape[0]):
                    pl = group_plane[g]
                    _accumulate_group(frames, groups[g], group_bits[g], y0, n, tt, codet[pl],
                                      unrelt[pl], mt)
                kept = 0
                nvalid = 0
                for r in range(n):
                    _codes_row(codet[0, r], codet[1, r], unrelt[0, r], unrelt[1, r],
                               codet[a1, r], codet[a1 + 1, r], unrelt[a1, r], unrelt[a1 + 1, r],
                               two_axes, size0, size1, wp, robust, lt[r], ok[t], cu[t], index[t])
                    kr, vr = _meet_row(method, (y0 + r) * w, ok[t], cu[t], index[t], cam0, cam1,
                                       cam2, proj, plane_cols, c0, c1, c2, lens, max_gap2, curved,
                                       q[t], runs[t], s0[t], sv[t, r], gv[t, r], kv[t, r])
                    kept += kr
                    nvalid += vr
                counts[t] = kept
                valid_counts[t] += nvalid
        for t in range(tasks):
            offsets[t] = written
            written += counts[t]
        for t in prange(tasks):
            band = step * tasks + t
            if band < nbands:
                y0 = band * BAND
                o = offsets[t]
                for r in range(min(h, y0 + BAND) - y0):
                    o = _write_row((y0 + r) * w, kv[t, r], sv[t, r], gv[t, r], minc[t, r],
                                   contrast[t, r + 1], cam0, cam1, cam2, texture, runs[t], points,
                                   colors, pixels, gaps, confidence, o)
    return written, valid_counts.sum()


def byte_groups(pair_frame: np.ndarray, pair_axis: np.ndarray, pair_bit: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bit pairs as ``_accumulate_group`` takes them: groups of four pairs of one
    byte of one axis's code, (G, 4) first frames and (G, 4) uint8 bits, and the byte
    plane (axis * 2 + high byte) of each group; a short group repeats its first pair
    with bit 0."""
    high = pair_bit >= 256
    plane = 2 * np.asarray(pair_axis, np.int64) + high
    byte = np.where(high, pair_bit >> 8, pair_bit)
    frames, bits, planes = [], [], []
    for pl in dict.fromkeys(plane.tolist()):
        members = np.flatnonzero(plane == pl)
        for k in range(0, len(members), 4):
            chunk = members[k:k + 4]
            pad = 4 - len(chunk)
            frames.append(list(pair_frame[chunk]) + [pair_frame[chunk[0]]] * pad)
            bits.append(list(byte[chunk]) + [0] * pad)
            planes.append(pl)
    return (np.array(frames, np.int64).reshape(-1, 4), np.array(bits, np.uint8).reshape(-1, 4),
            np.array(planes, np.int64))


def _exact_scaling(rel: float, lut: np.ndarray) -> bool:
    """Whether ``_scaled``'s arithmetic gives ``lut`` (OpenCV's products) at every level."""
    levels = np.arange(256, dtype=np.float64)
    return bool(np.array_equal(np.minimum(np.rint(levels * rel), 255.0).astype(np.uint8), lut))


def gray_points(frames: np.ndarray, pair_frame: np.ndarray, pair_axis: np.ndarray,
                pair_bit: np.ndarray, sizes: np.ndarray, robust: bool,
                reference: tuple[bool, int, bool, float, np.ndarray, float, int, np.ndarray],
                method: int, cam: np.ndarray, proj: np.ndarray, planes: np.ndarray,
                center: np.ndarray, lens: tuple[float, ...], max_gap_mm: float, curved: bool,
                texture: np.ndarray, outputs: PointBuffers | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Decode a plain Gray code stack and triangulate it in one pass: points (n, 3)
    float32, colours (n, 3) uint8, int32 camera pixel indices, ray gaps and confidences of the
    kept pixels in pixel order (what ``gray_decode`` then ``triangulate_pixels`` give),
    and the count of pixels decoded valid (the coverage).

    The decode arguments are ``gray_decode``'s, with the reference from white and black
    (frames 0 and 1) given as rules instead of planes, ``reference`` = (absdiff: contrast
    |white - black|, else white - black saturated; shadow_min: lit where contrast is
    above it; neighbours: lit also needs contrast >= lit_rel x the brightest 3x3
    contrast; lit_rel; lit_lut: OpenCV's uint8 lit_rel x level for every level;
    thr_rel, thr_min, thr_lut: the bit threshold max(thr_rel x contrast, thr_min), the
    products likewise). The triangulation arguments are ``triangulate_pixels``' for
    integer codes. Outputs hold every pixel and are trimmed in place to the points
    written (the tail goes back; pages of it never written are never mapped): fresh
    arrays, or ``outputs`` (``scanner.point_buffers``: arrays mapped ahead, off the
    pass's path; the returned arrays are those, trimmed)."""
    absdiff, shadow_min, neighbours, lit_rel, lit_lut, thr_rel, thr_min, thr_lut = reference
    n_img, h, w = frames.shape
    size = h * w
    wp = planes.shape[1]
    if frames.dtype != np.uint8 or not frames.flags.c_contiguous or n_img < 2 \
            or cam.shape != (3, size) or texture.shape != (size, 3) \
            or proj.shape[1] != 2 or wp == 0 or proj.shape[0] % wp or planes.shape[0] != 4 \
            or proj.dtype != np.float32 or planes.dtype != np.float32 or not proj.flags.c_contiguous \
            or lit_lut.shape != (256,) or thr_lut.shape != (256,) or size > MAX_PIXELS:
        raise ValueError(f"gray_points: frames {frames.shape} {frames.dtype}, camera rays "
                         f"{cam.shape}, texture {texture.shape}, projector tables {proj.shape} "
                         f"{proj.dtype} and {planes.shape} {planes.dtype} do not fit")
    hp = proj.shape[0] // wp
    if int(pair_frame.max(initial=0)) + 1 >= n_img or int(sizes[0]) > wp \
            or (len(sizes) > 1 and int(sizes[1]) > hp) or int(sizes.max()) > MAX_CODE:
        raise ValueError("gray_points: pairs or code sizes do not fit the frames and tables")
    groups, group_bits, group_plane = byte_groups(pair_frame, pair_axis, pair_bit)
    # grey (a broadcast view) as one level a pixel, colour as it is: both C-contiguous
    texture = np.ascontiguousarray(texture[:, :1] if texture.strides[1] == 0 else texture)
    if outputs is not None and outputs.size != size:
        raise ValueError(f"gray_points: outputs for {outputs.size} pixels, the camera has {size}")
    points, colors, pixels, gaps, confidence = (outputs or PointBuffers.empty(size)).arrays()
    with _LOCK:
        n, valid = _gray_points(
            frames, groups, group_bits, group_plane, sizes, robust, absdiff, np.uint8(shadow_min),
            neighbours, float(lit_rel), _exact_scaling(lit_rel, lit_lut), lit_lut, float(thr_rel),
            np.uint8(thr_min), _exact_scaling(thr_rel, thr_lut), thr_lut, method, cam[0], cam[1],
            cam[2], proj.view(np.float64).reshape(-1),
            np.ascontiguousarray(planes.T).view(np.float64), center, lens,
            np.float64(max_gap_mm) ** 2, curved, texture,
            numba.get_num_threads(), points, colors, pixels, gaps, confidence)
    n = int(n)
    for a in (points, colors, pixels, gaps, confidence):
        a.resize((n,) + a.shape[1:], refcheck=False)  # shrinks in place, no copy
    return points, colors, pixels, gaps, confidence, int(valid)


def thread_count() -> int:
    """Threads the kernels run on."""
    return int(numba.get_num_threads())


# ------------------------------------------------------------------ normals of a pixel grid
@njit(cache=True, nogil=True, parallel=True)
def _grid_normals(points, pixels, h, w, index, out):
    n = points.shape[0]
    for j in prange(n):
        index[pixels[j]] = j
    zero = np.float32(0.0)
    for j in prange(n):
        p = pixels[j]
        y, x = p // w, p % w
        out[j, 0] = zero
        out[j, 1] = zero
        out[j, 2] = zero
        if x < 1 or x > w - 2 or y < 1 or y > h - 2:
            continue
        r, l, d, u = index[p + 1], index[p - 1], index[p + w], index[p - w]
        if r < 0 or l < 0 or d < 0 or u < 0:
            continue
        dx0 = points[r, 0] - points[l, 0]
        dx1 = points[r, 1] - points[l, 1]
        dx2 = points[r, 2] - points[l, 2]
        dy0 = points[d, 0] - points[u, 0]
        dy1 = points[d, 1] - points[u, 1]
        dy2 = points[d, 2] - points[u, 2]
        c0 = dy1 * dx2 - dy2 * dx1  # dy x dx
        c1 = dy2 * dx0 - dy0 * dx2
        c2 = dy0 * dx1 - dy1 * dx0
        norm = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        if not norm > zero or not np.isfinite(norm):
            continue
        c0, c1, c2 = c0 / norm, c1 / norm, c2 / norm
        if c0 * points[j, 0] + c1 * points[j, 1] + c2 * points[j, 2] > zero:
            c0, c1, c2 = -c0, -c1, -c2  # toward the camera
        out[j, 0] = c0
        out[j, 1] = c1
        out[j, 2] = c2


def grid_normals(points: np.ndarray, pixels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(n, 3) float32 unit normals of points on a camera pixel grid (``pixels``: each
    point's flat pixel index, each at most once), from the cross product of the
    differences of their left/right and upper/lower neighbours, oriented toward the
    camera (origin); zero where a neighbour is missing or at the image border."""
    h, w = int(shape[0]), int(shape[1])
    points = np.ascontiguousarray(points, np.float32)
    pixels = np.asarray(pixels)
    if points.ndim != 2 or points.shape[1] != 3 or pixels.shape != (points.shape[0],) or (
            len(pixels) and (pixels.min() < 0 or pixels.max() >= h * w)) or h * w > MAX_PIXELS:
        raise ValueError(f"grid_normals: points {points.shape}, pixels {pixels.shape} on a {w}x{h} grid")
    pixels = np.ascontiguousarray(pixels, np.int32)
    index = np.full(h * w, -1, np.int32)
    out = np.empty(points.shape, np.float32)
    with _LOCK:
        _grid_normals(points, pixels, h, w, index, out)
    return out
