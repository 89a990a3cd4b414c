"""An 8-view turntable scan of a mesh object, merged with the true axis, vs the mesh."""

from __future__ import annotations

import numpy as np
import pytest

from scanner import ScanController, build_rig, load_rig, read_ply
from scanner.geometry import invert_transform
from scanner.pipeline import table_from_camera
from sim.world import SimWorld

from .conftest import CONFIGS

pytestmark = pytest.mark.slow


def test_eight_views_merge_onto_the_true_surface(tmp_path):
    cfg = load_rig(CONFIGS / "sim-turntable.yaml")
    with build_rig(cfg) as rig:
        plan = cfg.scan.model_copy(update={"stages": []})  # the turntable's own merge (no register, mesh)
        ctl = ScanController(rig, plan=plan, out_dir=tmp_path / "tt", save_frames=False)
        result = ctl.run()
        world = rig.backend(SimWorld)
    assert result.status == "complete" and len(result.views) == 8
    assert [v["angle_deg"] for v in result.views] == pytest.approx(list(range(0, 360, 45)))
    scan = read_ply(tmp_path / "tt" / "scan.ply")
    assert len(scan) == len(result.cloud) > 400_000
    # the merged cloud, taken back to the camera frame at angle 0, lies on the true surface
    world.set_turntable_angle(0.0)
    cam0 = scan.transformed(invert_transform(table_from_camera(ctl.calibration, 0.0)))
    dist = world.distance_to_surface(cam0.points)
    rms = float(np.sqrt(np.mean(dist**2)))
    print(f"8-view merge: {len(scan)} points, RMS {rms:.3f} mm, p99 {np.percentile(dist, 99):.3f} mm")
    assert rms < 0.5
    assert np.percentile(dist, 99) < 1.5
    # every side of the object was seen: points in all eight 45-degree sectors around the axis
    blob = cam0.points[dist < 1.0]
    axis = ctl.calibration.turntable
    rel = blob - np.asarray(axis.point_mm)
    sectors = np.floor((np.degrees(np.arctan2(rel[:, 0], rel[:, 2])) + 180) / 45).astype(int)
    assert len(np.unique(sectors)) == 8
    # view clouds stay in the camera frame of their view
    v3 = read_ply(tmp_path / "tt" / "view-003" / "cloud.ply")
    world.set_turntable_angle(np.radians(135))
    assert np.sqrt(np.mean(world.distance_to_surface(v3.points) ** 2)) < 0.5
