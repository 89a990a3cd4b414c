"""Sim render speed: one view of the default rig and one turntable view, as a scan takes them.

Run: .venv/bin/python bench/sim_render.py [--save OUT.npz] [--compare REF.npz]
Captures each view through the sim devices (``capture_frames``, as the test fixture
does) and prints the first frame (which casts the view's geometry), the mean of the
other frames (one pattern each: lookup, shading, noise), the view's total and the
ground truth's time. ``--save`` writes the frames and ground truth of both views;
``--compare`` reports, against such a file, whether the frames are bit-identical
(else the largest grey-level difference) and the largest ground-truth difference.
Ends with one JSON line of all figures.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scanner import build_rig, load_rig  # noqa: E402
from scanner.codecs import GrayCodeCodec  # noqa: E402
from scanner.controller import capture_frames  # noqa: E402
from sim.world import SimWorld  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
VIEWS = {"default": ("sim-rig.yaml", 0.0), "turntable": ("sim-turntable.yaml", 45.0)}


def capture_view(config: str, angle_deg: float) -> tuple[dict, dict]:
    """Frames and ground truth of one view, and its timings (s)."""
    cfg = load_rig(ROOT / "configs" / config)
    codec = GrayCodeCodec(cfg.scan.codec)
    t_start = time.perf_counter()
    with build_rig(cfg) as rig:
        world = rig.backend(SimWorld)
        t_built = time.perf_counter()
        if rig.turntable is not None:
            rig.turntable.move_to(np.radians(angle_deg), 60.0)
        render = world.render
        times: list[float] = []

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            out = render(*args, **kwargs)
            times.append(time.perf_counter() - t0)
            return out

        world.render = timed
        seq = codec.generate(rig.projector.size_wh)
        rig.projector.load(seq)
        stack = capture_frames(rig, seq, cfg.scan.timeouts)
        t_frames = time.perf_counter()
        truth = world.ground_truth()
        t_truth = time.perf_counter()
    data = {"frames": stack.frames, **{f"truth_{k}": np.asarray(v) for k, v in vars(truth).items()}}
    timing = {"build_s": t_built - t_start, "first_frame_s": times[0],
              "per_pattern_s": float(np.mean(times[1:])), "frames": len(times),
              "view_s": t_frames - t_built, "truth_s": t_truth - t_frames,
              "frames_sha1": hashlib.sha1(stack.frames.tobytes()).hexdigest()}
    return data, timing


def compare(name: str, data: dict, ref) -> dict:
    """Bit-identity of the frames and the largest differences against a saved view."""
    out: dict = {}
    a, b = data["frames"].astype(np.int16), ref[f"{name}/frames"].astype(np.int16)
    diff = np.abs(a - b)
    out["frames_identical"] = bool((diff == 0).all())
    out["frames_max_dn"] = int(diff.max())
    out["frames_differing_px"] = int((diff > 0).sum())
    for key, value in data.items():
        if key == "frames":
            continue
        r = ref[f"{name}/{key}"]
        if value.dtype.kind == "f":
            same_nan = bool((np.isnan(value) == np.isnan(r)).all())
            d = np.abs(np.nan_to_num(value - r))
            out[key] = {"identical": bool(np.array_equal(value, r, equal_nan=True)),
                        "same_nan": same_nan, "max_abs": float(d.max())}
        else:
            out[key] = {"identical": bool(np.array_equal(value, r)),
                        "differing": int((value != r).sum())}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--save", type=Path)
    ap.add_argument("--compare", type=Path)
    ap.add_argument("--views", nargs="*", default=list(VIEWS))
    args = ap.parse_args()
    machine = {"machine": platform.machine(), "cpus": os.cpu_count(), "python": platform.python_version(),
               "numpy": np.__version__, "opencv": cv2.__version__, "opencv_threads": cv2.getNumThreads(),
               "numba": numba.__version__}
    print("machine: " + ", ".join(f"{k} {v}" for k, v in machine.items()))
    ref = np.load(args.compare) if args.compare else None
    saved, results = {}, {}
    for name in args.views:
        config, angle = VIEWS[name]
        data, timing = capture_view(config, angle)
        print(f"{name} ({config}, {angle:g} deg): build {timing['build_s']:.2f} s | first frame "
              f"{timing['first_frame_s']:.2f} s | per pattern {1e3 * timing['per_pattern_s']:.0f} ms "
              f"({timing['frames']} frames) | view {timing['view_s']:.2f} s | truth {timing['truth_s']:.2f} s "
              f"| sha1 {timing['frames_sha1'][:12]}")
        if ref is not None:
            timing["compare"] = compare(name, data, ref)
            c = timing["compare"]
            print(f"  vs reference: frames identical {c['frames_identical']} (max {c['frames_max_dn']} DN, "
                  f"{c['frames_differing_px']} px differ)")
            for key, value in c.items():
                if isinstance(value, dict) and not value["identical"]:
                    print(f"  {key}: {value}")
        results[name] = timing
        saved.update({f"{name}/{k}": v for k, v in data.items()})
    if args.save:
        np.savez_compressed(args.save, **saved)
    print(json.dumps({"bench": "sim_render", **machine, "results": results}))


if __name__ == "__main__":
    main()
