"""The Python API, import hygiene, lens model, PLY, frames and failure handling."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from scanner import DeviceError, PointCloud, ScanController, build_rig, load_rig, read_ply, write_ply
from scanner.calibration import TurntableAxis
from scanner.geometry import turntable_transform
from scanner.optics import Lens
from scanner.pipeline import table_from_camera

from .conftest import CONFIGS, ROOT


def test_import_scanner_pulls_in_no_sim_window_or_open3d():
    code = ("import sys, scanner; bad = [m for m in ('sim', 'drivers', 'open3d', 'moderngl', 'glfw') "
            "if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.parametrize("command", ["register", "mesh", "brdf"])
def test_a_session_command_checks_its_folder_before_loading_open3d(tmp_path, command):
    """A mistyped session path is one error line without Open3D and the pipeline loaded
    (they took 1.1-1.7 s before the error)."""
    code = (f"import sys; from scanner.cli import main; rc = main([{command!r}, {str(tmp_path / 'nope')!r}]); "
            "print([m for m in ('open3d', 'numba', 'scanner.pipeline') if m in sys.modules]); sys.exit(rc)")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stdout.strip().splitlines()[-1] == "[]", res.stdout
    assert res.stderr.strip() == f"scanner: error: {tmp_path / 'nope'}: no session.json (not a scan session folder)"


@pytest.mark.parametrize("args, words", [
    (["register", "x", "--min-overlap", "abc"], "scanner register: error: argument --min-overlap: invalid float value: 'abc'"),
    (["capture", "--bogus"], "scanner capture: error: unrecognized arguments: --bogus"),
    ([], "scanner: error: no command given (one of: capture, process, mesh, "),
    (["frobnicate"], "scanner: error: argument command: invalid choice: 'frobnicate'"),
    (["mesh"], "scanner mesh: error: the following arguments are required: session")])
def test_a_mistyped_command_line_is_one_error_line(args, words):
    res = subprocess.run([sys.executable, "-m", "scanner", *args], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.count("\n") == 1 and res.stderr.startswith(words), res.stderr
    assert res.stderr.rstrip().endswith("--help)"), res.stderr


def test_lens_projection_matches_opencv_and_rays_invert_it():
    lens = Lens.from_params((1280, 1024), 1800, 1795, 644.2, 508.7, [-0.1, 0.05, 0.0008, -0.0005, 0.01])
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-200, 200, 500), rng.uniform(-150, 150, 500), rng.uniform(400, 900, 500)])
    ours = lens.project(pts)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), lens.K, lens.dist)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-9)
    rays = lens.rays(ours)
    np.testing.assert_allclose(rays, pts / np.linalg.norm(pts, axis=1, keepdims=True), atol=1e-9)


def test_ply_round_trip_with_and_without_attributes(tmp_path):
    rng = np.random.default_rng(1)
    full = PointCloud(rng.normal(size=(100, 3)).astype(np.float32),
                      rng.integers(0, 255, (100, 3), dtype=np.uint8),
                      rng.normal(size=(100, 3)).astype(np.float32))
    write_ply(tmp_path / "a.ply", full)
    back = read_ply(tmp_path / "a.ply")
    np.testing.assert_array_equal(back.points, full.points)
    np.testing.assert_array_equal(back.colors, full.colors)
    np.testing.assert_array_equal(back.normals, full.normals)
    write_ply(tmp_path / "b.ply", PointCloud(full.points))
    bare = read_ply(tmp_path / "b.ply")
    assert bare.colors is None and bare.normals is None and len(bare) == 100
    (tmp_path / "c.ply").write_bytes((tmp_path / "a.ply").read_bytes()[:-50])
    with pytest.raises(Exception, match="truncated"):
        read_ply(tmp_path / "c.ply")


def test_turntable_frame_undoes_the_rotation():
    from scanner.calibration import Calibration, LensParams, RigidTransform

    lens = LensParams(size_wh=(64, 48), fx=50, fy=50, cx=32, cy=24)
    axis = TurntableAxis(point_mm=(5.0, 40.0, 610.0), direction=(0.02, -1.0, 0.04))
    cal = Calibration(camera=lens, projector=lens, proj_from_cam=RigidTransform(), turntable=axis)
    p0 = np.array([30.0, -20.0, 580.0, 1.0])
    ref = table_from_camera(cal, 0.0) @ p0
    for deg in (45, 170, 315):
        moved = turntable_transform(np.array(axis.point_mm), np.array(axis.direction), np.radians(deg)) @ p0
        np.testing.assert_allclose(table_from_camera(cal, np.radians(deg)) @ moved, ref, atol=1e-9)
    # the turntable frame's z axis is the rotation axis
    a = np.array(axis.direction) / np.linalg.norm(axis.direction)
    np.testing.assert_allclose(table_from_camera(cal, 0.0)[:3, :3] @ a, [0, 0, 1], atol=1e-12)


class FailingCamera:
    """Fake camera: passes frames through from a real one, then disconnects."""

    def __init__(self, inner, fail_after: int) -> None:
        self.inner, self.left = inner, fail_after
        self.size_wh = inner.size_wh

    def open(self):
        self.inner.open()

    def close(self):
        self.inner.close()

    def grab(self, not_before, timeout_s):
        if self.left == 0:
            raise DeviceError("camera disconnected")
        self.left -= 1
        return self.inner.grab(not_before, timeout_s)


@pytest.mark.slow
def test_a_failure_mid_scan_keeps_the_views_already_captured(tmp_path):
    cfg = load_rig(CONFIGS / "sim-turntable.yaml")
    plan = cfg.scan.model_copy(update={"angles_deg": [0.0, 90.0]})
    rig = build_rig(cfg)
    rig.camera = FailingCamera(rig.camera, fail_after=(1 + 44) + (1 + 10))  # a settled reference frame, then the patterns
    out = tmp_path / "broken"
    with pytest.raises(DeviceError, match="disconnected"):
        with rig:
            ScanController(rig, plan=plan, out_dir=out).run()
    m = json.loads((out / "session.json").read_text())
    assert m["status"].startswith("failed: camera disconnected")
    assert [v["index"] for v in m["views"]] == [0]
    assert len(read_ply(out / "view-000" / "cloud.ply")) == m["views"][0]["points"] > 10_000
    assert np.load(out / "view-000" / "frames.npy").shape[0] == 44
    assert np.load(out / "view-001" / "frames.npy").shape[0] == 10  # frames before the failure
    assert m["frame_store"]["written"] == {"0": 44, "1": 10}
    assert not rig.camera.inner.is_open and not rig.projector.is_open  # closed in finally
