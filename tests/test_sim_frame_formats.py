"""A colour (H, W, 3) sim camera and a 12-bit (uint16) one, each through capture, the
session folder, reprocessing and Gray code decoding on the luminance: the same 3D figures
as the default grey 8-bit camera, within noise, and colour where the scene has it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scanner import ScanController, build_rig, load_rig, process_session
from sim.world import SimWorld

from .conftest import CONFIGS
from .test_sim_accuracy import check_3d

pytestmark = pytest.mark.slow

GREY_SURFACE_RMS = 0.385  # mm, the default camera's (README, tests/test_sim_accuracy.py)


class _View:
    """What check_3d needs of a capture: ground truth and the world of the scan."""

    def __init__(self, truth, world):
        self.truth, self.world = truth, world


@pytest.mark.parametrize("camera", [{"color": True}, {"bit_depth": 12}], ids=["rgb8", "grey12"])
def test_colour_and_16bit_sim_cameras_scan_like_the_grey_one(tmp_path, camera):
    config = load_rig(CONFIGS / "sim-rig.yaml")
    scene = config.scene.model_copy(update={"objects": [
        o.model_copy(update={"color": (1.0, 0.45, 0.2)}) if o.name == "sphere-left" else o
        for o in config.scene.objects]})
    config = config.with_camera(config.camera.model_copy(update=camera)).model_copy(
        update={"scene": scene})
    out = tmp_path / "session"
    with build_rig(config) as rig:
        result = ScanController(rig, out_dir=out).run()
        world = rig.backend(SimWorld)
        truth = world.ground_truth()
    assert result.status == "complete"
    dtype, channels = ("uint16", 1) if "bit_depth" in camera else ("uint8", 3)
    manifest = json.loads((out / "session.json").read_text())
    assert manifest["frame_format"] == {"channels": channels, "dtype": dtype}
    white = np.load(out / "view-000" / "frames.npy", mmap_mode="r")[0]
    assert white.dtype == dtype and white.ndim == (3 if channels == 3 else 2)
    assert manifest["frame_store"]["frame_shape"] == list(white.shape)

    cloud = result.view_clouds[0]
    spheres, spacing, plane, angle, rms = check_3d(_View(truth, world), cloud)
    print(f"{camera}: {len(cloud)} points, radii {spheres[0].radius:.3f} {spheres[1].radius:.3f} "
          f"spacing {spacing:.3f} plane rms {plane.rms:.3f} surface rms {rms:.3f}")
    assert len(cloud) > 900_000 and abs(rms - GREY_SURFACE_RMS) < 0.03
    if channels == 3:  # the tinted sphere is orange in the cloud, the rest grey
        ids = truth.object_id.ravel()[cloud.pixels]
        names = [b.name for b in world.bodies]
        c = cloud.colors.astype(float)
        tinted = c[ids == names.index("sphere-left")]
        plain = c[ids == names.index("sphere-right")]
        assert np.median(tinted[:, 2] / np.maximum(tinted[:, 0], 1)) == pytest.approx(0.2, abs=0.05)
        assert np.median(plain[:, 2] / np.maximum(plain[:, 0], 1)) == pytest.approx(1.0, abs=0.05)

    again = process_session(out)  # reads the PNGs at their depth and decodes them again
    assert len(again.cloud) == len(result.cloud)
    np.testing.assert_array_equal(again.cloud.points, result.cloud.points)
    np.testing.assert_array_equal(again.cloud.colors, result.cloud.colors)
