"""The parallel kernels give the same result on 2 threads as on 1. The suite runs each
xdist worker on one thread (tests/conftest.py), so this is where the kernels' multi-thread
paths (numba prange bands) run: the sim's rendering of a view, the one-pass Gray decode
and triangulation (``kernels.gray_points``, both methods), the two steps (``gray_decode``
then ``triangulate_pixels``, both methods) and the normals of the pixel grid, each in a
fresh interpreter with NUMBA_NUM_THREADS 1 and 2."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from .conftest import ROOT

# run in a subprocess: the tiny sim rig's Gray code view captured, decoded and
# triangulated both ways, every output array saved to argv[1]
SCRIPT = r"""
import sys

import numba
import numpy as np

from scanner.codecs import GrayCodeCodec
from scanner.controller import capture_frames
from scanner.kernels import grid_normals
from scanner.rig import build_rig
from scanner.triangulation import Triangulator
from scanner.types import CaptureStack
from scanner.warmup import tiny_rig

out = {"threads": np.array(numba.get_num_threads())}
config = tiny_rig({"kind": "graycode"})
codec = GrayCodeCodec()
with build_rig(config) as rig:
    size = rig.projector.size_wh
    seq = codec.generate(size)
    rig.projector.load(seq)
    stack = capture_frames(rig, seq, config.scan.timeouts)
    calibration = rig.calibration()
out["frames"] = stack.frames
size = tuple(size)
corr = codec.decode(stack, size)
out["u"], out["v"], out["valid"], out["conf"] = corr.u, corr.v, corr.valid, corr.confidence
for method in ("ray-ray", "ray-plane"):
    tri = Triangulator(calibration, method, 1.5)
    for name, cloud in (("one-pass", codec.decode_points(stack, size, tri).cloud), ("two-step", tri(corr))):
        for field in ("points", "pixels", "colors", "gaps", "confidence"):
            out[f"{name} {method} {field}"] = getattr(cloud, field)
        if name == "one-pass" and method == "ray-ray":
            out["normals"] = grid_normals(cloud.points, cloud.pixels, stack.frames.shape[1:3])
np.savez(sys.argv[1], **out)
"""


def run_on(threads: int, path) -> dict[str, np.ndarray]:
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads), OMP_NUM_THREADS=str(threads),
               OPENBLAS_NUM_THREADS=str(threads), OPENCV_FOR_THREADS_NUM=str(threads))
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(path)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: numba runs one thread")
def test_parallel_kernels_give_the_same_result_on_2_threads_as_on_1(tmp_path):
    one, two = run_on(1, tmp_path / "one.npz"), run_on(2, tmp_path / "two.npz")
    assert int(one.pop("threads")) == 1 and int(two.pop("threads")) == 2
    assert one.keys() == two.keys()
    for key in one:
        np.testing.assert_array_equal(two[key], one[key], err_msg=key)
    # a real view: most of the tiny camera decoded, both methods' clouds dense and alike
    assert one["valid"].mean() > 0.5
    for method in ("ray-ray", "ray-plane"):
        assert len(one[f"one-pass {method} points"]) > 40_000
        np.testing.assert_array_equal(one[f"one-pass {method} pixels"], one[f"two-step {method} pixels"])
    assert (np.linalg.norm(one["normals"], axis=1) > 0.99).mean() > 0.5  # measured 0.61 (holes, edges)
