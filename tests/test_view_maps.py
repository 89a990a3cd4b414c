"""Each view's depth, coverage and confidence PNGs (scanner.view_maps), as `scanner capture`
and `scanner process` write them, against the sim's true depth and the view's cloud."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from scanner import build_rig, load_rig, read_ply
from scanner.calibration.model import Calibration
from scanner.view_maps import read_depth_mm
from sim.world import SimWorld

from .test_config_errors import run_cli
from .test_faults import small_rig

pytestmark = pytest.mark.slow

MAPS = ("depth.png", "coverage.png", "confidence.png")


@pytest.fixture(scope="module")
def scanned(tmp_path_factory):
    """A one-view session of the default rig's camera scaled down 4x (320 x 256), and its
    rig file."""
    tmp = tmp_path_factory.mktemp("maps")
    rig = small_rig(tmp, base="sim-rig.yaml")
    proc = run_cli("capture", "--rig", rig, "--out", tmp / "s", "--quiet")
    assert proc.returncode == 0, proc.stderr
    return tmp / "s", rig, proc


def _image(path):
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None, path
    return img


def _cloud_pixels(session, cloud) -> np.ndarray:
    """(N, 2) column, row of each point: the point projected through the camera lens (the
    points lie on their pixel's ray, within 1e-4 px)."""
    m = json.loads((session / "session.json").read_text())
    uv = Calibration.model_validate(m["calibration"]).camera.lens().project(cloud.points.astype(np.float64))
    px = np.rint(uv).astype(np.int64)
    assert np.abs(uv - px).max() < 1e-3
    return px


def test_capture_writes_the_maps_and_says_so(scanned):
    session, _, proc = scanned
    view = session / "view-000"
    for name in MAPS:
        assert (view / name).is_file(), name
    assert f"wrote {view}/: cloud.ply, depth.png, coverage.png, confidence.png" in proc.stdout
    assert f"wrote {session / 'scan.ply'}" in proc.stdout
    m = json.loads((session / "session.json").read_text())
    assert m["view_maps"]["depth"]["unit_mm"] == 0.1 and m["view_maps"]["depth"]["dtype"] == "uint16"
    depth, cov, conf = (_image(view / n) for n in MAPS)
    assert depth.dtype == np.uint16 and cov.dtype == np.uint8 and conf.dtype == np.uint8
    assert depth.shape == cov.shape == conf.shape == (256, 320)


def test_depth_png_is_the_true_depth(scanned):
    """Depth against the sim's true z at each pixel centre: plain Gray code codes are whole
    projector pixels, so about 0.3 mm median as the cloud's own distance to the surface;
    only a few silhouette pixels (the true ray at the centre misses the decoded body)
    are far off."""
    session, rig, _ = scanned
    unit = json.loads((session / "session.json").read_text())["view_maps"]["depth"]["unit_mm"]
    depth = read_depth_mm(session / "view-000" / "depth.png", unit)
    with build_rig(load_rig(rig)) as r:
        true_z = r.backend(SimWorld).ground_truth().points[..., 2]
    has = np.isfinite(depth)
    assert has.sum() > 50_000
    err = np.abs(depth[has] - true_z[has])
    assert np.all(np.isfinite(err))  # every depth pixel sees the scene
    med, p99, far = np.median(err), np.percentile(err, 99), np.mean(err > 5)
    print(f"depth.png - true z over {has.sum()} pixels: median {med:.3f} mm, p99 {p99:.3f} mm, "
          f"{100 * far:.3f} % over 5 mm")
    assert med < 0.4 and p99 < 1.5 and far < 0.001


def test_coverage_is_the_pixels_with_points_and_depth_confidence_are_theirs(scanned):
    session, _, _ = scanned
    view = session / "view-000"
    depth, cov, conf = (_image(view / n) for n in MAPS)
    cloud = read_ply(view / "cloud.ply")
    px = _cloud_pixels(session, cloud)
    mask = np.zeros(cov.shape, bool)
    mask[px[:, 1], px[:, 0]] = True
    assert set(np.unique(cov)) == {0, 255}
    np.testing.assert_array_equal(cov == 255, mask)
    assert np.count_nonzero(cov) == len(cloud)  # one point a pixel
    np.testing.assert_array_equal(depth > 0, mask)
    np.testing.assert_array_equal(depth[px[:, 1], px[:, 0]],
                                  np.rint(cloud.points[:, 2].astype(np.float64) / 0.1).astype(np.uint16))
    np.testing.assert_array_equal(conf[px[:, 1], px[:, 0]],
                                  np.rint(255 * cloud.confidence.astype(np.float64)).astype(np.uint8))
    assert conf[~mask].max() == 0 and conf[mask].max() > 50


def test_process_rewrites_the_maps_with_the_new_cloud(scanned, tmp_path):
    session, _, _ = scanned
    copy = shutil.copytree(session, tmp_path / "s")
    before = _image(copy / "view-000" / "coverage.png")
    (copy / "view-000" / "depth.png").unlink()
    proc = run_cli("process", copy, "--rule", "opencv")
    assert proc.returncode == 0, proc.stderr
    view = copy / "view-000"
    assert f"wrote {view}/: cloud.ply, depth.png, coverage.png, confidence.png" in proc.stdout
    cloud = read_ply(view / "cloud.ply")
    depth, cov, _ = (_image(view / n) for n in MAPS)
    assert np.count_nonzero(cov) == len(cloud) < 0.95 * np.count_nonzero(before)  # fewer pixels kept
    outside = np.count_nonzero((cov > 0) & (before == 0))
    print(f"opencv rule: {len(cloud)} pixels with points, robust {np.count_nonzero(before)}; "
          f"{outside} not among the robust rule's")
    assert outside < 0.01 * len(cloud)  # nearly a subset of the robust rule's (0.2 %)
    px = _cloud_pixels(copy, cloud)
    np.testing.assert_array_equal(depth[px[:, 1], px[:, 0]],
                                  np.rint(cloud.points[:, 2].astype(np.float64) / 0.1).astype(np.uint16))
    assert not list(copy.rglob("*.processing.*"))
