"""Sim realism (issue 10): thin-lens defocus, specular lobes, lens terms the calibration
does not fit, and exposure changes between grabs for HDR; all off by default."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml
from scipy.optimize import curve_fit
from scipy.special import ndtr

from scanner import ConfigError, build_rig, load_rig
from scanner.config import parse_rig
from scanner.optics import Lens
from scanner.types import PatternSequence
from sim import defocus
from sim.lens import FullModelLens, lens_vector
from sim.world import SimWorld

from .conftest import CONFIGS

RIG = CONFIGS / "sim-rig.yaml"


def rig_data(width: int = 400, height: int = 320, name: str = "sim-rig.yaml") -> dict:
    """A shipped rig file's mapping, its camera at a lower resolution (same field of view)."""
    data = yaml.safe_load((CONFIGS / name).read_text())
    lens = data["camera"]["lens"]
    s = width / lens["size_wh"][0]
    lens.update(size_wh=[width, height], fx=lens["fx"] * s, fy=lens["fy"] * s, cx=lens["cx"] * s,
                cy=lens["cy"] * s)
    return data


def noiseless(data: dict) -> dict:
    """No sensor noise, 16-bit levels (quantisation 0.004 DN), no lens distortion."""
    cam = data["camera"]
    cam.update(read_noise_dn=0.0, full_well_e=1e15, bit_depth=16, white_level_dn=100.0)
    cam["lens"]["dist"] = [0.0] * 5
    data["projector"]["lens"]["dist"] = [0.0] * 5
    return data


def pose(rotvec_deg, local_offset, centre) -> dict:
    """A pose turned by ``rotvec_deg`` whose local ``local_offset`` sits at ``centre``
    relative to the unturned origin (coplanar plates side by side)."""
    rot = cv2.Rodrigues(np.radians(np.asarray(rotvec_deg, np.float64)))[0]
    t = rot @ np.asarray(local_offset, np.float64) + np.asarray(centre, np.float64)
    return {"rotvec_deg": list(rotvec_deg), "translation_mm": [float(x) for x in t]}


def frame(world: SimWorld, pattern: np.ndarray) -> np.ndarray:
    """The frame of one pattern in DN (grey levels of 8 bits; 16-bit frames scaled)."""
    world.set_pattern(pattern)
    image = world.render(np.random.default_rng(0))
    return image / (257.0 if image.dtype == np.uint16 else 1.0)


def edge_sigma(profile: np.ndarray) -> float:
    """Gaussian sigma (px) of an edge: a step blurred by a Gaussian on a linear trend."""
    x = np.arange(len(profile), dtype=np.float64)

    def model(x, a, b, c, x0, s):
        return a + b * (x - x0) + c * ndtr((x - x0) / s)

    x0 = float(np.argmax(np.abs(np.gradient(profile))))
    p0 = [profile[0], 0.0, profile[-1] - profile[0], x0, 1.5]
    popt, _ = curve_fit(model, x, profile, p0=p0, maxfev=20000)
    return abs(popt[4])


TILT = (50.0, 0.0, 0.0)  # plates turned about the camera's x axis: depth changes by row only
WINDOW = 24  # px either side of the edge


def test_camera_defocus_edge_width_follows_the_thin_lens():
    """Two coplanar plates (albedo 0.2 | 0.8) meet along camera x = 0, a vertical edge in
    the image, on a plane tilted through the focus distance. Per row, the edge's Gaussian
    width with defocus, less the width without (in variance), is the thin-lens disc's
    sigma = aperture * f_px * |1/z - 1/focus| / 4 at that row's depth. Tolerance: 4 %
    + 0.08 px. The bank blends two levels 1.25x apart in variance (second moment exact),
    but the blend is not quite a Gaussian and the fit sees a 48 px window; measured
    errors are about half of that."""
    data = noiseless(rig_data())
    data["scene"] = {"ambient": 0.03, "objects": [
        {"kind": "plane", "size_mm": [300, 900], "albedo": 0.2, "pose": pose(TILT, [-150, 0, 0], [0, 0, 600])},
        {"kind": "plane", "size_mm": [300, 900], "albedo": 0.8, "pose": pose(TILT, [150, 0, 0], [0, 0, 600])}]}
    sharp = SimWorld(parse_rig(data, RIG))
    data["camera"]["defocus"] = {"focus_mm": 600.0, "aperture_mm": 30.0}
    blurred = SimWorld(parse_rig(data, RIG))
    white = np.full((800, 1280), 255, np.uint8)
    a, b = frame(sharp, white), frame(blurred, white)
    truth = sharp.ground_truth()
    cx = sharp.camera_lens.K[0, 2]
    c0 = int(round(cx))
    f_px = sharp.camera_lens.K[0, 0]
    window = slice(c0 - WINDOW, c0 + WINDOW)
    rows = np.array([r for r in range(6, 316, 10) if truth.lit[r - 2:r + 3, window].all()])
    z = truth.points[rows, c0, 2]
    predicted = 30.0 * f_px * np.abs(1 / z - 1 / 600.0) / 4
    measured = np.array([np.sqrt(max(edge_sigma(b[r, window]) ** 2 - edge_sigma(a[r, window]) ** 2, 0.0))
                         for r in rows])
    assert len(rows) >= 20 and z.min() < 500 and z.max() > 750  # both sides of focus, far off
    assert predicted.max() > 1.7 and predicted.min() < 0.2
    assert np.all(np.abs(measured - predicted) <= 0.04 * predicted + 0.08), np.c_[z, predicted, measured]
    # the fixed blur alone outside defocus: the sharp frame's edge is as wide on every row
    base = [edge_sigma(a[r, window]) for r in rows]
    assert np.ptp(base) < 0.1


def test_projector_defocus_edge_width_follows_the_thin_lens():
    """A projector step (columns < 640 dark) on a tilted plane. Along a camera row the
    lit pattern is a function of projector u alone, so the edge's width in projector
    pixels is its width in camera pixels times |du/dx| (the truth's); with defocus, less
    without (in variance), it is the projector's thin-lens sigma at the depth (projector
    frame) of the surface there. Tolerance as for the camera (5 % + 0.15 proj px: the
    width is measured through the camera's sampling at about 2.7 proj px per camera px)."""
    data = noiseless(rig_data())
    data["scene"] = {"ambient": 0.03, "objects": [
        {"kind": "plane", "size_mm": [600, 900], "albedo": 0.8, "pose": pose(TILT, [0, 0, 0], [0, 0, 600])}]}
    sharp = SimWorld(parse_rig(data, RIG))
    data["projector"]["defocus"] = {"focus_mm": 650.0, "aperture_mm": 30.0}
    blurred = SimWorld(parse_rig(data, RIG))
    step = np.zeros((800, 1280), np.uint8)
    step[:, 640:] = 255
    a, b = frame(sharp, step), frame(blurred, step)
    truth = sharp.ground_truth()
    pfw = sharp.projector_from_world
    checked = []
    for r in range(12, 310, 12):
        u = truth.u[r]
        c0 = int(np.nanargmin(np.abs(u - 639.5)))
        if not (WINDOW < c0 < 400 - WINDOW) or not truth.lit[r - 2:r + 3, c0 - WINDOW:c0 + WINDOW].all():
            continue
        window = slice(c0 - WINDOW, c0 + WINDOW)
        du_dx = abs(np.polyfit(np.arange(2 * WINDOW), u[window], 1)[0])
        extra = edge_sigma(b[r, window]) ** 2 - edge_sigma(a[r, window]) ** 2
        measured = np.sqrt(max(extra, 0.0)) * du_dx
        zp = truth.points[r, c0] @ pfw[2, :3] + pfw[2, 3]
        predicted = 30.0 * 1500.0 * abs(1 / zp - 1 / 650.0) / 4
        checked.append((zp, predicted, measured))
    zp, predicted, measured = np.array(checked).T
    assert len(checked) >= 15 and zp.min() < 550 and zp.max() > 750
    assert predicted.max() > 4.0 and predicted.min() < 0.5
    assert np.all(np.abs(measured - predicted) <= 0.05 * predicted + 0.15), np.c_[zp, predicted, measured]


def test_blur_bank_weights_keep_the_second_moment_and_fill_the_background():
    sigma = np.random.default_rng(3).uniform(0.4, 6.0, size=(50, 60))
    bank = defocus.bank(sigma)
    lv = bank.levels
    assert lv[0] == pytest.approx(sigma.min()) and lv[-1] >= sigma.max()
    assert np.allclose(lv[1:], np.maximum(1.25 * lv[:-1], lv[:-1] + 0.2))  # 1.25x or 0.2 px apart
    assert lv[-2] < sigma.max()  # no level beyond the one needed
    k, w = bank.index.astype(int), bank.weight.astype(np.float64)
    assert np.allclose((1 - w) * lv[k] ** 2 + w * lv[k + 1] ** 2, sigma**2, rtol=1e-6)
    # unused samples neither widen the levels nor blend
    use = sigma < 3.0
    part = defocus.bank(sigma, use=use)
    assert part.levels[-1] < 3.8 and (part.weight[~use] == 0).all() and (part.index[~use] == 0).all()
    # pixels seeing nothing take the sigma of the nearest pixel that sees something
    values = np.zeros((5, 7))
    values[:, :2], values[:, 5:] = 1.0, 3.0
    known = values > 0
    filled = defocus.fill_from_nearest(values, known)
    assert np.array_equal(filled[:, 2], np.ones(5)) and np.array_equal(filled[:, 4], np.full(5, 3.0))


def glint(centre, radius, light, iterations: int = 50) -> np.ndarray:
    """The point of a sphere (camera frame) whose normal bisects the directions to the
    camera (origin) and to ``light``: the peak of a Blinn-Phong lobe."""
    n = np.asarray(light, np.float64) - centre
    n /= np.linalg.norm(n)
    for _ in range(iterations):
        p = centre + radius * n
        h = -p / np.linalg.norm(p) + (light - p) / np.linalg.norm(light - p)
        n = h / np.linalg.norm(h)
    return centre + radius * n


def test_specular_lobe_peaks_where_the_normal_bisects_projector_and_camera():
    data = noiseless(rig_data(640, 512))
    data["camera"]["white_level_dn"] = 30.0
    centre = np.array([20.0, -10.0, 600.0])
    sphere = {"kind": "sphere", "radius_mm": 40.0, "albedo": 0.3,
              "pose": {"translation_mm": centre.tolist()}}
    matte = SimWorld(parse_rig({**data, "scene": {"objects": [sphere]}}, RIG))
    glossy = {**sphere, "specular": {"strength": 4.0, "shininess": 300.0}}
    shiny = SimWorld(parse_rig({**data, "scene": {"objects": [glossy]}}, RIG))
    white = np.full((800, 1280), 255, np.uint8)
    lobe = frame(shiny, white) - frame(matte, white)
    assert lobe.min() > -0.01  # the matte part is the same
    light = shiny.world_from_projector[:3, 3]
    expected = shiny.camera_lens.project(glint(centre, 40.0, light)[None])[0]
    y, x = np.unravel_index(np.argmax(lobe), lobe.shape)
    win = lobe[y - 6:y + 7, x - 6:x + 7]
    win = np.where(win > 0.3 * win.max(), win, 0.0)
    gy, gx = np.mgrid[y - 6:y + 7, x - 6:x + 7]
    found = np.array([(gx * win).sum(), (gy * win).sum()]) / win.sum()
    assert np.linalg.norm(found - expected) < 0.3, (found, expected)
    # its height: strength * white * (reference / distance to the projector)^2, less the blur
    dist = np.linalg.norm(light - glint(centre, 40.0, light))
    peak = 4.0 * 30.0 * (650.0 / dist) ** 2
    assert 0.5 * peak < lobe.max() < 1.01 * peak
    yy, xx = np.indices(lobe.shape)
    assert lobe[np.hypot(xx - x, yy - y) > 30].max() < 1e-3 * lobe.max()  # one lobe, nothing else


FULL = {"rational": [0.02, -0.01, 0.004], "thin_prism": [0.002, -0.001, 0.0015, 0.0005]}


def test_lens_terms_the_calibration_lacks_project_as_opencv_does():
    data = rig_data(320, 256)
    data["camera"]["lens"].update(FULL)
    data["projector"]["lens"].update(rational=[0.05, 0.0, -0.01], thin_prism=[-0.003, 0.001, 0.002, -0.001])
    world = SimWorld(parse_rig(data, RIG))
    cam, proj = world.camera_lens, world.projector_lens
    assert isinstance(cam, FullModelLens) and len(cam.dist) == 12 and len(lens_vector(proj)) == 16
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(500, 3)) * [150, 120, 50] + [0, 0, 600]
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.dist)
    assert np.allclose(cam.project(pts), ref.reshape(-1, 2), atol=1e-9)
    # camera rays through the pixel centres land on those pixels under OpenCV's model
    truth = world.ground_truth()
    seen = truth.seen
    back, _ = cv2.projectPoints(truth.points[seen], np.zeros(3), np.zeros(3), cam.K, cam.dist)
    rows, cols = np.nonzero(seen)
    assert np.abs(back.reshape(-1, 2) - np.c_[cols, rows]).max() < 1e-6
    # the compiled caster and the ground truth project hits into the projector the same way
    cast = world._cast_rays(world._rays(np.zeros(1)), keep_points=True)
    pfw = world.projector_from_world
    rvec = cv2.Rodrigues(pfw[:3, :3])[0]
    lit = cast.lit
    ref, _ = cv2.projectPoints(cast.points[lit], rvec, pfw[:3, 3], proj.K, proj.dist)
    ref = ref.reshape(-1, 2)
    assert lit.sum() > 10000
    assert np.abs(np.c_[cast.map_u[lit], cast.map_v[lit]] - ref).max() < 2e-3  # float32 tables
    assert np.abs(np.c_[truth.u[lit], truth.v[lit]] - ref).max() < 1e-6
    # the true calibration holds the five terms only: a mismatch of pixels at the corners
    cal = world.true_calibration()
    five = cal.projector.lens()
    assert len(cal.projector.dist) == 5 and type(five) is Lens
    pp = cast.points[lit] @ pfw[:3, :3].T + pfw[:3, 3]
    assert np.abs(five.project(pp) - ref).max() > 1.0


def test_lens_and_material_mistakes_are_config_errors_naming_the_field(tmp_path):
    data = rig_data()
    data["camera"]["lens"]["thin_prism"] = [0.1, 0.2]
    data["scene"] = "../../configs/scenes/vdi2634.yaml"
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"camera\.lens\.thin_prism"):
        load_rig(path)
    data["camera"]["lens"]["thin_prism"] = [0.0] * 4
    data["projector"]["defocus"] = {"focus_mm": -5, "aperture_mm": 4}
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"projector\.defocus\.focus_mm"):
        load_rig(path)


def test_features_off_keep_the_default_path():
    data = rig_data(200, 160)
    data["camera"]["lens"].update(rational=[0.0, 0.0, 0.0], thin_prism=[0.0] * 4)
    data["camera"]["defocus"] = None
    world = SimWorld(parse_rig(data, RIG))
    assert type(world.camera_lens) is Lens and len(lens_vector(world.projector_lens)) == 9
    cast = world._view()
    assert cast.inv_depth is None and cast.camera_bank is None and cast.projector_bank is None


def test_hdr_rig_needs_several_exposures_per_pattern():
    """configs/sim-rig-hdr.yaml: at the configured exposure the glossy sphere saturates
    around its highlight and the dark one is lost in the read noise; the camera's
    set_exposure between grabs of one pattern brings both into range, and the signal
    scales with the exposure."""
    cfg = load_rig(CONFIGS / "sim-rig-hdr.yaml")
    albedo = {o.name: o.albedo for o in cfg.scene.objects}
    assert albedo["sphere-glossy"] / albedo["sphere-dark"] >= 50
    data = rig_data(320, 256, "sim-rig-hdr.yaml")
    cfg = parse_rig(data, CONFIGS / "sim-rig-hdr.yaml")
    white = PatternSequence(np.full((1, 800, 1280), 255, np.uint8), ("white",))
    with build_rig(cfg) as rig:
        world = rig.backend(SimWorld)
        cam = rig.camera
        rig.projector.load(white)
        t = rig.projector.show(0, 1.0)
        e0 = cam.exposure_us
        frames = {}
        for scale in (1.0, 1 / 8, 12.0):
            wanted = min(e0 * scale, cam.max_exposure_us)  # 12x: 200 ms, the sensor's longest
            assert cam.set_exposure(wanted) == pytest.approx(wanted)
            frames[scale] = cam.grab(t, 1.0).image.astype(np.float64)
        truth = world.ground_truth()
    names = [b.name for b in world.bodies]
    dark = truth.object_id == names.index("sphere-dark")
    glossy = truth.object_id == names.index("sphere-glossy")
    lit = truth.lit & truth.pure
    assert (frames[1.0][glossy] == 255).sum() > 100  # the highlight saturates
    assert frames[1 / 8][glossy].max() < 255  # and fits at an eighth of the exposure
    assert np.median(frames[1.0][dark & lit]) < 8  # the dark sphere: a few DN
    assert np.median(frames[12.0][dark & lit]) > 25  # 12 times the exposure: well above the noise
    ok = glossy & lit & (frames[1.0] < 250) & (frames[1 / 8] > 20)
    ratio = np.median(frames[1.0][ok] / frames[1 / 8][ok])
    assert ok.sum() > 100 and ratio == pytest.approx(8.0, rel=0.03)
    # the brightest point of the short exposure is the lobe's analytic peak
    body = world.bodies[names.index("sphere-glossy")]
    centre = body.pose[:3, 3]
    expected = world.camera_lens.project(glint(centre, 25.0, world.world_from_projector[:3, 3])[None])[0]
    img = cv2.GaussianBlur(frames[1 / 8], (0, 0), 1.0) * glossy
    y, x = np.unravel_index(np.argmax(img), img.shape)
    assert np.hypot(x - expected[0], y - expected[1]) < 1.5
