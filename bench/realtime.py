"""Real-time decoding speed of the 4-frame stripe boundary code (issue 11): frames per
second of ``StripeBoundaryCodec.realtime``, which decodes each new frame with the three
before it (the patterns shown over and over), at 1280x1024 (and any other size given),
alone and with ray-plane triangulation of each frame's boundaries, beside the floor
measured in the same run: one read pass over one frame.

Run: .venv/bin/python bench/realtime.py [--pushes N] [--size WxH ...]
Prints per resolution: the machine, frames per second (median and best push), points
per frame, the floor, one frame's edge pass alone (the part each frame needs once; the
rest tracks and identifies the window's boundaries) and each push over the floor; ends
with one JSON line of all figures.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import cpu_name  # noqa: E402
from bench.decode import render_stack, rig_at  # noqa: E402
from scanner.codecs.base import make_codec  # noqa: E402
from scanner.triangulation import Triangulator  # noqa: E402

TARGET_FPS = 30.0  # issue 11: at least 30 decoded frames per second at 1280x1024


def timed_pushes(decoder, frames: np.ndarray, pushes: int, triangulator=None) -> tuple[list[float], int]:
    """Seconds per push over ``pushes`` frames cycling through the patterns (after one
    cycle to fill the window), and the points of the last one."""
    n = len(frames)
    for i in range(n):  # fill the window
        decoder.push(i, frames[i])
    times, points = [], 0
    for k in range(pushes):
        i = k % n
        t0 = time.perf_counter()
        corr = decoder.push(i, frames[i])
        if triangulator is not None:
            points = len(triangulator(corr))
        else:
            points = int(np.count_nonzero(corr.valid))
        times.append(time.perf_counter() - t0)
    return times, points


def measure(width: int, height: int, pushes: int) -> dict:
    codec = make_codec({"kind": "stripe-boundary"})
    rig = rig_at(width, height)
    stack, world = render_stack(rig, codec)
    proj = tuple(rig.projector.lens.size_wh)
    frames = stack.frames
    tri = Triangulator(world.true_calibration(), "ray-plane", 1.5)
    flat = frames[0].reshape(-1)
    floor = min(_time(lambda: flat.max()) for _ in range(60))
    warm = codec.realtime(proj, stack.shape)
    warm.push(0, frames[0])  # compile outside the timing
    edges = min(_time(lambda: warm.edges.detect(0, frames[0], codec.config)) for _ in range(30))
    t_dec, boundaries = timed_pushes(codec.realtime(proj, stack.shape), frames, pushes)
    t_tri, points = timed_pushes(codec.realtime(proj, stack.shape), frames, pushes, tri)
    floor_after = min(_time(lambda: flat.max()) for _ in range(60))
    med, med_tri = float(np.median(t_dec)), float(np.median(t_tri))
    return {"resolution": f"{width}x{height}", "pushes": pushes, "boundary_pixels": boundaries,
            "points": points, "floor_s": floor, "floor_after_s": floor_after,
            "edges_best_s": edges,
            "decode_median_s": med, "decode_best_s": min(t_dec), "fps": 1 / med,
            "fps_best": 1 / min(t_dec), "decode_floor_ratio": med / floor,
            "with_points_median_s": med_tri, "fps_with_points": 1 / med_tri,
            "with_points_floor_ratio": med_tri / floor}


def _time(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pushes", type=int, default=120)
    ap.add_argument("--size", action="append", default=None, help="WxH (default 1280x1024)")
    args = ap.parse_args()
    sizes = [tuple(int(v) for v in s.split("x")) for s in (args.size or ["1280x1024"])]
    machine = {"cpu": cpu_name(), "cores": numba.config.NUMBA_NUM_THREADS,
               "python": platform.python_version()}
    print(f"machine: {machine['cpu']}, {machine['cores']} numba threads")
    results = []
    for w, h in sizes:
        r = measure(w, h, args.pushes)
        results.append(r)
        print(f"{r['resolution']}: {r['fps']:.1f} frames/s decoded (median {r['decode_median_s'] * 1e3:.1f} ms, "
              f"best {r['decode_best_s'] * 1e3:.1f} ms; {r['boundary_pixels']} boundary pixels), "
              f"{r['fps_with_points']:.1f} frames/s with ray-plane points ({r['points']}); floor "
              f"{r['floor_s'] * 1e3:.2f} ms (after: {r['floor_after_s'] * 1e3:.2f}), one frame's edges "
              f"alone {r['edges_best_s'] * 1e3:.1f} ms (best), decode "
              f"{r['decode_floor_ratio']:.1f}x the floor; target {TARGET_FPS:.0f} frames/s: "
              f"{'met' if r['fps'] >= TARGET_FPS else 'NOT met'}")
    print(json.dumps({"machine": machine, "results": results}))


if __name__ == "__main__":
    main()
