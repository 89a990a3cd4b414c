"""Decode + triangulation speed and memory for one view of every built-in codec (Gray
code plain and with stripe edges, line sweep, phase shift with Gray code and with
multi-frequency unwrapping, and any other registered), with the floor
of that codec's own stack.

Run: .venv/bin/python bench/decode.py [--quick] [--codec KIND]
(--quick: 1280x1024 only, best of 5 but for the one pass's 15; --codec: only that
codec's variants)
Prints per codec and resolution: seconds for decode, triangulation and both, megapixels per
second, the floor (one read pass over the whole frame stack, measured in this run: the
least of its timings before the codec's and between the one pass's rounds),
decoding alone over the floor (``decode_ratio``; issue 10 asks at most 3 for phase
shifting), decoding and triangulation over the floor (``floor_ratio``) and peak extra
memory as a multiple of the raw frame stack; for a codec with a one-pass decode and
triangulation (plain Gray code: ``Codec.decode_points``, what ``ScanPipeline.decode_view``
runs), that pass too, both methods, beside the two steps: into fresh outputs as a scan's
views get them (``fused_s``, ``fused_floor_ratio``), into outputs mapped ahead as
``decode_view`` prepares them for each next view (``fused_prepared_s``,
``fused_prepared_floor_ratio``), and the cost of mapping them (``prepare_s``, off the
pass's path); then the same for phase shifting (51 frames: 16 steps of 8 pixels and a
complementary Gray code per axis; and the multi-frequency variant, 50 frames). Then the
ray tables' cost: building them cold for the default calibration, and a view's
decode_view in a fresh process (first view: tables from the disk cache or built, kernels
loaded from numba's cache) against the next one. Ends with one JSON line of all figures.
"""

from __future__ import annotations

import itertools
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import cv2
import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scanner import kernels, point_buffers  # noqa: E402
from scanner.codecs.base import Codec, make_codec  # noqa: E402
from scanner.config import parse_rig  # noqa: E402
from scanner import warmup  # noqa: E402
from scanner import triangulation  # noqa: E402
from scanner.triangulation import RayTables, Triangulator  # noqa: E402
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


def best(fn, repeats: int | None = None) -> float:
    times = []
    for _ in range(repeats or REPEATS):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


FUSED_REPEATS = 15  # the one pass, --quick too: the figure, and the floor is best of 40


def fused_times(codec: Codec, stack: CaptureStack, proj: tuple[int, int], tri: Triangulator,
                repeats: int = FUSED_REPEATS) -> tuple[float, float, float, float]:
    """The one pass (``codec.decode_points``), best of ``repeats``, interleaved: into
    fresh outputs as a scan's views get them (every cloud held, so that no freed memory
    is handed out again: the pages are new, the kernel zeroes them inside the pass);
    into outputs mapped ahead (``point_buffers.POOL``, what ``ScanPipeline.decode_view``
    prepares for each next view: its steady state); the preparing of one set (off the
    pass's path in a scan, while the next view's frames come in); and the floor again,
    once a round (a shared machine's speed drifts: the ratios take the least floor of
    all, so they are never flattered by a slow moment of the floor's)."""
    size = stack.shape[0] * stack.shape[1]
    flat = stack.frames.reshape(-1)
    held, fresh, prepared, prepare, floor = [], [], [], [], []
    point_buffers.POOL.release()
    for _ in range(repeats):
        t0 = time.perf_counter()
        flat.max()
        floor.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        held.append(codec.decode_points(stack, proj, tri))
        fresh.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        point_buffers.POOL.prepare(size)
        point_buffers.POOL.wait()
        prepare.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        held.append(codec.decode_points(stack, proj, tri))
        prepared.append(time.perf_counter() - t0)
    point_buffers.POOL.release()
    return min(fresh), min(prepared), min(prepare), min(floor)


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
    rig = rig_at(width, height, codec.config.colour_only)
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
    fused = {}
    for fmethod in ("ray-ray", "ray-plane"):
        try:
            codec.config.check_triangulation(fmethod)
        except ValueError:
            continue
        ftri = Triangulator(world.true_calibration(), fmethod, 1.5)
        if codec.decode_points(stack, proj, ftri) is None:
            break  # no one-pass decode for this codec
        t_fused, t_prepared, t_prepare, t_floor_round = fused_times(codec, stack, proj, ftri)
        t_floor = min(t_floor, t_floor_round)
        t_two = t_both if fmethod == method else best(lambda: ftri(codec.decode(stack, proj)))
        tracemalloc.start()
        done = codec.decode_points(stack, proj, ftri)
        _, fpeak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        fused[fmethod] = {"fused_s": t_fused, "two_step_s": t_two, "points": len(done.cloud),
                          "fused_prepared_s": t_prepared, "prepare_s": t_prepare,
                          "fused_peak_extra_mb": fpeak / 1e6}
    for f in fused.values():  # against the least floor of the whole run, as floor_s says
        f.update(fused_floor_ratio=f["fused_s"] / t_floor,
                 fused_prepared_floor_ratio=f["fused_prepared_s"] / t_floor,
                 two_step_floor_ratio=f["two_step_s"] / t_floor)
    t_floor_after = best(lambda: flat.max(), repeats=40)  # the floor again: how noisy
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
        "decode_ratio": t_decode / t_floor,
        "floor_ratio": t_both / t_floor,
        "stack_mb": stack.frames.nbytes / 1e6,
        "peak_extra_mb": peak / 1e6,
        "peak_mem_ratio": peak / stack.frames.nbytes,
        "floor_after_s": t_floor_after,
        "fused": fused,
    }


FIRST_VIEW = """
import json, sys, time
import numpy as np
t0 = time.perf_counter()
sys.path.insert(0, {root!r})
from bench.decode import rig_at
from scanner.codecs.base import make_codec
from scanner.config import TriangulationConfig
from scanner.pipeline import ScanPipeline
from scanner.types import CaptureStack
from sim.world import SimWorld
rig = rig_at(*{size!r})
codec = make_codec({{"kind": "graycode"}})
proj = tuple(rig.projector.lens.size_wh)
stack = CaptureStack(np.load({path!r}), codec.pattern_names(proj))
pipeline = ScanPipeline.for_scan(SimWorld(rig).true_calibration(), TriangulationConfig())
t1 = time.perf_counter()
views = []
for i in range(3):
    t = time.perf_counter()
    pipeline.decode_view(i, 0.0, codec, stack, proj)
    views.append(time.perf_counter() - t)
print(json.dumps({{"imports_s": t1 - t0, "views_s": views}}))
"""


def first_view(width: int = 1280, height: int = 1024) -> dict:
    """The ray tables' share of a first view: building them cold (best of 5, kernels
    warm), and a fresh process's first decode_view (default Gray code, ray-ray; tables
    built then, kernels from numba's cache) against its next ones (best of 3 processes)."""
    rig = rig_at(width, height)
    cal = SimWorld(rig).true_calibration()
    RayTables.of(cal)
    cold = []
    for _ in range(5):
        t0 = time.perf_counter()
        RayTables.of(cal)
        cold.append(time.perf_counter() - t0)
    codec = make_codec({"kind": "graycode"})
    stack, _ = render_stack(rig, codec)
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "stack.npy")
        np.save(path, stack.frames)
        runs = []
        for _ in range(3):
            out = subprocess.run([sys.executable, "-c", FIRST_VIEW.format(
                root=str(ROOT), size=(width, height), path=path)], capture_output=True, text=True,
                check=True, cwd=ROOT)
            runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    first = min(r["views_s"][0] for r in runs)
    warm = min(min(r["views_s"][1:]) for r in runs)
    triangulation._ray_cache.clear()
    return {"resolution": f"{width}x{height}", "ray_tables_cold_s": min(cold),
            "first_view_s": first, "warm_view_s": warm, "first_view_extra_s": first - warm,
            "imports_s": min(r["imports_s"] for r in runs)}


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
              f"the stack) {1e3 * r['floor_s']:.1f} ms (again after: {1e3 * r['floor_after_s']:.1f}) | "
              f"decode {1e3 * r['decode_s']:.1f} ms (decode_ratio {r['decode_ratio']:.1f}) | "
              f"triangulate {1e3 * r['triangulate_s']:.1f} ms | both {1e3 * r['decode_triangulate_s']:.1f} ms "
              f"= {r['megapixels_per_s']:.0f} MP/s, floor_ratio {r['floor_ratio']:.1f} | peak extra memory "
              f"{r['peak_extra_mb']:.0f} MB = {r['peak_mem_ratio']:.2f}x the {r['stack_mb']:.0f} MB stack")
        for fmethod, f in r["fused"].items():
            print(f"    one pass ({fmethod}): {1e3 * f['fused_s']:.1f} ms into fresh outputs, "
                  f"fused_floor_ratio {f['fused_floor_ratio']:.2f}; {1e3 * f['fused_prepared_s']:.1f} ms "
                  f"into outputs mapped ahead (a scan's steady state), fused_prepared_floor_ratio "
                  f"{f['fused_prepared_floor_ratio']:.2f}, mapping them ahead "
                  f"{1e3 * f['prepare_s']:.1f} ms off the pass's path (decode then triangulate "
                  f"{1e3 * f['two_step_s']:.1f} ms, {f['two_step_floor_ratio']:.1f}) | "
                  f"{f['points']:,} points | peak extra memory {f['fused_peak_extra_mb']:.0f} MB")
    fv = None
    if only in (None, "graycode"):
        fv = first_view()
        print(f"ray tables {fv['resolution']}: built cold in {1e3 * fv['ray_tables_cold_s']:.0f} ms | "
              f"a fresh process's first view (decode_view, Gray code ray-ray) "
              f"{1e3 * fv['first_view_s']:.0f} ms, the next {1e3 * fv['warm_view_s']:.0f} ms: "
              f"{1e3 * fv['first_view_extra_s']:.0f} ms more")
    print(json.dumps({"bench": "decode", **machine, "results": results, "first_view": fv}))


if __name__ == "__main__":
    main()
