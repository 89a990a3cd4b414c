"""Compiled per-pattern passes of the sim camera: light to signal, and signal to grey levels.

Each pattern of a view costs a lookup of the projector's emission, shading and noise;
numpy makes one pass over the sub-sample or pixel planes per operation (and a fresh array
for most), these kernels one pass for all of them. They do numpy's float32 arithmetic
in numpy's order (no fused multiply-add, which numba does not emit unless asked), so
frames are bit-identical to the numpy expressions they replace. One thread each: they
are bound by memory, not arithmetic, and a second thread gains little on an idle
machine and loses much on a busy one (a parallel loop waits for its slowest thread);
they let go of the GIL.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _signal(light, gain, ambient, scale, out):
    for y in range(light.shape[0]):
        for x in range(light.shape[1]):
            out[y, x] = (light[y, x] * gain[y, x] + ambient[y, x]) * scale


@njit(cache=True, nogil=True)
def _signal_rgb(light, gain, ambient, ambient_rgb, scale, out):
    for y in range(light.shape[0]):
        for x in range(light.shape[1]):
            for c in range(3):
                out[y, x, c] = (light[y, x, c] * gain[y, x] + ambient[y, x] * ambient_rgb[c]) * scale


@njit(cache=True, nogil=True)
def _grey(signal, z, read2, per_dn, analog_gain, out):
    for y in range(signal.shape[0]):
        for x in range(signal.shape[1]):
            s = max(signal[y, x], np.float32(0.0))
            sigma = np.sqrt(read2 + s * per_dn)
            g = np.rint((s + sigma * z[y, x]) * analog_gain)
            out[y, x] = np.uint8(min(max(g, np.float32(0.0)), np.float32(255.0)))


@njit(cache=True, nogil=True, inline="always")
def _lit_one(lit, light, gain, ambient, r, c, k, scale):
    """One sub-sample's signal, as ``_signal`` computes it from the full lookup (an unlit
    sample's light and gain are 0), and the index of the next lit sample."""
    if lit[r, c]:
        return (light[k] * gain[k] + ambient[r, c]) * scale, k + 1
    return (np.float32(0.0) * np.float32(0.0) + ambient[r, c]) * scale, k


@njit(cache=True, nogil=True)
def _lit_grey(lit, light, gain, ambient, row_start, scale, s, out):
    h, w = out.shape
    vec = (w // 4) * 4  # cv2.resize's 4-lane part: (a + b) + (c + d); its scalar tail: in order
    for y in range(h):
        k = row_start[y]
        for x in range(w):
            if s == 1:
                out[y, x], k = _lit_one(lit, light, gain, ambient, y, x, k, scale)
                continue
            r, c = 2 * y, 2 * x
            a, k = _lit_one(lit, light, gain, ambient, r, c, k, scale)
            b, k = _lit_one(lit, light, gain, ambient, r, c + 1, k, scale)
            e, k = _lit_one(lit, light, gain, ambient, r + 1, c, k, scale)
            d, k = _lit_one(lit, light, gain, ambient, r + 1, c + 1, k, scale)
            if x < vec:
                out[y, x] = ((a + b) + (e + d)) * np.float32(0.25)
            else:
                out[y, x] = (((a + b) + e) + d) * np.float32(0.25)


@njit(cache=True, nogil=True)
def _lit_grey_pixels(lit, light, gain, ambient, pixels, starts, scale, s, out):
    w = out.shape[1]
    vec = (w // 4) * 4  # as _lit_grey
    for p in range(pixels.shape[0]):
        y, x = pixels[p] // w, pixels[p] % w
        k = starts[p]
        if s == 1:
            out[y, x], k = _lit_one(lit, light, gain, ambient, y, x, k, scale)
            continue
        r, c = 2 * y, 2 * x
        a, k = _lit_one(lit, light, gain, ambient, r, c, k, scale)
        b, k = _lit_one(lit, light, gain, ambient, r, c + 1, k, scale)
        e, k = _lit_one(lit, light, gain, ambient, r + 1, c, k, scale)
        d, k = _lit_one(lit, light, gain, ambient, r + 1, c + 1, k, scale)
        if x < vec:
            out[y, x] = ((a + b) + (e + d)) * np.float32(0.25)
        else:
            out[y, x] = (((a + b) + e) + d) * np.float32(0.25)


@njit(cache=True, nogil=True, inline="always")
def _lit_rgb_one(lit, light, gain, ambient, ambient_rgb, r, q, k, scale):
    """``_lit_one`` of RGB light, as ``_signal_rgb`` computes it: three values and k."""
    amb = ambient[r, q]
    if lit[r, q]:
        g = gain[k]
        return ((light[k, 0] * g + amb * ambient_rgb[0]) * scale,
                (light[k, 1] * g + amb * ambient_rgb[1]) * scale,
                (light[k, 2] * g + amb * ambient_rgb[2]) * scale, k + 1)
    zero = np.float32(0.0) * np.float32(0.0)
    return ((zero + amb * ambient_rgb[0]) * scale, (zero + amb * ambient_rgb[1]) * scale,
            (zero + amb * ambient_rgb[2]) * scale, k)


@njit(cache=True, nogil=True)
def _lit_rgb(lit, light, gain, ambient, ambient_rgb, row_start, scale, s, out):
    # each pixel's mean as cv2.resize INTER_AREA sums three channels: ((a + b) + c) + d
    for y in range(out.shape[0]):
        k = row_start[y]
        for x in range(out.shape[1]):
            if s == 1:
                out[y, x, 0], out[y, x, 1], out[y, x, 2], k = _lit_rgb_one(
                    lit, light, gain, ambient, ambient_rgb, y, x, k, scale)
                continue
            r, q = 2 * y, 2 * x
            r0, g0, b0, k = _lit_rgb_one(lit, light, gain, ambient, ambient_rgb, r, q, k, scale)
            r1, g1, b1, k = _lit_rgb_one(lit, light, gain, ambient, ambient_rgb, r, q + 1, k, scale)
            r2, g2, b2, k = _lit_rgb_one(lit, light, gain, ambient, ambient_rgb, r + 1, q, k, scale)
            r3, g3, b3, k = _lit_rgb_one(lit, light, gain, ambient, ambient_rgb, r + 1, q + 1, k, scale)
            out[y, x, 0] = (((r0 + r1) + r2) + r3) * np.float32(0.25)
            out[y, x, 1] = (((g0 + g1) + g2) + g3) * np.float32(0.25)
            out[y, x, 2] = (((b0 + b1) + b2) + b3) * np.float32(0.25)


@njit(cache=True, nogil=True)
def _lit_rgb_pixels(lit, light, gain, ambient, ambient_rgb, pixels, starts, scale, s, out):
    w = out.shape[1]
    for p in range(pixels.shape[0]):
        y, x = pixels[p] // w, pixels[p] % w
        k = starts[p]
        if s == 1:
            out[y, x, 0], out[y, x, 1], out[y, x, 2], k = _lit_rgb_one(
                lit, light, gain, ambient, ambient_rgb, y, x, k, scale)
            continue
        r, q = 2 * y, 2 * x
        r0, g0, b0, k = _lit_rgb_one(lit, light, gain, ambient, ambient_rgb, r, q, k, scale)
        r1, g1, b1, k = _lit_rgb_one(lit, light, gain, ambient, ambient_rgb, r, q + 1, k, scale)
        r2, g2, b2, k = _lit_rgb_one(lit, light, gain, ambient, ambient_rgb, r + 1, q, k, scale)
        r3, g3, b3, k = _lit_rgb_one(lit, light, gain, ambient, ambient_rgb, r + 1, q + 1, k, scale)
        out[y, x, 0] = (((r0 + r1) + r2) + r3) * np.float32(0.25)
        out[y, x, 1] = (((g0 + g1) + g2) + g3) * np.float32(0.25)
        out[y, x, 2] = (((b0 + b1) + b2) + b3) * np.float32(0.25)


def lit_signal(lit: np.ndarray, light: np.ndarray, gain: np.ndarray, ambient: np.ndarray,
               row_start: np.ndarray, scale: float, s: int) -> np.ndarray:
    """(h, w) float32 pixel signal (DN) from the light of the lit sub-samples only: ``signal``
    per sub-sample (``lit`` (h*s, w*s); ``light`` and ``gain`` (n,) of the lit ones in pixel
    order, ``row_start`` (h + 1,) the first of each pixel row) then, for s = 2, the 2x2
    mean as cv2.resize INTER_AREA sums it: bit-identical to the full planes' path, in one
    pass without a sub-sample plane. s is 1 or 2."""
    h, w = lit.shape[0] // s, lit.shape[1] // s
    out = np.empty((h, w), np.float32)
    _lit_grey(lit, light, gain, ambient, row_start, np.float32(scale), s, out)
    return out


def lit_signal_pixels(lit: np.ndarray, light: np.ndarray, gain: np.ndarray, ambient: np.ndarray,
                      pixels: np.ndarray, starts: np.ndarray, scale: float, s: int,
                      out: np.ndarray) -> None:
    """``lit_signal`` of the listed pixels only (``pixels`` (p,) flat indices, ``starts``
    the index of each one's first lit sample), written into ``out`` (h, w)."""
    _lit_grey_pixels(lit, light, gain, ambient, pixels, starts, np.float32(scale), s, out)


def lit_signal_rgb_pixels(lit: np.ndarray, light: np.ndarray, gain: np.ndarray,
                          ambient: np.ndarray, ambient_rgb: np.ndarray, pixels: np.ndarray,
                          starts: np.ndarray, scale: float, s: int, out: np.ndarray) -> None:
    """``lit_signal_rgb`` of the listed pixels only, written into ``out`` (h, w, 3)."""
    _lit_rgb_pixels(lit, light, gain, ambient, np.asarray(ambient_rgb, np.float32), pixels,
                    starts, np.float32(scale), s, out)


def lit_signal_rgb(lit: np.ndarray, light: np.ndarray, gain: np.ndarray, ambient: np.ndarray,
                   ambient_rgb: np.ndarray, row_start: np.ndarray, scale: float, s: int) -> np.ndarray:
    """``lit_signal`` of RGB light ((n, 3) float32), per channel as ``signal_rgb``: (h, w, 3)."""
    h, w = lit.shape[0] // s, lit.shape[1] // s
    out = np.empty((h, w, 3), np.float32)
    _lit_rgb(lit, light, gain, ambient, np.asarray(ambient_rgb, np.float32), row_start,
             np.float32(scale), s, out)
    return out


@njit(cache=True, nogil=True)
def _tinted(signal, tint, z, read2, per_dn, analog_gain, out):
    for y in range(out.shape[0]):
        for x in range(out.shape[1]):
            for c in range(3):
                s = max(signal[y, x, c] * tint[y, x, c], np.float32(0.0))
                sigma = np.sqrt(read2 + s * per_dn)
                g = np.rint((s + sigma * z[y, x, c]) * analog_gain)
                out[y, x, c] = np.uint8(min(max(g, np.float32(0.0)), np.float32(255.0)))


def tinted_levels(signal: np.ndarray, tint: np.ndarray, z: np.ndarray, read_noise_dn: float,
                  full_well_e: float, analog_gain: float) -> np.ndarray:
    """8-bit RGB frame (h, w, 3) of a colour camera: ``grey_levels`` of ``signal * tint``
    (signal (h, w) or (h, w, 3), tint (h, w, 3) float32: the surfaces' reflectance shares)
    in one pass, as numpy computes the product and ``sensor_levels`` its levels."""
    shape = tint.shape
    if signal.ndim == 2:
        signal = np.broadcast_to(signal[:, :, None], shape)
    out = np.empty(shape, np.uint8)
    _tinted(signal, tint, z, np.float32(read_noise_dn**2), np.float32(255.0 / full_well_e),
            np.float32(analog_gain), out)
    return out


def signal(light: np.ndarray, gain: np.ndarray, ambient: np.ndarray, scale: float) -> np.ndarray:
    """``(light * gain + ambient) * float32(scale)``, float32 planes of one shape (DN)."""
    out = np.empty(light.shape, np.float32)
    _signal(light, gain, ambient, np.float32(scale), out)
    return out


def signal_rgb(light: np.ndarray, gain: np.ndarray, ambient: np.ndarray, ambient_rgb: np.ndarray,
               scale: float) -> np.ndarray:
    """``signal`` per channel of RGB light (h, w, 3) float32: ``(light * gain + ambient *
    ambient_rgb) * float32(scale)`` (gain and ambient (h, w), ambient_rgb (3,) float32)."""
    out = np.empty(light.shape, np.float32)
    _signal_rgb(light, gain, ambient, np.asarray(ambient_rgb, np.float32), np.float32(scale), out)
    return out


def grey_levels(signal: np.ndarray, z: np.ndarray, read_noise_dn: float, full_well_e: float,
                analog_gain: float) -> np.ndarray:
    """8-bit frame of a float32 signal (DN) with shot and read noise from standard normal
    draws ``z`` (float32), amplified by ``analog_gain``, rounded and saturated: numpy's
    ``clip(rint((s + sqrt(read^2 + s * 255 / full_well) * z) * gain), 0, 255)`` at s =
    max(signal, 0), in float32."""
    out = np.empty(signal.shape, np.uint8)
    _grey(signal, z, np.float32(read_noise_dn**2), np.float32(255.0 / full_well_e),
          np.float32(analog_gain), out)
    return out


def sensor_levels(signal: np.ndarray, z: np.ndarray, read_noise_dn: float, full_well_e: float,
                  analog_gain: float, bit_depth: int) -> np.ndarray:
    """The frame of a float32 signal (DN of an 8-bit scale, any shape: grey or RGB) with
    the same noise as ``grey_levels``, quantised to ``bit_depth`` bits: uint8 for 8,
    otherwise uint16 with the levels in the top bits (as machine-vision cameras deliver)."""
    s = np.maximum(signal, np.float32(0.0))
    noisy = (s + np.sqrt(np.float32(read_noise_dn**2) + s * np.float32(255.0 / full_well_e)) * z) \
        * np.float32(analog_gain)
    if bit_depth == 8:
        return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    top = (1 << bit_depth) - 1
    levels = np.clip(np.rint(noisy * np.float32(top / 255.0)), 0, top).astype(np.uint16)
    return levels << np.uint16(16 - bit_depth)
