"""Issue 12's concave object of our own: configs/sim-turntable-concave.yaml (the bumpy
blob with a deep, steep-walled pocket, sim.meshgen.dented_blob; the table's angles off by
backlash and a random error per move): the object itself, and ``--plan auto`` covering it
(half size). Its registration, merged cloud and mesh against the truth are measured at
full resolution in test_merge_accuracy (the half-size scan's views are 0.2 mm off the
surface each, too coarse for those targets)."""

from __future__ import annotations

import numpy as np
import pytest

from scanner.config import RigConfig
from sim.meshgen import dented_blob

from .test_registration import Scan

BODY = "dented"
POCKET = np.array([0.0, -0.15, -1.0]) / np.linalg.norm([0.0, -0.15, -1.0])  # dented_blob's default


class ConcaveScan(Scan):
    """Scan (test_registration) of the rig's mesh body ``BODY`` instead of the blob."""

    def __init__(self, cfg: RigConfig, out) -> None:
        super().__init__(cfg, out, BODY)

    def registered(self) -> dict[int, np.ndarray]:
        import json

        m = json.loads((self.root / "session.json").read_text())
        return {r["index"]: np.array(r["scan_from_view"]) for r in m["views"]}


def test_the_dented_blob_has_a_deep_pocket():
    """The object is concave: along the pocket's axis the surface lies 20 mm (half the
    40 mm radius) below where the blob without it would be, and its walls are steep."""
    from sim.meshgen import bumpy_blob

    plain, _ = bumpy_blob(subdivisions=5)
    dented, tris = dented_blob()
    r0, r1 = np.linalg.norm(plain, axis=1), np.linalg.norm(dented, axis=1)
    dirs = plain / r0[:, None]
    centre = np.argmax(dirs @ POCKET)
    assert 0.49 < 1 - r1[centre] / r0[centre] < 0.51
    # the rim: the surface normal turns more than 45 degrees away from the radial direction
    a, b, c = (dented[tris[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    m = (a + b + c) / 3
    tilt = np.degrees(np.arccos(np.einsum("ij,ij->i", n, m / np.linalg.norm(m, axis=1, keepdims=True))))
    assert tilt.max() > 55
    assert np.allclose(dented_blob()[0], dented)  # deterministic


@pytest.mark.slow
def test_plan_auto_covers_the_concave_object(tmp_path):
    """``scanner capture --plan auto``: coverage of the true surface (area within 0.5 mm of
    the mesh) at least 99 % after planning."""
    import json

    import yaml

    from .conftest import half_size_rig_data
    from .test_faults import run_cli

    data = half_size_rig_data("sim-turntable-concave.yaml")
    data["scan"]["planning"] = {"max_rounds": 2}
    rig = tmp_path / "concave-half.yaml"
    rig.write_text(yaml.safe_dump(data, sort_keys=False))
    proc = run_cli("capture", "--rig", rig, "--out", tmp_path / "s", "--quiet", "--no-frames",
                   "--plan", "auto", timeout=1500)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = json.loads((tmp_path / "s" / "session.json").read_text())
    first, last = m["planning"]["rounds"][0]["true_coverage"], m["planning"]["true_coverage_final_mesh"]
    print(f"concave: true coverage after the planned views {100 * first:.2f} %, after planning {100 * last:.2f} %")
    assert first < 0.92 and last >= 0.99
