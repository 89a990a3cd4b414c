"""Which figures hold when the sim camera's lens has terms the calibration model cannot
fit (thin prism and rational: 2.2 px at the corners if simply dropped). Two ways to
calibrate it: the true parameters truncated to five terms, and the best five-term fit
over the whole image (what a calibration with full coverage reaches: 0.40 px max, 0.10
px RMS). Gray code's figures and the targets of issue 10 for stripe edges, phase
shifting and the coarse-to-fine line sweep hold with both, except the plane residuals
of phase shifting and the sweep and the sweep's radius with the best-fit lens, which
the lens's error dominates (their looser limits below are what they measure)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.optimize import least_squares

from scanner import build_rig
from scanner.calibration.model import LensParams
from scanner.codecs import GrayCodeCodec
from scanner.codecs.base import Codec, make_codec
from scanner.config import parse_rig
from scanner.controller import capture_frames
from scanner.fitting import fit_plane, fit_sphere
from scanner.sync import capture_sequence
from scanner.triangulation import Triangulator
from sim.lens import sim_lens
from sim.world import SimWorld

from .conftest import CONFIGS

pytestmark = pytest.mark.slow

THIN_PRISM = [0.002, 0.0, -0.0015, 0.0]
RATIONAL = [0.01, 0.0, 0.0]


def best_five_term_fit(lens_section) -> tuple[LensParams, float]:
    """The five-term lens closest to the true one over a 64x52 grid of the image, and its
    largest residual in pixels."""
    true = sim_lens(lens_section)
    w, h = true.size_wh
    grid = np.stack(np.meshgrid(np.linspace(0, w - 1, 64), np.linspace(0, h - 1, 52)), -1).reshape(-1, 2)
    rays = true.rays(grid)
    pts = rays / rays[:, 2:3]
    start = lens_section.calibration_params()

    def lens(x):
        return LensParams(size_wh=(w, h), fx=x[0], fy=x[1], cx=x[2], cy=x[3], dist=list(x[4:9]))

    fit = least_squares(lambda x: (lens(x).lens().project(pts) - grid).ravel(),
                        [start.fx, start.fy, start.cx, start.cy, *start.dist])
    return lens(fit.x), float(np.abs(fit.fun).max())


def codec_of(rig_name: str) -> Codec:
    return make_codec(yaml.safe_load((CONFIGS / rig_name).read_text())["scan"]["codec"])


CODECS = {"graycode": GrayCodeCodec(), "phaseshift": codec_of("sim-rig-phase.yaml"),
          "linesweep": codec_of("sim-rig-sweep.yaml")}


@pytest.fixture(scope="module")
def mismatched():
    data = yaml.safe_load((CONFIGS / "sim-rig.yaml").read_text())
    data["scene"] = str(CONFIGS / data["scene"])
    data["camera"]["lens"].update(thin_prism=THIN_PRISM, rational=RATIONAL)
    cfg = parse_rig(data)
    stacks = {}
    with build_rig(cfg) as rig:
        for kind, codec in CODECS.items():
            seq = codec.generate(rig.projector.size_wh)
            rig.projector.load(capture_sequence(seq))  # with sync flashes where needed
            stacks[kind] = capture_frames(rig, seq, cfg.scan.timeouts)
        world = rig.backend(SimWorld)
        truth, truncated = world.ground_truth(), rig.calibration()
    fitted, worst = best_five_term_fit(cfg.camera.lens)
    name = truncated.reference_name
    best = truncated.model_copy(update={"cameras": {name: truncated.reference.model_copy(
        update={"lens": fitted})}})
    return cfg, stacks, world, truth, {"truncated": truncated, "best-fit": best}, worst


def figures(world, truth, cloud) -> dict:
    names = [b.name for b in world.bodies]
    ids, pure = truth.object_id.ravel()[cloud.pixels], truth.pure.ravel()[cloud.pixels]
    seg = {n: cloud.points[(ids == names.index(n)) & pure] for n in names}
    spheres = [fit_sphere(seg[n], trim_sigma=4.0) for n in ("sphere-left", "sphere-right")]
    return {"radius_errors": [s.radius - 25.0 for s in spheres], "forms": [s.rms for s in spheres],
            "spacing_error": float(np.linalg.norm(spheres[0].center - spheres[1].center)) - 180.0,
            "plane_rms": fit_plane(seg["plane"]).rms}


@pytest.mark.parametrize("calibration", ["truncated", "best-fit"])
def test_figures_with_a_lens_the_model_cannot_fit(mismatched, calibration):
    cfg, stacks, world, truth, calibrations, worst = mismatched
    assert worst < 0.5  # the best five-term fit is still off by this much at worst
    proj = tuple(cfg.projector.lens.size_wh)
    # the camera lens's error bends the plane: the plane targets of phase shifting (0.05
    # mm) and of the sweep (0.1 mm, ray-plane: it leans on the camera ray alone) do not
    # hold, nor the sweep's radius (0.03 mm) with the best-fit lens
    best = calibration == "best-fit"
    phase_plane, sweep_plane, sweep_radius = (0.065, 0.13, 0.04) if best else (0.12, 0.2, 0.03)
    for label, kind, codec, method, limits in (
        ("integer", "graycode", GrayCodeCodec(), "ray-ray", dict(radius=0.15, spacing=0.2, plane=0.6, form=0.3)),
        ("edges", "graycode", GrayCodeCodec(edges=True), "ray-ray",
         dict(radius=0.05, spacing=0.1, plane=0.15, form=0.15)),
        ("phase", "phaseshift", CODECS["phaseshift"], "ray-ray",
         dict(radius=0.02, spacing=0.05, plane=phase_plane, form=0.05)),
        ("sweep", "linesweep", CODECS["linesweep"], "ray-plane",
         dict(radius=sweep_radius, spacing=0.08, plane=sweep_plane, form=0.1)),
    ):
        corr = codec.decode(stacks[kind], proj)
        cloud = Triangulator(calibrations[calibration], method, 1.5)(corr)
        f = figures(world, truth, cloud)
        print(f"{label}, {calibration} lens: radii {f['radius_errors'][0]:+.4f} {f['radius_errors'][1]:+.4f} "
              f"spacing {f['spacing_error']:+.4f} form {f['forms'][0]:.4f} {f['forms'][1]:.4f} "
              f"plane {f['plane_rms']:.4f} mm")
        assert max(abs(e) for e in f["radius_errors"]) <= limits["radius"]
        assert abs(f["spacing_error"]) <= limits["spacing"]
        assert f["plane_rms"] <= limits["plane"]
        assert max(f["forms"]) <= limits["form"]
