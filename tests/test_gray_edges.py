"""Gray code with stripe-edge refinement (``edges: true``): sub-pixel projector codes
from where each pattern and its inverse cross, on the default sim rig against its ground
truth, and on synthetic frames where the answer is known exactly."""

from __future__ import annotations

import numpy as np
import pytest

from scanner.codecs import GrayCodeCodec
from scanner.codecs.gray_edges import refine_axis
from scanner.fitting import fit_plane, fit_sphere
from scanner.triangulation import Triangulator

from .test_sim_accuracy import _segment


def _synthetic_row(u_of_x, nbits, blur_px):
    """Pattern - inverse of each bit plane along one camera row that sees projector column
    u_of_x(x) at pixel x (1/16-pixel samples, Gaussian blur, integrated over each pixel)."""
    from scipy.ndimage import gaussian_filter1d

    fine = np.arange(0, 40, 1 / 16) - 0.5 + 1 / 32
    u = u_of_x(fine)
    col = np.floor(u + 0.5).astype(int)
    gray = col ^ (col >> 1)
    diffs = np.empty((nbits, 1, 40), np.int16)
    for k in range(nbits):
        bit = ((gray >> (nbits - 1 - k)) & 1).astype(float)
        seen = gaussian_filter1d(bit, blur_px * 16) * 2 - 1  # pattern - inverse, -1..1
        diffs[k, 0] = np.rint(180 * seen.reshape(40, 16).mean(axis=1)).astype(np.int16)
    return diffs


@pytest.mark.parametrize("pitch", [1.3, 2.2])  # camera pixels per projector column
def test_synthetic_edges_give_the_true_column_to_a_few_hundredths(pitch):
    true_u = lambda x: 3.2 + np.asarray(x) / pitch  # noqa: E731
    nbits = 5
    diffs = _synthetic_row(true_u, nbits, blur_px=0.8)
    x = np.arange(40)
    code = np.floor(true_u(x) + 0.5).astype(np.float32)[None, :]
    out, refined = refine_axis(code, diffs, np.full((1, 40), 180, np.uint8), along_rows=True)
    inner = refined[0] & (x > 2) & (x < 37)
    err = np.abs(out[0] - true_u(x))[inner]
    print(f"pitch {pitch}: {inner.sum()} pixels refined, error max {err.max():.4f} px")
    assert inner.sum() >= 30
    assert err.max() < 0.04  # against up to 0.5 for the integer codes
    assert np.array_equal(out[0, ~refined[0]], code[0, ~refined[0]])


@pytest.fixture(scope="module")
def edge_decoded(sim_capture):
    codec = GrayCodeCodec(sim_capture.codec.config, edges=True)
    return codec.decode(sim_capture.stack, sim_capture.projector_size)


@pytest.mark.slow
def test_edge_codes_are_sub_pixel_and_closer_to_the_truth(sim_capture, edge_decoded):
    gt = sim_capture.truth
    ok = gt.seen & (gt.lit_fraction == 1) & edge_decoded.valid
    plain = sim_capture.codec.decode(sim_capture.stack, sim_capture.projector_size)
    for axis in ("u", "v"):
        err0 = np.abs(getattr(plain, axis) - getattr(gt, axis))
        right = ok & (err0 <= 0.5)  # pixels whose integer code is the true column
        err = np.abs(getattr(edge_decoded, axis) - getattr(gt, axis))[right]
        rms, rms0 = float(np.sqrt(np.mean(err**2))), float(np.sqrt(np.mean(err0[right]**2)))
        print(f"{axis}: edge-refined rms {rms:.4f} px (p99 {np.percentile(err, 99):.3f}), "
              f"integer rms {rms0:.4f} px, {right.mean():.4f} of the lit pixels")
        assert rms < rms0 / 3
    assert edge_decoded.subpixel and edge_decoded.valid.sum() == plain.valid.sum()


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ray-ray", "ray-plane"])
def test_edge_refined_scan_meets_the_issue_targets(sim_capture, edge_decoded, method):
    cloud = Triangulator(sim_capture.calibration, method, 1.5)(edge_decoded)
    names = [b.name for b in sim_capture.world.bodies]
    spheres = [fit_sphere(_segment(sim_capture, cloud, names.index(n)), trim_sigma=4.0)
               for n in ("sphere-left", "sphere-right")]
    spacing = float(np.linalg.norm(spheres[0].center - spheres[1].center))
    plane = fit_plane(_segment(sim_capture, cloud, names.index("plane")))
    print(f"{method}: radii {spheres[0].radius:.4f} {spheres[1].radius:.4f} spacing {spacing:.4f} "
          f"form {spheres[0].rms:.4f} {spheres[1].rms:.4f} plane rms {plane.rms:.4f}")
    assert plane.rms <= 0.15
    for s in spheres:
        assert abs(s.radius - 25.0) <= 0.05 and s.rms <= 0.15
    assert abs(spacing - 180.0) <= 0.1
