"""Registration accuracy and time on the sim turntable: per-view pose error against the
sim's truth and the merged cloud's RMS to the true surface.

Run: .venv/bin/python bench/registration.py [--scale 1.0 | --window] [--edges] [--methods pulli posegraph]

Scans ``sim-turntable`` (camera scaled by ``--scale``, or ``--window``: full resolution
cut to the sensor window that sees the scene, as the tests scan; ``--edges``: Gray code
with stripe-edge refinement) with the table's angles off by backlash 0.5 deg and a random
0.1 deg per move, then registers its 8 views: from the true poses perturbed by 2 deg
and 2 mm (each method), from the table's commanded angles, and free-hand (no prior).
Prints the worst view's rotation (deg) and RMS point displacement (mm) relative to the
anchor view and in the best-fit frame, the merged RMS with the registered, the commanded and the true poses, and
the registration's seconds, then the machine; ends with one JSON line. Asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scanner.config import RigConfig  # noqa: E402
from scanner.pipeline import table_from_camera  # noqa: E402
from scanner.registration import register_views  # noqa: E402
from scanner.stage_config import RegistrationConfig  # noqa: E402
from tests import test_registration as helpers  # noqa: E402  (the tests' Scan and error measures)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--window", action="store_true")
    ap.add_argument("--edges", action="store_true")
    ap.add_argument("--methods", nargs="+", default=["pulli", "posegraph"])
    args = ap.parse_args()
    helpers.SCALE = args.scale
    cfg = (helpers.window_rig("sim-turntable.yaml", stages=[]) if args.window
           else helpers.small_rig("sim-turntable.yaml", stages=[]))  # the scan alone; registration below
    data = cfg.model_dump(mode="json")
    data["turntable"]["angle_error"] = {"backlash_deg": 0.5, "random_deg": 0.1, "seed": 3}
    if args.edges:
        data["scan"]["codec"]["edges"] = True
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        scan = helpers.Scan(RigConfig.model_validate(data), Path(tmp) / "s")
    scan_s = time.perf_counter() - t0
    views = list(scan.result.view_clouds)
    true = {v: scan.true_pose(v) for v in views}
    out = {"scale": "window" if args.window else args.scale, "edges": args.edges, "points": int(sum(len(c) for c in scan.result.view_clouds.values())),
           "scan_s": round(scan_s, 1), "merged_rms_true_poses_mm": round(scan.merged_rms(true, 0), 4)}
    commanded = {v: table_from_camera(scan.calibration, np.radians(45 * v)) for v in views}
    out["turntable_prior"] = dict(zip(("deg", "mm"), helpers.report("turntable prior", scan.pose_errors(commanded, 0))))
    out["merged_rms_turntable_prior_mm"] = round(scan.merged_rms(commanded, 0), 4)
    rng = np.random.default_rng(5)
    perturbed = {v: helpers.perturbed(true[v], rng) for v in views}
    runs = [(m, "2deg-2mm", perturbed, True) for m in args.methods]
    runs += [("pulli", "turntable", commanded, True), ("pulli", "free-hand", {v: np.eye(4) for v in views}, False)]
    for method, start, priors, use_prior in runs:
        t1 = time.perf_counter()
        res = register_views(scan.reg_views(priors), RegistrationConfig(method=method), use_prior)
        seconds = time.perf_counter() - t1
        deg, mm = helpers.report(f"{method} from {start}", scan.pose_errors(res.poses, res.report["anchor"]))
        rms = scan.merged_rms(res.poses, res.report["anchor"])
        fit = helpers.report("  (best-fit frame)", scan.pose_errors(res.poses, None))
        print(f"  merged RMS {rms:.4f} mm, loop closure {res.report['loop_closure']}, {seconds:.1f} s")
        out[f"{method}_{start}"] = {"deg": round(deg, 4), "mm": round(mm, 4), "merged_rms_mm": round(rms, 4),
                                    "seconds": round(seconds, 1), "pairs": len(res.report["pairs"]),
                                    "best_fit_deg": round(fit[0], 4), "best_fit_mm": round(fit[1], 4)}
    out["machine"] = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                      "load": os.getloadavg()[0], "python": platform.python_version()}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
