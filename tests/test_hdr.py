"""HDR capture: the sequence at several exposures, fused per pixel before decoding, on a
sim scene with a 60:1 albedo range (a bright sphere on a very dark plane)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from scanner import build_rig
from scanner.config import parse_rig
from scanner.controller import ScanController
from scanner.hdr import fuse_exposures
from scanner.types import CaptureStack
from sim.world import SimWorld

from .conftest import CONFIGS, ROOT

EXPOSURES = [5000.0, 320000.0]  # us: the bright sphere fits the first, the dark plane the second


def hdr_rig_data(hdr: bool) -> dict:
    data = yaml.safe_load((CONFIGS / "sim-rig.yaml").read_text())
    # full size: the stale-frame check needs the camera to resolve the finest stripes
    data["camera"].update(supersampling=1, max_exposure_us=400000.0)
    data["scene"] = {"ambient": 0.03, "objects": [
        {"name": "bright", "kind": "sphere", "radius_mm": 60.0, "albedo": 0.9,
         "pose": {"translation_mm": [-40.0, 0.0, 600.0]}},
        {"name": "dark-plane", "kind": "plane", "size_mm": [500.0, 400.0], "albedo": 0.015,
         "pose": {"translation_mm": [0.0, 0.0, 700.0], "rotvec_deg": [0.0, 20.0, 0.0]}},
    ]}
    if hdr:
        data["scan"]["hdr"] = {"exposures_us": EXPOSURES}
    return data


def lit_decoded_fraction(config, stack_of) -> tuple[float, float]:
    """Decoded fraction of the fully lit pixels, overall and on the dark plane."""
    with build_rig(config) as rig:
        controller = ScanController(rig)
        rig.projector.load(controller.sequence)
        corr = controller.codec.decode(stack_of(controller), controller.projector_size)
        gt = rig.backend(SimWorld).ground_truth()
    lit = gt.seen & (gt.lit_fraction == 1) & gt.pure
    dark = lit & (gt.object_id == 1)
    return float(corr.valid[lit].mean()), float(corr.valid[dark].mean())


@pytest.mark.slow
def test_hdr_decodes_the_dark_plane_a_single_exposure_loses():
    from scanner.controller import capture_frames

    def single(c):  # the camera's own exposure (16.7 ms): the bright sphere unclipped
        return capture_frames(c.rig, c.sequence, c.plan.timeouts)

    plain = parse_rig(hdr_rig_data(hdr=False))
    fused = parse_rig(hdr_rig_data(hdr=True))
    one, one_dark = lit_decoded_fraction(plain, single)
    many, many_dark = lit_decoded_fraction(fused, lambda c: c._capture_hdr().stack)
    print(f"lit pixels decoded: single exposure {one:.4f} (dark plane {one_dark:.4f}), "
          f"HDR {EXPOSURES} {many:.4f} (dark plane {many_dark:.4f})")
    assert many >= 0.98 and one <= 0.80
    assert many_dark >= 0.98


def test_fusion_takes_each_pixel_from_its_longest_unclipped_exposure():
    names = ("white", "black", "p")
    short = np.array([[[100, 3]], [[10, 1]], [[60, 2]]], np.uint8)  # (3 patterns, 1, 2 px)
    long_ = np.array([[[255, 120]], [[80, 20]], [[255, 90]]], np.uint8)  # pixel 0 clips
    fused = fuse_exposures([CaptureStack(short, names), CaptureStack(long_, names)],
                           [1000.0, 8000.0], white_index=0)
    assert fused.exposure_index.tolist() == [[0, 1]]
    assert fused.stack.frames[:, 0, 0].tolist() == [100, 10, 60]  # the short exposure's
    assert fused.stack.frames[:, 0, 1].tolist() == [120, 20, 90]  # the long exposure's
    with pytest.raises(ValueError):
        fuse_exposures([CaptureStack(short, names)], [1000.0], 0)


def test_hdr_section_is_validated_and_a_camera_without_exposure_control_refused(tmp_path):
    data = hdr_rig_data(hdr=True)
    data["scan"]["hdr"]["exposures_us"] = [40000.0, 5000.0]
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    res = subprocess.run([sys.executable, "-m", "scanner", "check", "--rig", str(path)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "scan.hdr.exposures_us" in res.stderr and "ascending" in res.stderr
    assert "Traceback" not in res.stderr
    config = parse_rig(hdr_rig_data(hdr=True))
    with build_rig(config) as rig:
        class NoExposure:  # the camera's other calls, but no set_exposure
            def __init__(self, inner):
                self.inner = inner

            def __getattr__(self, name):
                if name == "set_exposure":
                    raise AttributeError(name)
                return getattr(self.inner, name)

        rig.camera = NoExposure(rig.camera)
        with pytest.raises(Exception, match="no exposure control"):
            ScanController(rig).run()


@pytest.mark.slow
def test_hdr_scan_through_the_cli_keeps_the_exposure_map(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(hdr_rig_data(hdr=True)))
    res = subprocess.run([sys.executable, "-m", "scanner", "capture", "--rig", str(path), "--out",
                          str(tmp_path / "s"), "--quiet"], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    m = json.loads((tmp_path / "s" / "session.json").read_text())
    assert m["hdr_exposures_us"] == EXPOSURES and m["views"][0]["points"] > 0
    import cv2

    index = cv2.imread(str(tmp_path / "s" / "view-000" / "exposure-index.png"), cv2.IMREAD_UNCHANGED)
    assert set(np.unique(index)) == {0, 1}  # the sphere short, the plane long
    assert np.load(tmp_path / "s" / "view-000" / "frames.npy").shape[0] == len(m["pattern_names"])
    res = subprocess.run([sys.executable, "-m", "scanner", "process", str(tmp_path / "s")], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    again = json.loads((tmp_path / "s" / "session.json").read_text())
    assert again["views"][0]["points"] == m["views"][0]["points"]  # the fused frames reprocess alike
