"""Albedo from the pattern frames (issue 14, scanner.appearance): on the validation scene
of configs/sim-rig.yaml (half-size camera) within 3 % RMS of the sim's true albedo on
its lit pixels, at 3 % and 20 % ambient light and projector gamma 1.0 and 2.2; per
channel on a colour camera; the projector response undone for grey levels; the
settings' sources; and through the CLI: view-NNN/albedo.png, the cloud's colours, the
same image again from 'scanner process', and the plan errors a user can make."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import yaml

from scanner.appearance.albedo import PatternLevels, fit_ambient_reflectance
from scanner.appearance.albedo_png import read_albedo_png
from scanner.appearance.view_albedo import albedo_settings, srgb8, view_albedo
from scanner.appearance_config import AlbedoConfig
from scanner.calibration.model import Calibration
from scanner.codecs.base import make_codec
from scanner.config import parse_rig
from scanner.pipeline import ScanPipeline
from scanner.ply import read_ply
from scanner.types import CaptureStack, PatternSequence

from .conftest import CONFIGS, capture_sim
from .test_faults import one_line_error, run_cli, small_rig
from .test_motion import rig_with

HALF = (640, 512)
COLOURS = {"sphere-left": [0.9, 0.5, 0.25], "sphere-right": [0.3, 0.6, 0.9], "plane": [0.85, 0.8, 0.6]}


def validation_rig(ambient: float, gamma: float, wh=HALF, colour: bool = False):
    """configs/sim-rig.yaml at camera size ``wh`` with the scene's ambient light and the
    projector's gamma set; ``colour``: a colour camera and coloured bodies."""
    data = rig_with("sim-rig.yaml", camera_wh=wh)
    data["projector"]["gamma"] = gamma
    scene = yaml.safe_load((CONFIGS / "scenes/vdi2634.yaml").read_text())
    scene["ambient"] = ambient
    if colour:
        data["camera"]["color"] = True
        for obj in scene["objects"]:
            obj["color"] = COLOURS[obj["name"]]
    data["scene"] = scene
    return parse_rig(data, CONFIGS / "sim-rig.yaml")


def measure(cfg) -> dict:
    """One view of ``cfg``: the measured albedo (H, W, C), the sim's true albedo per
    channel at each pixel centre, and the lit pixels (centre and every sub-sample lit,
    one body in the pixel)."""
    codec = make_codec(cfg.scan.codec)
    cap = capture_sim(cfg, codec)
    view = ScanPipeline.for_scan(cap.calibration, cfg.scan.triangulation).decode_view(
        0, 0.0, codec, cap.stack, cap.projector_size)
    settings = albedo_settings(AlbedoConfig(), cfg.model_dump(mode="json"), cap.calibration,
                               codec.params())
    va = view_albedo(view.cloud, view.camera_shape, cap.stack, codec.generate(cap.projector_size),
                     cap.calibration, settings)
    t = cap.truth
    c = va.image.shape[2]
    true = np.full((*t.seen.shape, c), np.nan)
    for i, body in enumerate(cap.world.bodies):
        sel = t.object_id == i
        a = body.albedo_at(t.points[sel])[:, None]
        true[sel] = a * body.color_at(t.points[sel]) if c == 3 else a
    lit = t.lit & t.pure & (t.lit_fraction == 1.0)
    return {"albedo": va.image, "true": true, "lit": lit, "settings": settings, "ids": t.object_id}


def relative_rms(m: dict, mask: np.ndarray) -> tuple[float, float]:
    """RMS of albedo / truth - 1 over the masked pixels that have an albedo, and the
    fraction of the mask that has one."""
    have = mask & np.isfinite(m["albedo"][:, :, 0])
    rel = m["albedo"][have] / m["true"][have] - 1
    return float(np.sqrt(np.mean(rel**2))), float(have.sum() / mask.sum())


RUNS = {"ambient 3 %, gamma 2.2": (0.03, 2.2), "ambient 20 %, gamma 2.2": (0.2, 2.2),
        "ambient 3 %, gamma 1.0": (0.03, 1.0)}


@pytest.fixture(scope="module")
def runs() -> dict[str, dict]:
    return {name: measure(validation_rig(*args)) for name, args in RUNS.items()}


@pytest.mark.parametrize("name", list(RUNS))
def test_albedo_within_3_percent_of_the_truth_on_lit_pixels(runs, name):
    m = runs[name]
    rms, coverage = relative_rms(m, m["lit"])
    assert coverage > 0.99, coverage  # measured: 99.6 %
    assert rms < 0.03, rms  # measured: 2.45, 2.50, 2.45 %
    # away from shadow edges and silhouettes (2 pixels in) the camera blur mixes nothing
    inner = cv2.erode(m["lit"].astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    rms_inner, _ = relative_rms(m, inner)
    assert rms_inner < 0.02, rms_inner  # measured: 1.55, 1.61, 1.55 %
    for body in (0, 1):  # the two spheres alone: curved, lit at every incidence
        assert relative_rms(m, inner & (m["ids"] == body))[0] < 0.03  # measured: 2.3, 2.8 %


def test_albedo_does_not_depend_on_ambient_light_or_gamma(runs):
    base = runs["ambient 3 %, gamma 2.2"]
    both = base["lit"] & np.isfinite(base["albedo"][:, :, 0])
    for name in ("ambient 20 %, gamma 2.2", "ambient 3 %, gamma 1.0"):
        other = runs[name]["albedo"][:, :, 0]
        ok = both & np.isfinite(other)
        diff = other[ok] / base["albedo"][:, :, 0][ok] - 1
        assert abs(float(np.mean(diff))) < 0.003, (name, np.mean(diff))  # the same scale
        assert float(np.sqrt(np.mean(diff**2))) < 0.01, name  # noise only (measured: 0.47 %)


def test_the_reference_of_a_sim_rig_is_its_cameras_white_level(runs):
    s = runs["ambient 3 %, gamma 2.2"]["settings"]
    assert s.reference_dn == pytest.approx((230.0 * 0.98,))  # white_level_dn x (1 - black_level)
    assert s.reference_mm == 650.0
    assert s.gamma == 1.0  # no gamma measured or given: binary patterns do not need one


def test_colour_albedo_per_channel():
    m = measure(validation_rig(0.1, 2.2, colour=True))
    inner = cv2.erode(m["lit"].astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    have = inner & np.isfinite(m["albedo"][:, :, 0])
    assert have.sum() > 0.99 * inner.sum()
    rel = m["albedo"][have] / m["true"][have] - 1  # (n, 3)
    rms = np.sqrt(np.mean(rel**2, axis=0))
    assert np.all(rms < 0.025), rms  # measured: 1.7, 1.8, 2.0 %
    # the spheres' colours come out as the scene gives them (measured: within 0.11 %)
    for colour in (COLOURS["sphere-left"], COLOURS["sphere-right"]):
        sel = have & np.all(np.isclose(m["true"], 0.8 * np.array(colour)), axis=2)
        ratio = np.median(m["albedo"][sel], axis=0) / (0.8 * np.array(colour))
        assert np.allclose(ratio, 1.0, atol=0.01), ratio


def test_the_projector_response_is_undone_for_grey_levels():
    """Uniform grey frames through a gamma-2.2 response: least squares over them gives the
    true ambient and reflectance with gamma 2.2, and a biased one with gamma 1."""
    levels = np.array([255, 0, 32, 96, 160, 224], np.uint8)
    patterns = PatternSequence(np.broadcast_to(levels[:, None, None], (6, 8, 8)).copy(),
                               tuple(f"grey{g}" for g in levels))
    rng = np.random.default_rng(0)
    u = rng.uniform(5, 40, 64)
    r = rng.uniform(50, 200, 64)
    light = (levels / 255.0) ** 2.2
    frames = np.clip(np.rint(u[None] + r[None] * light[:, None]), 0, 255).astype(np.uint8)
    stack = CaptureStack(frames.reshape(6, 8, 8), patterns.names)
    uv = np.stack(np.meshgrid(np.arange(8.0), np.arange(8.0)), axis=-1).reshape(-1, 2)
    grid = PatternLevels.of(patterns, 1)
    fit = fit_ambient_reflectance(stack, grid, np.arange(64), uv, 2.2)
    assert np.all(fit.frames_used == 6)
    assert np.allclose(fit.reflectance[:, 0], r, atol=1.5)  # rounding to grey levels
    assert np.allclose(fit.ambient[:, 0], u, atol=1.0)
    assert np.all(fit.residual[:, 0] < 1.0)  # rounding only
    wrong = fit_ambient_reflectance(stack, grid, np.arange(64), uv, 1.0)  # a linear model
    assert np.all(wrong.residual[:, 0] > 5 * fit.residual[:, 0] + 2)
    assert np.all(np.abs(wrong.ambient[:, 0] - u) > 0.05 * r)
    # frames whose pattern is not uniform around the point are not used
    edge = patterns.images.copy()
    edge[2:, :, 4:] = 255 - edge[2:, :, 4:]
    fit = fit_ambient_reflectance(stack, PatternLevels.of(PatternSequence(edge, patterns.names), 1),
                                  np.arange(64), uv, 2.2)
    assert set(fit.frames_used[(uv[:, 0] == 3) | (uv[:, 0] == 4)]) == {2}  # white and black only
    assert set(fit.frames_used[(uv[:, 0] <= 2) | (uv[:, 0] >= 5)]) == {6}


def test_settings_say_where_the_reference_and_gamma_come_from():
    rig = {"cameras": {"camera": {"kind": "opencv", "color": False}},
           "projector": {"kind": "moderngl", "gamma_compensation": True}}
    cal = Calibration.model_validate({"cameras": {"camera": {"lens": {
        "size_wh": [64, 48], "fx": 50.0, "fy": 50.0, "cx": 32.0, "cy": 24.0}}}})
    s = albedo_settings(AlbedoConfig(), rig, cal, {"kind": "graycode"})
    assert s.reference_dn == (255.0,) and s.reference_mm == 650.0 and s.gamma == 1.0
    measured = cal.model_copy(update={"projector_gamma": 2.1})
    assert albedo_settings(AlbedoConfig(), rig, measured, {}).gamma == 1.0  # compensated
    rig["projector"]["gamma_compensation"] = False
    assert albedo_settings(AlbedoConfig(), rig, measured, {}).gamma == 2.1
    assert albedo_settings(AlbedoConfig(), rig, cal, {"gamma": 1.8}).gamma == 1.8  # the codec's
    given = AlbedoConfig(reference_dn=200.0, reference_distance_mm=500.0, gamma=2.4)
    s = albedo_settings(given, rig, measured, {})
    assert (s.reference_dn, s.reference_mm, s.gamma) == ((200.0,), 500.0, 2.4)
    rig["cameras"]["camera"]["color"] = True
    s = albedo_settings(AlbedoConfig(reference_dn=(200.0, 210.0, 190.0)), rig, cal, {})
    assert s.reference_dn == (200.0, 210.0, 190.0)


def _albedo_plan(data: dict) -> None:
    data["scan"]["colour"] = "albedo"
    data["scan"]["codec"] = {"kind": "graycode"}


def test_capture_writes_albedo_png_and_albedo_colours_and_process_redoes_them(tmp_path):
    rig = small_rig(tmp_path, edit=_albedo_plan)
    proc = run_cli("capture", "--rig", rig, "--out", tmp_path / "s", "--quiet", timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    png = tmp_path / "s" / "view-000" / "albedo.png"
    raw = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (256, 320)
    albedo = read_albedo_png(png)[:, :, 0]
    m = json.loads((tmp_path / "s" / "session.json").read_text())
    assert m["albedo"]["reference_dn"] == [pytest.approx(230.0 * 0.98)]
    assert m["albedo"]["sources"]["gamma"] == "default 1 (none measured)"
    rec = m["views"][0]["albedo"]
    assert rec["albedo_pixels"] == int(np.isfinite(albedo).sum()) > 0.9 * m["views"][0]["points"]
    # the blob (0.75) and the table top (0.6) at a quarter size camera: the albedo image
    # holds both (measured: half its pixels within 1.9 % of one, 90 % within 8.8 %)
    values = albedo[np.isfinite(albedo)]
    near = np.minimum(np.abs(values / 0.75 - 1), np.abs(values / 0.6 - 1))
    assert np.median(near) < 0.03 and np.mean(near < 0.1) > 0.9, np.percentile(near, [50, 90])
    # each point's colour is the albedo at its pixel, sRGB-encoded
    cloud = read_ply(tmp_path / "s" / "view-000" / "cloud.ply")
    lens = Calibration.model_validate(m["calibration"]).camera.lens()
    px = np.rint(lens.project(cloud.points.astype(np.float64))).astype(int)
    at = albedo[px[:, 1].clip(0, 255), px[:, 0].clip(0, 319)]
    ok = np.isfinite(at)
    assert ok.mean() > 0.95
    assert np.mean(cloud.colors[ok, 0] == srgb8(at[ok])) > 0.95
    assert np.all(cloud.colors[:, 0] == cloud.colors[:, 1])  # a grey camera
    before = png.read_bytes()
    png.unlink()
    proc = run_cli("process", tmp_path / "s", timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert png.read_bytes() == before  # the same frames, the same albedo


def test_albedo_with_hdr_is_refused_in_one_line(tmp_path):
    def edit(data):
        _albedo_plan(data)
        data["scan"]["hdr"] = {"exposures_us": [5000, 20000]}

    proc = run_cli("capture", "--rig", small_rig(tmp_path, edit=edit), "--out", tmp_path / "s")
    one_line_error(proc, 2, "colour: albedo", "hdr")
