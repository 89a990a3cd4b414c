"""The albedo step (scan plan ``colour: albedo``, scanner.appearance) on one view of the
shipped sim rig: its seconds per view against the view's own decode and triangulation
(the peer, measured in the same run), split into the normals' fit and the rest, and its
accuracy against the sim's true albedo on the lit pixels.

Run: .venv/bin/python bench/albedo.py [--size 1280x1024] [--repeats 3]

The view is captured once (not timed). Prints the figures, the machine and its load,
and one JSON line. A benchmark: it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from bench.common import cpu_name  # noqa: E402
from scanner.appearance.surface_normals import point_grid, window_normals  # noqa: E402
from scanner.appearance.view_albedo import AlbedoStep, albedo_settings  # noqa: E402
from scanner.appearance_config import AlbedoConfig  # noqa: E402
from scanner.codecs.base import make_codec  # noqa: E402
from scanner.config import parse_rig  # noqa: E402
from scanner.controller import capture_frames  # noqa: E402
from scanner.pipeline import ScanPipeline  # noqa: E402
from scanner.rig import build_rig  # noqa: E402
from scanner.sync import capture_sequence  # noqa: E402
from sim.world import SimWorld  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def rig(size_wh: tuple[int, int]):
    data = yaml.safe_load((CONFIGS / "sim-rig.yaml").read_text())
    lens = data["camera"]["lens"]
    s = size_wh[0] / lens["size_wh"][0]
    lens.update(size_wh=list(size_wh), fx=lens["fx"] * s, fy=lens["fy"] * s, cx=lens["cx"] * s,
                cy=lens["cy"] * s)
    return parse_rig(data, CONFIGS / "sim-rig.yaml")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="1280x1024")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    size = tuple(int(v) for v in args.size.split("x"))
    cfg = rig(size)
    codec = make_codec(cfg.scan.codec)
    with build_rig(cfg) as r:
        proj = tuple(r.projector.size_wh)
        seq = codec.generate(proj)
        r.projector.load(capture_sequence(seq))
        stack = capture_frames(r, seq, cfg.scan.timeouts)
        world = r.backend(SimWorld)
        truth = world.ground_truth()
        cal = r.calibration()
    settings = albedo_settings(AlbedoConfig(), cfg.model_dump(mode="json"), cal, codec.params())
    step = AlbedoStep(cal, settings)
    plain = ScanPipeline.for_scan(cal, cfg.scan.triangulation)
    with_albedo = ScanPipeline.for_scan(cal, cfg.scan.triangulation, albedo=step)
    with_albedo.decode_view(0, 0.0, codec, stack, proj)  # compiles, makes the pattern levels
    peer, albedo_s, normals_s = [], [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        view = plain.decode_view(0, 0.0, codec, stack, proj)
        peer.append(time.perf_counter() - t0)
        result = with_albedo.decode_view(0, 0.0, codec, stack, proj)
        albedo_s.append(result.timings["albedo_s"])
        t0 = time.perf_counter()
        window_normals(point_grid(view.cloud.points.astype(np.float64), view.cloud.pixels,
                                  view.camera_shape), (cal.camera.fx + cal.camera.fy) / 2,
                       settings.config.normal_radius_mm)
        normals_s.append(time.perf_counter() - t0)
    est = result.albedo.image[:, :, 0]
    true = np.full(est.shape, np.nan)
    for i, body in enumerate(world.bodies):
        sel = truth.object_id == i
        true[sel] = body.albedo_at(truth.points[sel])
    lit = truth.lit & truth.pure & (truth.lit_fraction == 1.0)
    have = lit & np.isfinite(est)
    rel = est[have] / true[have] - 1
    out = {
        "size": list(size), "points": len(view.cloud),
        "decode_triangulate_s": float(np.median(peer)), "albedo_s": float(np.median(albedo_s)),
        "normals_s": float(np.median(normals_s)),
        "albedo_over_decode": float(np.median(albedo_s) / np.median(peer)),
        "lit_pixels": int(lit.sum()), "coverage": float(have.sum() / lit.sum()),
        "albedo_rms": float(np.sqrt(np.mean(rel**2))), "albedo_mean": float(np.mean(rel)),
        "machine": {"cpu": cpu_name(), "cores": os.cpu_count(), "load": os.getloadavg(),
                    "python": platform.python_version()},
    }
    print(f"{size[0]}x{size[1]}: {out['points']} points; decode + triangulate "
          f"{out['decode_triangulate_s']:.2f} s (peer), albedo {out['albedo_s']:.2f} s "
          f"({out['albedo_over_decode']:.1f}x; normals alone {out['normals_s']:.2f} s)")
    print(f"albedo on {out['lit_pixels']} lit pixels: {100 * out['coverage']:.1f} % measured, "
          f"RMS {100 * out['albedo_rms']:.2f} % of the truth (mean {100 * out['albedo_mean']:+.2f} %)")
    print(f"machine: {out['machine']['cpu']}, {out['machine']['cores']} cores, load "
          f"{', '.join(f'{x:.1f}' for x in out['machine']['load'])}")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
