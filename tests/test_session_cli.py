"""`scanner capture`, `scanner process` and `scanner check` end to end on the sim rig."""

from __future__ import annotations

import json
import shutil

import numpy as np
import open3d as o3d
import pytest

from scanner import read_ply

from .conftest import CONFIGS
from .test_config_errors import run_cli

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("scan") / "demo"
    res = run_cli("capture", "--rig", str(CONFIGS / "sim-rig.yaml"), "--out", str(out))
    assert res.returncode == 0, res.stderr
    return out, res


def test_capture_writes_a_complete_session(session):
    out, res = session
    m = json.loads((out / "session.json").read_text())
    assert m["status"] == "complete"
    assert m["software"]["name"] == "scanner" and m["software"]["version"]
    assert m["rig"]["cameras"]["camera"]["kind"] == "sim" and m["calibration"]["source"] == "sim-truth"
    assert m["codec"]["kind"] == "graycode" and len(m["pattern_names"]) == 44
    (view,) = m["views"]
    assert set(view["timings"]) >= {"capture_s", "decode_s", "triangulate_s", "write_s"}
    assert view["points"] > 900_000 and 0.5 < view["coverage"] < 1.0
    frames = np.load(out / "view-000" / "frames.npy", mmap_mode="r")  # one stack a view
    assert frames.shape == (44, 1024, 1280) and frames.dtype == np.uint8
    assert m["frame_store"]["written"] == {"0": 44} and m["pattern_names"][0] == "white"
    assert frames[0].mean() > 3 * frames[1].mean()  # white, then black
    assert "points" in res.stdout and "scan.ply" in res.stdout  # the summary


def test_clouds_open_in_open3d_and_plain_reader(session):
    out, _ = session
    for path in (out / "scan.ply", out / "view-000" / "cloud.ply"):
        ours = read_ply(path)
        pcd = o3d.io.read_point_cloud(str(path))
        assert len(pcd.points) == len(ours) > 900_000
        np.testing.assert_allclose(np.asarray(pcd.points), ours.points, atol=1e-3)
        assert pcd.has_normals() and pcd.has_colors()
        assert np.all((ours.points[:, 2] > 500) & (ours.points[:, 2] < 800))  # mm, camera frame
    header = (out / "scan.ply").read_bytes()[:400].decode("ascii", "replace")
    assert "format binary_little_endian 1.0" in header and "property float x" in header
    assert "property uchar red" in header and "property float nx" in header


def test_process_recomputes_the_same_cloud(session, tmp_path):
    out, _ = session
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "scan.ply").unlink()
    res = run_cli("process", str(copy))
    assert res.returncode == 0, res.stderr
    a, b = read_ply(out / "scan.ply"), read_ply(copy / "scan.ply")
    assert len(a) == len(b)
    np.testing.assert_array_equal(a.points, b.points)
    # other decode settings give another cloud: the OpenCV rule keeps fewer points
    res = run_cli("process", str(copy), "--rule", "opencv", "--method", "ray-plane")
    assert res.returncode == 0, res.stderr
    assert len(read_ply(copy / "scan.ply")) < 0.9 * len(a)
    m = json.loads((copy / "session.json").read_text())
    assert m["codec"]["rule"] == "opencv" and m["processed"]["triangulation"]["method"] == "ray-plane"


@pytest.mark.parametrize("damage", ["missing", "truncated"])
def test_process_names_a_bad_frame_and_changes_nothing(session, tmp_path, damage):
    out, _ = session
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    frames = copy / "view-000" / "frames.npy"
    if damage == "missing":
        frames.unlink()
    else:  # cut short in the middle of frame 17
        with open(frames, "r+b") as f:
            f.truncate(128 + 17 * 1280 * 1024 + 5000)
    before = {p: p.read_bytes() for p in (copy / "scan.ply", copy / "session.json",
                                          copy / "view-000" / "cloud.ply")}
    res = run_cli("process", str(copy))
    assert res.returncode == 2
    (line,) = res.stderr.strip().splitlines()
    if damage == "missing":
        assert "view 000: frames missing (view-000/frames.npy)" in line
    else:
        assert "view 000, frame 017 (col-bit07-inv): truncated" in line and "17 whole frames of 44" in line
    assert "Traceback" not in res.stderr
    for p, data in before.items():
        assert p.read_bytes() == data, f"{p} changed"


def test_check_opens_and_closes_each_device():
    res = run_cli("check", "--rig", str(CONFIGS / "sim-turntable.yaml"))
    assert res.returncode == 0, res.stderr
    for role in ("camera", "projector", "turntable"):
        assert f"{role}" in res.stdout and "opened and closed" in res.stdout


def test_check_reports_unavailable_real_drivers():
    res = run_cli("check", "--rig", str(CONFIGS / "rig.example.yaml"))
    assert res.returncode == 3
    assert res.stdout.count("FAILED") == 3 and "Traceback" not in res.stderr


def test_existing_session_is_never_overwritten(session):
    out, _ = session
    res = run_cli("capture", "--rig", str(CONFIGS / "sim-rig.yaml"), "--out", str(out))
    assert res.returncode == 2 and "already holds a session" in res.stderr


def test_process_takes_any_codec_parameter_and_names_a_bad_one(session, tmp_path):
    out, _ = session
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    before = (copy / "scan.ply").read_bytes()
    for args, expect in ((["--set", "bit_threshold=-1"], "decode setting: bit_threshold: Input should be "
                                                        "greater than or equal to 0 (got -1)"),
                         (["--set", "bit_treshold=5"], "decode setting: bit_treshold: unknown field"),
                         (["--set", "rule"], "--set rule: expected NAME=VALUE")):
        res = run_cli("process", str(copy), *args)
        assert res.returncode == 2, res.stderr
        (line,) = res.stderr.strip().splitlines()
        assert expect in line and "Traceback" not in res.stderr
    assert (copy / "scan.ply").read_bytes() == before  # nothing was touched
    res = run_cli("process", str(copy), "--set", "bit_threshold_rel=0.2", "--set", "rule=robust")
    assert res.returncode == 0, res.stderr
    m = json.loads((copy / "session.json").read_text())
    assert m["codec"]["bit_threshold_rel"] == 0.2 and m["frame_format"] == {"channels": 1, "dtype": "uint8"}
