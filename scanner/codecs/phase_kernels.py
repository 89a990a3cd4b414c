"""Compiled per-pixel passes of the phase-shifting codec (numba).

numpy needs four whole-image passes (a float copy among them) to fold one fringe frame
into its sine, cosine and sum planes, and some fifteen to turn the planes into a wrapped
phase, its modulation and a Gray-code-unwrapped position; these kernels do each in one
pass. One thread each, as sim.sensor's: they are bound by memory, and on a busy machine
a parallel loop waits for its slowest thread (measured on this 2-core machine under
load: 0.6 ms a fold serial, 6 ms parallel). They let go of the GIL."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

@njit(cache=True, nogil=True)
def _fold(frame, scale, sums, sin_n, cos_n):
    for y in range(frame.shape[0]):
        for x in range(frame.shape[1]):
            g = np.float32(frame[y, x]) * scale
            sums[0, y, x] += g * sin_n
            sums[1, y, x] += g * cos_n
            sums[2, y, x] += g


def fold(frame: np.ndarray, scale: float, sums: np.ndarray, sin_n: float, cos_n: float) -> None:
    """Add one (H, W) grey frame times ``scale`` (to an 8-bit scale) to a fringe set's
    (3, H, W) float32 sine, cosine and plain sums, with its step's sine and cosine."""
    _fold(frame, np.float32(scale), sums, np.float32(sin_n), np.float32(cos_n))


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
def _phase(sums, inv_n, phase, amp, mod):
    two_pi = np.float32(2.0 * math.pi)
    for y in range(sums.shape[1]):
        for x in range(sums.shape[2]):
            s = sums[0, y, x]
            c = sums[1, y, x]
            p = _atan2(s, c)
            if p < 0:
                p += two_pi
            if p >= two_pi:
                p = np.float32(0.0)
            phase[y, x] = p
            a = np.float32(2.0) * inv_n * np.sqrt(s * s + c * c)
            amp[y, x] = a
            mod[y, x] = a / max(sums[2, y, x] * inv_n, np.float32(1e-6))


def phase_planes(sums: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(phase in [0, 2 pi), amplitude B, modulation B / A) of a fringe set's sums."""
    h, w = sums.shape[1:]
    phase = np.empty((h, w), np.float32)
    amp = np.empty_like(phase)
    mod = np.empty_like(phase)
    _phase(sums, np.float32(1.0 / steps), phase, amp, mod)
    return phase, amp, mod


@njit(cache=True, nogil=True)
def _complementary(phase, code, period, u, ok):
    inv = np.float32(1.0 / (2.0 * math.pi))
    for y in range(phase.shape[0]):
        for x in range(phase.shape[1]):
            g = np.int64(code[y, x])
            b = g ^ (g >> 1)
            b ^= b >> 2
            b ^= b >> 4
            b ^= b >> 8
            k1 = b >> 1
            k2 = (b + 1) >> 1
            f = phase[y, x] * inv
            k = k2 if f < 0.25 else (k2 - 1 if f > 0.75 else k1)
            d = k2 - k1
            ok[y, x] = not ((0.125 < f < 0.375 and d != 0) or (0.625 < f < 0.875 and d != 1))
            u[y, x] = (np.float32(k) + f) * period - np.float32(0.5)


def complementary(phase: np.ndarray, code: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """The compiled ``phaseshift.complementary_unwrap``: (u, consistent)."""
    u = np.empty(phase.shape, np.float32)
    ok = np.empty(phase.shape, np.bool_)
    _complementary(phase, code, np.float32(period), u, ok)
    return u, ok


@njit(cache=True, nogil=True)
def _gray_bit(frame, scale, thr, code, one):
    for y in range(frame.shape[0]):
        for x in range(frame.shape[1]):
            if np.float32(frame[y, x]) * scale > thr[y, x]:
                code[y, x] |= one


def gray_bit(frame: np.ndarray, scale: float, thr: np.ndarray, code: np.ndarray, pos: int) -> None:
    """Set bit ``pos`` of ``code`` (uint16) where the grey frame times ``scale`` is above
    ``thr`` (float32, an 8-bit scale)."""
    _gray_bit(frame, np.float32(scale), thr, code, np.uint16(1 << pos))


@njit(cache=True, nogil=True)
def _heterodyne(phases, sign, ratio, down, scales, top_cut, limit, u, ok):
    k, h, w = phases.shape
    two_pi = np.float32(2.0 * math.pi)
    levels = ratio.shape[0] + 1
    row = np.empty(k, np.float32)
    first = np.empty(levels, np.float32)
    for y in range(h):
        for x in range(w):
            for i in range(k):
                row[i] = phases[i, y, x]
            first[0] = row[0]
            for lv in range(1, levels):  # beats of neighbours, level by level
                for i in range(k - lv):
                    d = (row[i] - row[i + 1]) * sign[lv - 1, i]
                    row[i] = d + two_pi if d < 0 else d
                first[lv] = row[0]
            a = first[levels - 1]
            if a > top_cut:
                a -= two_pi  # noise below 0
            good = True
            for lv in range(levels - 2, -1, -1):  # down to the finest period
                est = a * ratio[lv]
                a = first[lv] + two_pi * np.float32(np.rint((est - first[lv]) / two_pi))
                good &= abs(est - a) <= limit
            acc = a * scales[0]
            for i in range(1, k):  # the other periods, unwrapped from the finest
                est = a * down[i]
                p = phases[i, y, x]
                ai = p + two_pi * np.float32(np.rint((est - p) / two_pi))
                good &= abs(est - ai) <= limit
                acc += ai * scales[i]
            u[y, x] = acc - np.float32(0.5)
            ok[y, x] = good


def heterodyne(phases: list[np.ndarray], periods: tuple[float, ...], levels: list[list[float]],
               extent: int, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """The compiled ``phaseshift.heterodyne_unwrap``: (u, consistent); ``levels`` is
    ``phaseshift.beat_pyramid(periods)``."""
    order = np.argsort(periods)
    lam = levels[0]
    k = len(lam)
    stack = np.ascontiguousarray(np.stack([phases[i] for i in order]))
    sign = np.zeros((max(1, k - 1), k), np.float32)
    for lv in range(1, len(levels)):
        below = levels[lv - 1]
        for i in range(len(levels[lv])):
            sign[lv - 1, i] = 1.0 if below[i] < below[i + 1] else -1.0
    ratio = np.array([levels[lv + 1][0] / levels[lv][0] for lv in range(len(levels) - 1)], np.float32)
    down = np.array([lam[0] / p for p in lam], np.float32)
    weights = np.array([1.0 / p**2 for p in lam])
    scales = (weights / weights.sum() * np.array(lam) / (2 * math.pi)).astype(np.float32)
    span = 2 * math.pi * extent / levels[-1][0]
    u = np.empty(stack.shape[1:], np.float32)
    ok = np.empty(stack.shape[1:], np.bool_)
    _heterodyne(stack, sign, ratio, down, scales,
                np.float32(0.5 * (span + 2 * math.pi)), np.float32(2 * math.pi * tolerance), u, ok)
    return u, ok
