"""Sim render speed: per frame of a cast view, and views as a scan takes them.

Run: .venv/bin/python bench/sim_render.py [--repeat N] [--views default turntable]
    [--save OUT.npz] [--compare REF.npz]
First, per frame of a view whose cast is cached (what every pattern after a view's first
costs): the fused path (the emission from sim.emission_cache, the lit samples' lookup,
sim.sensor.lit_signal) against the full planes' numpy/cv2 path it replaces (the emission
computed afresh, cv2.remap of every sub-sample, sim.sensor.signal, cv2.resize) as the
peer, interleaved, best of ``--repeat`` over a Gray code's patterns, for the turntable rig
and the desk rig (grey) and the colour Gray code rig, at full and half size (2x2
sub-samples); each pair's frames are checked bit-identical.
Then, with ``--views``, captures each view through the sim devices (``capture_frames``,
as the test fixture does) and prints the first frame (which casts the view's geometry),
the mean of the other frames (one pattern each: lookup, shading, noise), the view's total
and the ground truth's time. ``--save`` writes the frames and ground truth of the views;
``--compare`` reports, against such a file, whether the frames are bit-identical (else the
largest grey-level difference) and the largest ground-truth difference.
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

from bench.common import cpu_name  # noqa: E402
from scanner import build_rig, load_rig  # noqa: E402
from scanner.codecs import GrayCodeCodec  # noqa: E402
from scanner.codecs.base import make_codec  # noqa: E402
from scanner.config import RigConfig  # noqa: E402
from scanner.controller import capture_frames  # noqa: E402
from sim.world import SimWorld  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
VIEWS = {"default": ("sim-rig.yaml", 0.0), "turntable": ("sim-turntable.yaml", 45.0)}
# per-frame cases: (label, rig, camera width or None for the full 1280)
FRAME_CASES = [("turntable grey full", "sim-turntable.yaml", None),
               ("turntable grey half", "sim-turntable.yaml", 640),
               ("desk grey full", "sim-rig.yaml", None),
               ("colour full", "sim-rig-colorgray.yaml", None),
               ("colour half", "sim-rig-colorgray.yaml", 640)]


def sized_rig(config: str, width: int | None) -> RigConfig:
    """A shipped rig, its camera scaled to ``width`` pixels (same field of view)."""
    data = load_rig(ROOT / "configs" / config).model_dump(mode="json")
    if width is not None:
        lens = data["cameras"]["camera"]["lens"]
        k = width / lens["size_wh"][0]
        lens.update(size_wh=[width, round(lens["size_wh"][1] * k)], fx=lens["fx"] * k,
                    fy=lens["fy"] * k, cx=lens["cx"] * k, cy=lens["cy"] * k)
    return RigConfig.model_validate(data)


def frame_times(config: str, width: int | None, repeat: int, patterns: int = 8) -> dict:
    """Per-frame ms of a cast view (turntable at 45 degrees where there is one): the
    fused path and the full planes' path, interleaved, best of ``repeat`` per pattern,
    summed over ``patterns`` of the rig's codec; and whether every pair is bit-identical."""
    cfg = sized_rig(config, width)
    world = SimWorld(cfg)
    world.set_turntable_angle(np.radians(45.0))
    eye = world.eye()
    codec = make_codec(cfg.scan.codec.model_dump(mode="json"))
    images = codec.generate(world.projector_lens.size_wh).images
    images = images[np.linspace(0, len(images) - 1, patterns).astype(int)]
    cast = world._view(eye)
    tints = world._tints(eye) if eye.cfg.color else None
    for p in images:  # warm: kernels compiled, emissions cached (as every view after a scan's first)
        world.emission(p)
    world._expose(cast, world.emission(images[0]), np.random.default_rng(0), tints, eye)
    wall = {"old": 0.0, "new": 0.0}
    cpu = {"old": 0.0, "new": 0.0}
    identical = True
    for p in images:
        best_wall = {"old": np.inf, "new": np.inf}
        best_cpu = {"old": np.inf, "new": np.inf}
        for _ in range(repeat):
            frames = {}
            for path in ("old", "new"):
                t0, c0 = time.perf_counter(), time.process_time()
                emission = world._emission_of(p) if path == "old" else world.emission(p)
                frames[path] = world._expose(cast, emission, np.random.default_rng(1), tints, eye,
                                             fused=path == "new")
                best_wall[path] = min(best_wall[path], time.perf_counter() - t0)
                best_cpu[path] = min(best_cpu[path], time.process_time() - c0)
            identical &= bool(np.array_equal(frames["old"], frames["new"]))
        for path in wall:
            wall[path] += 1e3 * best_wall[path] / len(images)
            cpu[path] += 1e3 * best_cpu[path] / len(images)
    w, h = eye.lens.size_wh
    shape = (h, w, 3) if eye.cfg.color else (h, w)
    draws = []  # the floor: the frame's noise draws alone (the same stream must be drawn)
    for _ in range(repeat):
        c0 = time.process_time()
        np.random.default_rng(1).standard_normal(shape, dtype=np.float32)
        draws.append(time.process_time() - c0)
    return {"size": [w, h], "supersampling": eye.cfg.supersampling, "lit_fraction": float(cast.lit.mean()),
            "draws_cpu_ms": 1e3 * min(draws),
            "old_ms": wall["old"], "new_ms": wall["new"], "speedup": wall["old"] / wall["new"],
            "old_cpu_ms": cpu["old"], "new_cpu_ms": cpu["new"], "cpu_ratio": cpu["old"] / cpu["new"],
            "identical": identical}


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
    ap.add_argument("--views", nargs="*", default=[], choices=list(VIEWS))
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    if (args.save or args.compare) and not args.views:
        args.views = list(VIEWS)
    machine = {"machine": platform.machine(), "cpu": cpu_name(), "cpus": os.cpu_count(),
               "python": platform.python_version(),
               "numpy": np.__version__, "opencv": cv2.__version__, "opencv_threads": cv2.getNumThreads(),
               "numba": numba.__version__}
    print("machine: " + ", ".join(f"{k} {v}" for k, v in machine.items()))
    ref = np.load(args.compare) if args.compare else None
    saved, results = {}, {}
    per_frame = {}
    for label, config, width in FRAME_CASES:
        r = frame_times(config, width, args.repeat)
        per_frame[label] = r
        print(f"{label} ({r['size'][0]}x{r['size'][1]}, {r['supersampling']}x{r['supersampling']} sub-samples, "
              f"{100 * r['lit_fraction']:.0f} % lit): per frame {r['new_ms']:.1f} ms fused | "
              f"{r['old_ms']:.1f} ms full planes (peer) | {r['speedup']:.2f}x; CPU (all threads) "
              f"{r['new_cpu_ms']:.1f} | {r['old_cpu_ms']:.1f} ms, {r['cpu_ratio']:.2f}x (floor: the noise draws "
              f"{r['draws_cpu_ms']:.1f} ms) | identical {r['identical']}")
    results["per_frame"] = per_frame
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
