"""Does a scan keep up with a 60 Hz projector while its frames are saved?

Run: .venv/bin/python bench/capture.py [--quick] [--rig RIG] [--views 8] [--repeats 2]
(--quick: 3 views, one repeat, tmpfs only)

One view of the rig (default ``sim-turntable``, its 1280x1024 camera) is rendered by the
sim once, before any timing. Then real-time devices replay it: the projector's ``show``
returns at the next 60 Hz vsync of the monotonic clock (a swap with vsync on), and the
camera's ``grab(not_before)`` returns when an exposure of ``EXPOSURE_S`` started at
``not_before`` has ended, with the frame rendered for the pattern on screen. So a
capture loop keeps up when it shows the next pattern within the rest of the refresh
(16.7 ms - 8 ms). Each scan is the plan's views (default 8) through ``ScanController``
with its session in a temporary folder: on tmpfs (/dev/shm) and on the real disk
(tempfile's folder), with frames stored as frames.npy (``npy``, the new writer), as one
PNG a frame (``png``, the earlier writer, on the same frame-writer thread) and not at
all (``none``: the floor, the capture loop and decoding alone), in the same run.

Prints per scan: frames per second within a view's patterns (the median view) and over
the whole scan (settle frames and waits between views included), the worst lateness of
a frame against its refresh slot (pattern i of a view belongs at the view's first swap
+ i periods; one period late means a refresh was missed), frames more than half a
period late, the least slack (how long before its vsync the loop asked for the next
pattern: 8.7 ms at most with this exposure), the seconds from the last frame to scan.ply on disk (written, not fsynced;
``fsync_s`` is the fsync of every session file after it), bytes per view on disk
(frames, and all), the longest a view's recording waited for its frames to reach disk;
then the machine and its load; ends with one JSON line of all figures. A benchmark: it
asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scanner import ScanController  # noqa: E402
from scanner.clock import MONOTONIC  # noqa: E402
from scanner.config import load_rig  # noqa: E402
from scanner.device import CameraBase, ProjectorBase  # noqa: E402
from scanner.frames import FrameFormat  # noqa: E402
from scanner.codecs.base import make_codec  # noqa: E402
from scanner.resources import find_config  # noqa: E402
from scanner.rig import Rig  # noqa: E402
from scanner.types import Frame  # noqa: E402
from sim.world import SimWorld  # noqa: E402
from bench.common import cpu_name  # noqa: E402
from bench.decode import render_stack  # noqa: E402

PERIOD_S = 1 / 60  # the projector's refresh
EXPOSURE_S = 0.008  # the camera's exposure: half a refresh


class VsyncProjector(ProjectorBase):
    """``show`` returns at the next refresh of a 60 Hz display (monotonic clock) and logs it."""

    def __init__(self, size_wh: tuple[int, int]) -> None:
        self.size_wh = size_wh
        self.shown = 0
        self.log: list[tuple[int, float]] = []  # (pattern, swap time)
        self.slack: list[float] = []  # how long before its vsync each show was asked for
        self.lock = threading.Lock()

    def _do_load(self, sequence) -> None:
        pass

    def _do_show(self, index: int, timeout_s: float) -> float:
        now = MONOTONIC.now()
        swap = (np.floor(now / PERIOD_S) + 1) * PERIOD_S
        MONOTONIC.sleep_until(swap)
        with self.lock:
            self.shown = index
            self.log.append((index, swap))
            self.slack.append(swap - now)
        return float(swap)


class ReplayCamera(CameraBase):
    """Frames rendered once, delivered in real time: ``grab(t)`` returns when the
    exposure from ``t`` ends, with the frame of the pattern on screen at ``t``."""

    def __init__(self, frames: np.ndarray, projector: VsyncProjector) -> None:
        self.frames, self.projector = frames, projector
        self.size_wh = (frames.shape[2], frames.shape[1])
        self.frame_format = FrameFormat.of(frames[0])
        self.last_end = 0.0

    def _do_grab(self, not_before: float, timeout_s: float) -> Frame:
        MONOTONIC.sleep_until(not_before)
        with self.projector.lock:
            index = self.projector.shown
        end = not_before + EXPOSURE_S
        MONOTONIC.sleep_until(end)
        self.last_end = MONOTONIC.now()
        return Frame(self.frames[index], not_before, end)


class ViewMarks:
    """Progress hook: where each view's shows start in the projector's log."""

    def __init__(self, projector: VsyncProjector) -> None:
        self.projector, self.starts = projector, []

    def view_started(self, view: int, n_views: int, n_patterns: int) -> None:
        self.starts.append(len(self.projector.log))

    def pattern_done(self, view: int, index: int) -> None:
        pass

    def view_done(self, record: dict) -> None:
        pass


def render_view(config) -> tuple[np.ndarray, SimWorld]:
    """One view of the rig's codec, rendered by the sim once (the frames the devices replay)."""
    stack, world = render_stack(config, make_codec(config.scan.codec))
    return stack.frames, world


def scan_once(config, frames, world, folder: Path | None, layout: str, views: int) -> dict:
    """One scan on the replay devices; its figures."""
    projector = VsyncProjector(tuple(config.projector.lens.size_wh))
    camera = ReplayCamera(frames, projector)
    plan = config.scan.model_copy(update={"angles_deg": [i * 360.0 / views for i in range(views)],
                                          "stages": []})  # the capture to scan.ply, no register / mesh
    rig = Rig(config, camera, projector, None, backends={SimWorld: world})
    marks = ViewMarks(projector)
    with rig:
        controller = ScanController(rig, plan=plan, out_dir=folder, save_frames=layout != "none",
                                    progress=marks, frame_layout="png" if layout == "png" else "npy")
        result = controller.run()
    t_done = time.monotonic()
    n = frames.shape[0]
    late, slack, per_view_fps, first_swap = [], [], [], None
    for start in marks.starts:
        shows = projector.log[start + 1: start + 1 + n]  # after the settled reference frame
        assert [i for i, _ in shows] == list(range(n)), "a pattern was shown again (stale frame)"
        t0 = shows[0][1]
        first_swap = t0 if first_swap is None else first_swap
        late += [t - (t0 + i * PERIOD_S) for i, (_, t) in enumerate(shows)]
        slack += projector.slack[start + 2: start + 1 + n]  # the shows that follow a frame
        per_view_fps.append(n / (shows[-1][1] - t0 + PERIOD_S))
    out = {"layout": layout, "views": views, "points": len(result.cloud),
           "fps_in_view": statistics.median(per_view_fps),
           "fps_scan": n * views / (camera.last_end - first_swap),
           "worst_late_ms": 1e3 * max(late), "late_frames": int(sum(x > PERIOD_S / 2 for x in late)),
           "min_slack_ms": 1e3 * min(slack),
           "last_frame_to_scan_ply_s": t_done - camera.last_end,
           "frames_wait_max_s": max(r["timings"].get("frames_wait_s", 0.0) for r in result.views),
           "decode_s_median": statistics.median(r["timings"]["decode_s"] for r in result.views)}
    if folder is not None:
        view0 = folder / "view-000"
        out["frames_bytes_per_view"] = sum(p.stat().st_size for p in view0.rglob("*")
                                           if p.is_file() and p.name != "cloud.ply")
        out["bytes_per_view"] = sum(p.stat().st_size for p in view0.rglob("*") if p.is_file())
        t0 = time.monotonic()
        for p in folder.rglob("*"):
            if p.is_file():
                fd = os.open(p, os.O_RDONLY)
                os.fsync(fd)
                os.close(fd)
        out["fsync_s"] = time.monotonic() - t0
    return out


def machine() -> dict:
    cpu = cpu_name()
    return {"cpu": cpu, "cores": os.cpu_count(), "machine": platform.machine(),
            "python": platform.python_version(), "numpy": np.__version__}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 views, one repeat, tmpfs only")
    ap.add_argument("--rig", default="sim-turntable")
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    views, repeats = (3, 1) if args.quick else (args.views, args.repeats)
    config = load_rig(find_config(args.rig))
    config = config.with_camera(config.camera.model_copy(update={"supersampling": 1}))  # frames for timing
    t0 = time.perf_counter()
    frames, world = render_view(config)
    print(f"rendered {frames.shape[0]} frames {frames.shape[2]}x{frames.shape[1]} {frames.dtype} "
          f"of {args.rig} once ({time.perf_counter() - t0:.1f} s); {views} views a scan, "
          f"{repeats} repeat(s), exposure {EXPOSURE_S * 1e3:.0f} ms at {1 / PERIOD_S:.0f} Hz", flush=True)
    scan_once(config, frames, world, None, "none", 1)  # kernels loaded, ray tables built
    targets = {"tmpfs": "/dev/shm"} if Path("/dev/shm").is_dir() else {}
    if not args.quick:
        targets["disk"] = tempfile.gettempdir()
    load_before = os.getloadavg()
    results = []
    for r in range(repeats):
        for target, base in targets.items():
            for layout in ("none", "npy", "png"):
                folder = Path(tempfile.mkdtemp(prefix="capture-bench-", dir=base))
                try:
                    res = scan_once(config, frames, world, None if layout == "none" else folder / "s",
                                    layout, views)
                finally:
                    shutil.rmtree(folder, ignore_errors=True)
                res.update(target=target, repeat=r)
                results.append(res)
                print(f"{target:5} {layout:4}  {res['fps_in_view']:5.1f} fps in a view, "
                      f"{res['fps_scan']:5.1f} over the scan; worst {res['worst_late_ms']:6.1f} ms late, "
                      f"{res['late_frames']:3d} frames late, slack >= {res['min_slack_ms']:4.1f} ms; last frame -> scan.ply "
                      f"{res['last_frame_to_scan_ply_s']:.2f} s; "
                      + (f"{res['frames_bytes_per_view'] / 1e6:.1f} MB frames/view "
                         f"({res['bytes_per_view'] / 1e6:.1f} MB in all), fsync {res['fsync_s']:.2f} s; "
                         if "bytes_per_view" in res else "")
                      + f"frames wait <= {res['frames_wait_max_s']:.2f} s; decode {res['decode_s_median']:.2f} s; "
                      f"{res['points']:,} points", flush=True)
    load_after = os.getloadavg()
    info = {**machine(), "load_1min_before": load_before[0], "load_1min_after": load_after[0]}
    print("machine: " + ", ".join(f"{k} {v}" for k, v in info.items()))
    print(json.dumps({"bench": "capture", **info, "period_s": PERIOD_S, "exposure_s": EXPOSURE_S,
                      "rig": args.rig, "frames": int(frames.shape[0]),
                      "frame_wh": [int(frames.shape[2]), int(frames.shape[1])], "results": results}))


if __name__ == "__main__":
    main()
