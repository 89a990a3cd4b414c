"""Decode + triangulation speed and memory for one view of every built-in codec (Gray
code plain and with stripe edges, line sweep, phase shift with Gray code and with
multi-frequency unwrapping, and any other registered), with the floor
of that codec's own stack.

Run: .venv/bin/python bench/decode.py [--quick] [--codec KIND]
(--quick: 1280x1024 only, 5 repeats; --codec: only that codec's variants)
Prints per codec and resolution: seconds for decode, triangulation and both, megapixels per
second, the floor (one read pass over the whole frame stack, measured in this run),
the ratio to the floor (``floor_ratio``) and peak extra memory as a multiple of the raw
frame stack; then the same for phase shifting (51 frames: 16 steps of 8 pixels and a
complementary Gray code per axis; and the multi-frequency variant, 50 frames); ends with
one JSON line of all figures.
"""

from __future__ import annotations

import itertools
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
from scanner.codecs.base import Codec, make_codec  # noqa: E402
from scanner.config import parse_rig  # noqa: E402
from scanner import warmup  # noqa: E402
from scanner.triangulation import Triangulator  # noqa: E402
from scanner.types import CaptureStack  # noqa: E402
from sim.world import SimWorld  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REPEATS = 15  # best of: the shared machine is noisy


def rig_at(width: int, height: int, color: bool = False):
    """The default sim rig with its camera at another resolution (same field of view);
    ``color``: a colour camera (for a code in colours)."""
    import yaml

    data = yaml.safe_load((ROOT / "configs" / "sim-rig.yaml").read_text())
    data["camera"]["color"] = color
    lens = data["camera"]["lens"]
    scale = width / lens["size_wh"][0]
    lens.update(size_wh=[width, height], fx=lens["fx"] * scale, fy=lens["fy"] * scale,
                cx=(width - 1) / 2 + 4.7, cy=(height - 1) / 2 - 2.8)
    data["camera"]["supersampling"] = 1  # frames for timing the decoder; AA is irrelevant
    return parse_rig(data, ROOT / "configs" / "sim-rig.yaml")


def render_stack(rig, codec: Codec) -> CaptureStack:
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


def codec_variants() -> list[tuple[dict, str]]:
    """(codec parameters, triangulation) of every built-in codec, plus Gray code's edges."""
    out = []
    for params in warmup.codec_variants():
        try:
            make_codec(params).config.check_triangulation("ray-ray")
            out.append((params, "ray-ray"))
        except ValueError:
            out.append((params, "ray-plane"))  # a code of columns only
    return out


def measure(width: int, height: int, params: dict, method: str) -> dict:
    codec = make_codec(params)
    rig = rig_at(width, height, codec.config.needs_color())
    stack, world = render_stack(rig, codec)
    proj = tuple(rig.projector.lens.size_wh)
    tri = Triangulator(world.true_calibration(), method, 1.5)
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
        "codec": params, "method": method,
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


def main() -> None:
    machine = {
        "machine": platform.machine(), "processor": platform.processor() or "unknown",
        "cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
        "opencv": cv2.__version__, "opencv_threads": cv2.getNumThreads(),
        "numba": numba.__version__, "kernel_threads": kernels.thread_count(),
    }
    print("machine: " + ", ".join(f"{k} {v}" for k, v in machine.items()))
    global REPEATS
    quick = "--quick" in sys.argv[1:]
    if quick:
        REPEATS = 5
    sizes = ((1280, 1024),) if quick else ((1280, 1024), (1920, 1200))
    only = sys.argv[sys.argv.index("--codec") + 1] if "--codec" in sys.argv[1:-1] else None
    variants = [v for v in codec_variants() if only is None or v[0]["kind"] == only]
    results = []
    for (params, method), (w, h) in itertools.product(variants, sizes):
        r = measure(w, h, params, method)
        results.append(r)
        name = ",".join(f"{k}={v}" for k, v in params.items() if k != "kind")
        print(f"{params['kind']}{' (' + name + ')' if name else ''} {method} "
              f"{r['resolution']}: {r['frames']} frames, {r['points']:,} points | floor (one read of "
              f"the stack) {1e3 * r['floor_s']:.1f} ms | decode {1e3 * r['decode_s']:.1f} ms | "
              f"triangulate {1e3 * r['triangulate_s']:.1f} ms | both {1e3 * r['decode_triangulate_s']:.1f} ms "
              f"= {r['megapixels_per_s']:.0f} MP/s, floor_ratio {r['floor_ratio']:.1f} | peak extra memory "
              f"{r['peak_extra_mb']:.0f} MB = {r['peak_mem_ratio']:.2f}x the {r['stack_mb']:.0f} MB stack")
    print(json.dumps({"bench": "decode", **machine, "results": results}))


if __name__ == "__main__":
    main()
