"""The whole post-capture pipeline for the 8-view sim turntable session: how long each
step takes against the issue's target of 30 s for 8 views on this 2-core machine.

Run: .venv/bin/python bench/postprocess.py [--session DIR] [--repeats 1] [--omp-threads N]

Without --session, the shipped ``sim-turntable`` rig (1280x1024 camera, 8 views) is
scanned once into a temporary folder first (not timed; about 1-2 minutes). Then the
post-capture steps run on a copy of the session, each timed:

    register   the registration stage on the saved session (scanner register: pairwise
               ICP from the turntable prior, Pulli's global step; the plan's registration
               section), which writes each view's scan_from_view and scan.ply again
    read       scan.ply
    merge      crop, normals toward each view's camera, confidence-weighted voxel
               averaging, outlier removal (as the scan plan's mesh section sets)
    surface    screened Poisson (or ball pivoting) and its trims
    export     the plan's formats (sim-turntable: PLY, OBJ + MTL + texture, STL)
    preview    the 2x2 off-screen render

Prints each step's seconds (and the registration's and the mesh stage's parts: the
candidate and registered pairs, the first and final ICP passes, Poisson and its trims),
the total and its ratio to the 30 s target, the CPU seconds of the process, the mesh's
accuracy against the sim's true surface (mean / p99 / max, both ways), the machine and
its load; ends with one JSON line. ``--omp-threads N`` sets OMP_NUM_THREADS for Open3D's
OpenMP parts (normals, Poisson) before anything loads it: on an oversubscribed machine
fewer threads can be faster. A benchmark: it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import cpu_name  # noqa: E402

TARGET_S = 30.0


REPORTS: dict[str, dict] = {}


def register(session: Path) -> None:
    """The registration stage on a saved session (as ``scanner register`` runs it)."""
    from scanner.register_session import register_session

    REPORTS["register"] = register_session(session).report


# The steps before the mesh stage, each (name, callable(session_dir) -> None): the
# registration refines each view's scan_from_view in session.json, which the mesh stage reads.
STEPS: list[tuple[str, object]] = [("register", register)]


def capture(out: Path) -> Path:
    """The shipped 8-view turntable rig scanned into ``out`` (frames not kept)."""
    from scanner import ScanController, build_rig, load_rig
    from scanner.resources import find_config

    config = load_rig(find_config("sim-turntable"))
    plan = config.scan.model_copy(update={"stages": []})  # register and mesh are timed below
    with build_rig(config) as rig:
        ScanController(rig, plan=plan, out_dir=out, save_frames=False).run()
    return out


def accuracy(session: Path) -> dict:
    """The written mesh against the sim's true surface (the scan frame at angle 0)."""
    import numpy as np
    import open3d as o3d

    from scanner.calibration.model import Calibration
    from scanner.config import RigConfig
    from scanner.pipeline import table_from_camera
    from scanner.types import TriangleMesh
    from sim.surface_truth import SurfaceTruth
    from sim.world import SimWorld

    m = json.loads((session / "session.json").read_text())
    truth = SurfaceTruth(SimWorld(RigConfig.model_validate(m["rig"])),
                         table_from_camera(Calibration.model_validate(m["calibration"]), 0.0))
    o3 = o3d.io.read_triangle_mesh(str(session / "mesh.ply"))
    mesh = TriangleMesh(np.asarray(o3.vertices, np.float32), np.asarray(o3.triangles, np.int32))
    scan = np.asarray(o3d.io.read_point_cloud(str(session / "scan.ply")).points)
    found = {"mesh_to_truth": truth.mesh_to_truth(mesh),
             "truth_seen_to_mesh": truth.truth_to_mesh(mesh, "blob", near=scan, within_mm=0.5),
             "truth_all_to_mesh": truth.truth_to_mesh(mesh, "blob")}
    return {k: vars(v) for k, v in found.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--session", type=Path, help="an 8-view session to mesh (default: scan one)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--omp-threads", type=int, help="OMP_NUM_THREADS for Open3D (default: as set, else every core)")
    args = ap.parse_args()
    if args.omp_threads is not None:  # before Open3D loads (the scanner imports below)
        os.environ["OMP_NUM_THREADS"] = str(args.omp_threads)
    from scanner.mesh_session import mesh_session

    tmp = Path(tempfile.mkdtemp(prefix="bench-postprocess-"))
    try:
        source = args.session
        if source is None:
            t0 = time.perf_counter()
            source = capture(tmp / "captured")
            print(f"captured the 8-view sim turntable session in {time.perf_counter() - t0:.0f} s (not timed)")
        runs = []
        for r in range(args.repeats):
            work = tmp / f"run-{r}"
            shutil.copytree(source, work, ignore=shutil.ignore_patterns("mesh*", "preview*", "frames.npy"))
            times: dict[str, float] = {}
            cpu0 = time.process_time()
            for name, step in STEPS:
                t0 = time.perf_counter()
                step(work)
                times[name] = time.perf_counter() - t0
            t0 = time.perf_counter()
            result = mesh_session(work)
            wall = time.perf_counter() - t0
            times.update({k[:-2]: v for k, v in result.record["timings"].items()})
            times["mesh stage (wall)"] = wall
            total = wall + sum(times[name] for name, _ in STEPS)
            runs.append({"times": times, "total_s": total, "record": result.record,
                         "cpu_s": time.process_time() - cpu0, "register": REPORTS.get("register")})
        best = min(runs, key=lambda r: r["total_s"])
        rec = best["record"]
        print(f"session: {sum(1 for _ in source.glob('view-*'))} views, "
              f"{rec['merge']['input_points']:,} points -> {rec['merge']['points']:,} merged -> "
              f"{rec['surface']['vertices']:,} vertices, {rec['surface']['triangles']:,} triangles "
              f"({rec['surface']['boundary_edges']} boundary edges, closed: {rec['surface']['closed']})")
        for name, seconds in best["times"].items():
            print(f"  {name:<18} {seconds:6.2f} s")
        reg = best["register"]
        if reg is not None:
            t = reg["timings"]
            print(f"  register parts: {len(reg['candidates'])} candidate pairs, "
                  f"{len(reg['pairs_first_round'])} registered, {len(reg['pairs'])} kept; outside the ICP passes "
                  f"(normals, downsampling, coarse, global step, scan.ply) {reg['seconds'] - t['pairs_s'] - t['final_pass_s']:.2f} s, first pass "
                  f"{t['pairs_s']:.2f} s, final pass {t['final_pass_s']:.2f} s, frame {reg['frame']}")
        m, sf = rec["merge"]["timings"], rec["surface"]["timings"]
        print("  mesh parts: " + ", ".join(f"{k[:-2]} {v:.2f} s" for k, v in {**m, **sf}.items()))
        print(f"  CPU time of the process {best['cpu_s']:.1f} s (all threads)")
        print(f"total {best['total_s']:.2f} s = {best['total_s'] / TARGET_S:.2f} x the {TARGET_S:.0f} s "
              f"target (best of {len(runs)})")
        from scanner.errors import ScannerError

        try:
            acc = accuracy(tmp / f"run-{runs.index(best)}")
        except ScannerError as exc:  # e.g. a session whose rig names a scene mesh since moved
            acc = None
            print(f"  accuracy: not measured, the sim's truth cannot be loaded ({exc})")
        for name, d in (acc or {}).items():
            print(f"  {name:<20} mean {d['mean']:.3f}  p99 {d['p99']:.3f}  max {d['max']:.3f} mm")
        load = os.getloadavg()
        print(f"machine: {cpu_name()}, {os.cpu_count()} CPUs, {platform.python_implementation()} "
              f"{platform.python_version()}, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
        print(json.dumps({"times_s": best["times"], "total_s": best["total_s"], "cpu_s": best["cpu_s"],
                          "omp_threads": os.environ.get("OMP_NUM_THREADS"),
                          "register_timings": reg["timings"] if reg else None,
                          "ratio_to_target": best["total_s"] / TARGET_S, "accuracy_mm": acc,
                          "mesh": rec["surface"], "merge": rec["merge"], "cpu": cpu_name(),
                          "cpus": os.cpu_count(), "load": load}))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
