"""Cost of Gray code's still-scene test (scanner.codecs.motion) beside the decode it
guards: one view of the default sim rig at 1280x1024 (a still scene), best of many runs,
interleaved so that load on a shared machine hits every figure alike.

Run: .venv/bin/python bench/motion.py
Prints the machine, the floor (one read pass over the frame stack), the test at row steps
1, 2 (the default) and 4 (the kernel alone) and as the codec runs it, the fused decode and triangulation (``kernels.gray_points``
through ``GrayCodeCodec.decode_points``) and ``ScanPipeline.decode_view`` with the test on
and off (``motion_limit`` 1), each as ms and as a ratio to the floor; then one JSON line.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import numba

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import cpu_name  # noqa: E402
from bench.decode import render_stack, rig_at  # noqa: E402
from scanner.codecs import motion  # noqa: E402
from scanner.codecs.base import make_codec  # noqa: E402
from scanner.config import TriangulationConfig  # noqa: E402
from scanner.pipeline import ScanPipeline  # noqa: E402
from scanner.triangulation import Triangulator  # noqa: E402

ROUNDS = 30


def main() -> None:
    rig = rig_at(1280, 1024)
    codec = make_codec({"kind": "graycode"})
    off = make_codec({"kind": "graycode", "motion_limit": 1})
    stack, world = render_stack(rig, codec)
    proj = tuple(rig.projector.lens.size_wh)
    cal = world.true_calibration()
    tri = Triangulator(cal, "ray-ray", 1.5)
    pipeline = ScanPipeline.for_scan(cal, TriangulationConfig(method="ray-ray", normals=False))
    frames = stack.frames
    flat = frames.reshape(-1)
    pairs = [(i, i + 1) for i in range(2, len(stack.pattern_names), 2)]
    runs = {
        "floor": lambda: flat.max(),
        **{f"test_step{s}": (lambda s=s: motion.pair_test(frames, 0, 1, pairs, 15.0, 0.005, step=s))
           for s in (1, 2, 4)},
        "codec_stillness": lambda: codec.stillness(stack, proj),
        "gray_points": lambda: codec.decode_points(stack, proj, tri),
        "decode_view_test_on": lambda: pipeline.decode_view(0, 0.0, codec, stack, proj),
        "decode_view_test_off": lambda: pipeline.decode_view(0, 0.0, off, stack, proj),
    }
    for fn in runs.values():
        fn()  # compiled, tables built
    best = {k: float("inf") for k in runs}
    for _ in range(ROUNDS):
        for k, fn in runs.items():
            t0 = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t0)
    report = codec.stillness(stack, proj)
    print(f"machine: {cpu_name()}, {numba.get_num_threads()} threads, {platform.python_version()}")
    print(f"still default scene: {report.inconsistent} of {report.tested} tested pixels inconsistent")
    for k, s in best.items():
        print(f"{k:>22}: {1e3 * s:7.2f} ms  {s / best['floor']:5.2f} x floor")
    extra = best["decode_view_test_on"] - best["decode_view_test_off"]
    print(f"the test adds {1e3 * extra:.2f} ms to decode_view "
          f"({100 * extra / best['decode_view_test_off']:.1f} %); the default step alone is "
          f"{100 * best['test_step2'] / best['gray_points']:.1f} % of gray_points")
    print(json.dumps({"machine": cpu_name(), "threads": numba.get_num_threads(),
                      **{f"{k}_s": v for k, v in best.items()}}))


if __name__ == "__main__":
    main()
