"""Soak: many consecutive views in one process, watching what a leak would grow.

Run: .venv/bin/python bench/soak.py [--views 50] [--size 1280x1024] [--gl-views N] [--warmup 2]

Phase 1 (sim): the default sim rig (``scanner.resources.find_config``) is opened once and
scanned ``--views`` times, one single-view ``ScanController`` run each, as the README's
Python example does (a session written without frames into a temporary folder, removed
after each view; sim-truth gives every scan a fresh calibration, as a long-running
process scanning again would). ``--size`` gives the sim camera another resolution, same
field of view; the projector stays at the rig's size.
Phase 2 (offscreen, when an off-screen OpenGL context opens here): an offscreen
projector (``kind: offscreen``) kept open across ``--gl-views`` views, each loading the
codec's sequence and showing every pattern, as a scan does.

After each view (and a ``gc.collect()``) it prints the process's RSS (/proc/self/status
VmRSS; after glibc's ``malloc_trim(0)``, and raw before it), open file handles (/proc/self/fd), Python threads and OS threads, and in phase 2
the live moderngl objects (gc) and the context's ``objects`` queue; then the machine and
a verdict per phase: RSS growth per view after the first ``--warmup`` views (2: the
second fills the capture-plan cache's second slot), as the least-squares slope and as
the peak rise, against ``FLAT_MB_PER_VIEW``, and whether handles, threads and GL
objects stayed at their count after the warm-up. Ends with one JSON line of all figures. A benchmark, not a
test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import json
import os
import platform
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scanner import ScanController, build_rig, kernels  # noqa: E402
from scanner.codecs import make_codec  # noqa: E402
from scanner.config import parse_rig  # noqa: E402
from scanner.resources import find_config  # noqa: E402
from bench.common import cpu_name  # noqa: E402

FLAT_MB_PER_VIEW = 0.5  # under a tenth of what one 320x256 view's frames and cloud hold


def machine() -> dict:
    cpu = cpu_name()
    return {"cpu": cpu, "cores": os.cpu_count(), "usable_cores": len(os.sched_getaffinity(0)),
            "machine": platform.machine(), "python": platform.python_version(),
            "numpy": np.__version__, "numba": numba.__version__,
            "kernel_threads": kernels.thread_count()}


def status_field(name: str) -> int:
    """A numeric field of /proc/self/status (VmRSS in kB, Threads)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(name + ":"):
            return int(line.split()[1])
    raise KeyError(name)


def _malloc_trim():
    """glibc's malloc_trim, or None elsewhere."""
    try:
        return ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return None


MALLOC_TRIM = _malloc_trim()


def sample(extra: dict | None = None) -> dict:
    """The process now, after ``gc.collect()``: RSS as it is (``rss_raw_mb``) and after
    glibc's ``malloc_trim(0)`` hands freed heap pages back (``rss_mb``, what the verdict
    uses: glibc keeps freed large blocks of the worker thread's arena, so raw RSS wanders
    by a hundred MB or more at 1280x1024 with no live memory growing)."""
    gc.collect()
    raw = status_field("VmRSS") / 1024
    if MALLOC_TRIM is not None:
        MALLOC_TRIM(0)
    return {"rss_mb": status_field("VmRSS") / 1024, "rss_raw_mb": raw,
            "fds": len(os.listdir("/proc/self/fd")),
            "py_threads": threading.active_count(), "os_threads": status_field("Threads"),
            **(extra or {})}


def rig_config(name: str, size: tuple[int, int] | None):
    """The rig file's config, the camera at ``size`` (same field of view) if given."""
    import yaml

    path = find_config(name)
    data = yaml.safe_load(path.read_text())
    if size is not None:
        lens = data["camera"]["lens"]
        scale = size[0] / lens["size_wh"][0]
        lens.update(size_wh=list(size), fx=lens["fx"] * scale, fy=lens["fy"] * scale,
                    cx=lens["cx"] * scale, cy=lens["cy"] * size[1] / lens["size_wh"][1])
    data.setdefault("scan", {})["angles_deg"] = [0]
    return parse_rig(data, path)


def sim_phase(config, views: int, say) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="soak-") as tmp, build_rig(config) as rig:
        for i in range(views):
            t0 = time.perf_counter()
            out = Path(tmp) / f"scan-{i:03d}"
            result = ScanController(rig, out_dir=out, save_frames=False).run()
            points = len(result.cloud)
            del result
            shutil.rmtree(out)
            rows.append(sample({"view": i + 1, "s": time.perf_counter() - t0, "points": points}))
            say(rows[-1])
    return rows


def gl_objects() -> int:
    """GL objects alive (textures, buffers, programs, ...): moderngl wrappers not yet
    released (a released one's ``mglo`` is an InvalidObject; a closed context may still
    hold the wrapper of the framebuffer it last bound)."""
    import moderngl

    kinds = tuple(getattr(moderngl, n) for n in ("Buffer", "Texture", "TextureArray", "Texture3D",
                                                 "TextureCube", "Framebuffer", "Renderbuffer",
                                                 "VertexArray", "Program", "Sampler", "Query")
                  if hasattr(moderngl, n))
    return sum(isinstance(o, kinds) and type(getattr(o, "mglo", None)).__name__ != "InvalidObject"
               for o in gc.get_objects())


def gl_phase(config, views: int, say) -> tuple[list[dict], dict | str]:
    """Offscreen projector views; (rows, GL objects before it opened) or ([], why it did
    not run). The caller samples after close, once this frame's locals are gone."""
    try:
        from drivers.offscreen_projector import OffscreenProjector
        from scanner.device_config import OffscreenProjectorConfig
        from scanner.errors import DeviceError
    except ImportError as exc:
        return [], f"not run: {exc}"
    size = tuple(config.projector.lens.size_wh)
    before = gl_objects()
    proj = OffscreenProjector(OffscreenProjectorConfig(kind="offscreen", size_wh=size), config)
    try:
        proj.open()
    except DeviceError as exc:
        return [], f"not run: {exc}"
    seq = make_codec(config.scan.codec).generate(size)
    rows = []
    try:
        for i in range(views):
            t0 = time.perf_counter()
            proj.load(seq)
            for k in range(len(seq)):
                proj.show(k, config.scan.timeouts.show_s)
            queued = len(proj._ctx.objects)
            rows.append(sample({"view": i + 1, "s": time.perf_counter() - t0,
                                "gl_objects": gl_objects(), "ctx_queue": queued}))
            say(rows[-1])
    finally:
        proj.close()
    return rows, {"gl_objects_before_open": before}


def verdict(rows: list[dict], keys: tuple[str, ...], warmup: int) -> dict:
    """Growth after the first ``warmup`` views (they compile kernels and fill the bounded
    caches: the second view fills the capture-plan cache's second slot): the least-squares
    slope of RSS and the peak rise above the warm-up's RSS, each per view; flat when both
    are under ``FLAT_MB_PER_VIEW`` (a sawtooth of a cache that fills and clears has a small
    slope but a large peak rise) and every count in ``keys`` is what it was after the
    warm-up."""
    warmup = max(1, warmup)
    if len(rows) < warmup + 2:
        return {"flat": None, "why": f"fewer than {warmup + 2} views"}
    base, after = rows[warmup - 1], rows[warmup:]
    x = np.array([r["view"] for r in after], np.float64)
    y = np.array([r["rss_mb"] for r in after], np.float64)
    slope = float(np.polyfit(x, y, 1)[0])
    rise = float(max(y.max() - base["rss_mb"], 0.0)) / len(after)
    raw_slope = float(np.polyfit(x, [r["rss_raw_mb"] for r in after], 1)[0])
    counts = {k: (base[k], max(r[k] for r in after), after[-1][k]) for k in keys}
    steady = all(first == most == last for first, most, last in counts.values())
    return {"warmup_views": warmup, "rss_view1_mb": rows[0]["rss_mb"], "rss_warm_mb": base["rss_mb"],
            "rss_last_mb": rows[-1]["rss_mb"], "rss_peak_mb": float(y.max()),
            "growth_mb_per_view": slope, "peak_rise_mb_per_view": rise,
            "raw_growth_mb_per_view": raw_slope, "malloc_trim": MALLOC_TRIM is not None,
            "threshold_mb_per_view": FLAT_MB_PER_VIEW, "counts_warm_max_last": counts,
            "flat": bool(abs(slope) < FLAT_MB_PER_VIEW and rise < FLAT_MB_PER_VIEW and steady)}


def line(r: dict) -> str:
    gl = f" | GL objects {r['gl_objects']} (ctx queue {r['ctx_queue']})" if "gl_objects" in r else ""
    pts = f" | {r['points']:,} points" if "points" in r else ""
    return (f"  view {r['view']:3d}: RSS {r['rss_mb']:7.1f} MB (raw {r['rss_raw_mb']:7.1f}) | fds {r['fds']} | threads "
            f"{r['py_threads']} py / {r['os_threads']} os{gl}{pts} | {r['s']:.2f} s")


def say_verdict(name: str, v: dict) -> None:
    if v.get("flat") is None:
        print(f"{name}: no verdict ({v.get('why')})")
        return
    counts = ", ".join(f"{k} {a}/{b}/{c}" for k, (a, b, c) in v["counts_warm_max_last"].items())
    print(f"{name}: RSS {v['rss_view1_mb']:.1f} MB after view 1, {v['rss_warm_mb']:.1f} MB after "
          f"the {v['warmup_views']} warm-up views, peak {v['rss_peak_mb']:.1f}, end {v['rss_last_mb']:.1f} MB; "
          f"after the warm-up growth {v['growth_mb_per_view']:+.3f} MB/view (slope), peak rise "
          f"{v['peak_rise_mb_per_view']:.3f} MB/view (raw RSS slope {v['raw_growth_mb_per_view']:+.3f}); counts warm/max/last: {counts} -> "
          f"{'FLAT' if v['flat'] else 'GROWING'} (flat: slope and peak rise under "
          f"{FLAT_MB_PER_VIEW} MB/view, counts unchanged)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=50)
    ap.add_argument("--gl-views", type=int, default=None, help="offscreen views (default: --views; 0: skip)")
    ap.add_argument("--size", default=None, help="sim camera WxH (default: the rig's)")
    ap.add_argument("--rig", default="sim-rig")
    ap.add_argument("--warmup", type=int, default=2, help="views before growth is counted")
    args = ap.parse_args()
    size = tuple(int(s) for s in args.size.lower().split("x")) if args.size else None
    config = rig_config(args.rig, size)
    info = machine()
    print("machine: " + ", ".join(f"{k} {v}" for k, v in info.items()))
    w, h = config.camera.lens.size_wh
    pw, ph = config.projector.lens.size_wh
    print(f"start: {line({**sample(), 'view': 0, 's': 0.0})[12:]}")
    print(f"phase 1 (sim): {args.views} views of {args.rig}, camera {w}x{h}, projector {pw}x{ph}")
    t0 = time.perf_counter()
    sim_rows = sim_phase(config, args.views, lambda r: print(line(r), flush=True))
    sim_s = time.perf_counter() - t0
    sim_v = verdict(sim_rows, ("fds", "py_threads", "os_threads"), args.warmup)
    gl_n = args.views if args.gl_views is None else args.gl_views
    gl_rows, gl_after = [], "skipped"
    if gl_n:
        n = len(make_codec(config.scan.codec).pattern_names((pw, ph)))
        print(f"phase 2 (offscreen projector {pw}x{ph}, kept open): {gl_n} views of {n} patterns")
        gl_rows, gl_after = gl_phase(config, gl_n, lambda r: print(line(r), flush=True))
        if isinstance(gl_after, str):
            print(f"  {gl_after}")
        else:
            gl_after = sample({**gl_after, "gl_objects": gl_objects()})
            print(f"  after close: GL objects {gl_after['gl_objects']} (before open "
                  f"{gl_after['gl_objects_before_open']}), RSS {gl_after['rss_mb']:.1f} MB, "
                  f"fds {gl_after['fds']}, threads {gl_after['py_threads']} py / {gl_after['os_threads']} os")
    gl_v = verdict(gl_rows, ("fds", "py_threads", "os_threads", "gl_objects"), args.warmup) \
        if gl_rows else None
    say_verdict("verdict phase 1 (sim)", sim_v)
    if gl_v is not None:
        say_verdict("verdict phase 2 (offscreen)", gl_v)
    print(json.dumps({"bench": "soak", **info, "camera": [w, h], "projector": [pw, ph],
                      "sim": {"views": sim_rows, "total_s": sim_s, "verdict": sim_v},
                      "offscreen": {"views": gl_rows, "after_close": gl_after, "verdict": gl_v}}))


if __name__ == "__main__":
    main()
