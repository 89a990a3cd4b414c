"""Decode + triangulation speed and memory for one view (44 frames), with the floor;
and the phase-shifting codec's decode + unwrap against the floor of its own stack.

Run: .venv/bin/python bench/decode.py
Prints per resolution: seconds for decode, triangulation and both, megapixels per
second, the floor (one read pass over the whole frame stack, measured in this run),
the ratio to the floor (``floor_ratio``) and peak extra memory as a multiple of the raw
frame stack; then the same for phase shifting (51 frames: 16 steps of 8 pixels and a
complementary Gray code per axis; and the multi-frequency variant, 50 frames); ends with
one JSON line of all figures.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
import tracemalloc
from pathlib import Path

import cv2
import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scanner import kernels  # noqa: E402
from scanner.codecs import GrayCodeCodec  # noqa: E402
from scanner.codecs.phaseshift import PhaseShiftCodec  # noqa: E402
from scanner.config import parse_rig  # noqa: E402
from scanner.triangulation import Triangulator  # noqa: E402
from scanner.types import CaptureStack  # noqa: E402
from sim.world import SimWorld  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REPEATS = 15  # best of: the shared machine is noisy


def rig_at(width: int, height: int):
    """The default sim rig with its camera at another resolution (same field of view)."""
    import yaml

    data = yaml.safe_load((ROOT / "configs" / "sim-rig.yaml").read_text())
    lens = data["camera"]["lens"]
    scale = width / lens["size_wh"][0]
    lens.update(size_wh=[width, height], fx=lens["fx"] * scale, fy=lens["fy"] * scale,
                cx=(width - 1) / 2 + 4.7, cy=(height - 1) / 2 - 2.8)
    data["camera"]["supersampling"] = 1  # frames for timing the decoder; AA is irrelevant
    return parse_rig(data, ROOT / "configs" / "sim-rig.yaml")


def render_stack(rig, codec) -> CaptureStack:
    world = SimWorld(rig)
    seq = codec.generate(tuple(rig.projector.lens.size_wh))
    rng = np.random.default_rng(0)
    frames = []
    for img in seq.images:
        world.set_pattern(img)
        frames.append(world.render(rng))
    return CaptureStack(np.stack(frames), seq.names), world


def best(fn, repeats=REPEATS) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def measure(width: int, height: int) -> dict:
    rig = rig_at(width, height)
    codec = GrayCodeCodec()
    stack, world = render_stack(rig, codec)
    proj = tuple(rig.projector.lens.size_wh)
    tri = Triangulator(world.true_calibration(), "ray-ray", 1.5)
    flat = stack.frames.reshape(-1)
    t_floor = best(lambda: flat.max(), repeats=40)  # cheap and noisy: take many
    t_decode = best(lambda: codec.decode(stack, proj))
    corr = codec.decode(stack, proj)
    t_tri = best(lambda: tri(corr))
    t_both = best(lambda: tri(codec.decode(stack, proj)))
    tracemalloc.start()
    cloud = tri(codec.decode(stack, proj))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    mp = width * height / 1e6
    return {
        "resolution": f"{width}x{height}",
        "frames": len(stack.pattern_names),
        "points": len(cloud),
        "floor_s": t_floor,
        "decode_s": t_decode,
        "triangulate_s": t_tri,
        "decode_triangulate_s": t_both,
        "megapixels_per_s": mp / t_both,
        "floor_ratio": t_both / t_floor,
        "stack_mb": stack.frames.nbytes / 1e6,
        "peak_extra_mb": peak / 1e6,
        "peak_mem_ratio": peak / stack.frames.nbytes,
    }


def measure_phase(width: int, height: int, codec: PhaseShiftCodec, repeats: int = 5) -> dict:
    """Decode + unwrap time of one phase-shift view against one read of its own stack."""
    rig = rig_at(width, height)
    stack, _ = render_stack(rig, codec)
    proj = tuple(rig.projector.lens.size_wh)
    flat = stack.frames.reshape(-1)
    t_floor = best(lambda: flat.max(), repeats=40)
    t_decode = best(lambda: codec.decode(stack, proj), repeats)
    corr = codec.decode(stack, proj)
    return {"resolution": f"{width}x{height}", "unwrap": codec.config.unwrap,
            "frames": len(stack.pattern_names), "coverage": corr.coverage, "floor_s": t_floor,
            "decode_s": t_decode, "megapixels_per_s": width * height / 1e6 / t_decode,
            "floor_ratio": t_decode / t_floor}


def main() -> None:
    machine = {
        "machine": platform.machine(), "processor": platform.processor() or "unknown",
        "cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
        "opencv": cv2.__version__, "opencv_threads": cv2.getNumThreads(),
        "numba": numba.__version__, "kernel_threads": kernels.thread_count(),
    }
    print("machine: " + ", ".join(f"{k} {v}" for k, v in machine.items()))
    results = []
    for w, h in ((1280, 1024), (1920, 1200)):
        r = measure(w, h)
        results.append(r)
        print(f"{r['resolution']}: {r['frames']} frames, {r['points']:,} points | floor (one read of "
              f"the stack) {1e3 * r['floor_s']:.1f} ms | decode {1e3 * r['decode_s']:.1f} ms | "
              f"triangulate {1e3 * r['triangulate_s']:.1f} ms | both {1e3 * r['decode_triangulate_s']:.1f} ms "
              f"= {r['megapixels_per_s']:.0f} MP/s, floor_ratio {r['floor_ratio']:.1f} | peak extra memory "
              f"{r['peak_extra_mb']:.0f} MB = {r['peak_mem_ratio']:.2f}x the {r['stack_mb']:.0f} MB stack")
    phase = []
    for codec in (PhaseShiftCodec(), PhaseShiftCodec(unwrap="multifrequency", steps=8)):
        for w, h in ((1280, 1024), (1920, 1200)):
            r = measure_phase(w, h, codec)
            phase.append(r)
            print(f"phase {r['unwrap']} {r['resolution']}: {r['frames']} frames | floor {1e3 * r['floor_s']:.1f} ms "
                  f"| decode + unwrap {1e3 * r['decode_s']:.1f} ms = {r['megapixels_per_s']:.0f} MP/s, "
                  f"floor_ratio {r['floor_ratio']:.1f}")
    print(json.dumps({"bench": "decode", **machine, "results": results, "phase": phase}))


if __name__ == "__main__":
    main()
