"""The scan loop: the only code that talks to devices.

For each view: turn the table, show each pattern and grab a frame exposed after it is on
screen, into the view's preallocated stack; the capture thread does nothing else, so it
keeps up with the projector. Each frame goes to disk on the frame writer's thread as it
arrives (scanner.frame_writer); after the view's last frame, the view is decoded,
triangulated and written on a worker thread while the next view is captured.
"""

from __future__ import annotations

import queue
import shutil
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Protocol

import cv2
import numpy as np

from .version import __version__
from .calibration.model import Calibration
from .codecs.base import make_codec
from .config import ScanPlan, TimeoutConfig
from .errors import (ConfigError, DeviceError, ScanAborted, ScannerError, SceneMotionError, SessionError,
                     Terminated, add_note, storage_error)
from .frames import FrameFormat, to_grey8
from .hdr import FusedStack, fuse_exposures
from .memory_budget import STACKS_IN_FLIGHT  # one view captured while the last is decoded
from .pipeline import ScanPipeline, ViewResult
from .scan_stages import albedo_step, build_scan_stages
from .protocols import ExposureControl, GainControl, ObjectPlacer
from .rig import Rig
from .ply import ply_records, read_ply
from .frame_writer import FrameWriter
from .session import SavedSession, SessionWriter, frame_store, view_dir
from .stereo import StereoPair
from .sync import capture_plan, capture_sequence
from .triangulation import ray_tables
from .types import CaptureStack, PatternSequence, PointCloud


STALE_DN = 20  # a frame differs from the previous one where pixels change by this much
STALE_MIN_PIXELS = 300  # ... in at least this many pixels, when the patterns differ
PRIME_SETTLE_S = 0.25  # the first frame's reference is grabbed this long after its pattern


def frame_changed(image: np.ndarray, previous: np.ndarray) -> bool:
    """Whether ``image`` shows a new pattern (not the previous one again), judged on the
    8-bit luminance whatever the camera's depth and channels."""
    diff = cv2.absdiff(to_grey8(image), to_grey8(previous))
    return int(np.count_nonzero(diff > STALE_DN)) >= STALE_MIN_PIXELS


def camera_format(camera) -> FrameFormat:
    """What a camera delivers: its ``frame_format`` if it says, else grey 8-bit."""
    return getattr(camera, "frame_format", None) or FrameFormat()


def apply_exposure(camera, exposure_us: float | None, gain: float | None) -> None:
    """Set the exposure and gain the calibration chose, where the camera has the controls."""
    if exposure_us is not None and isinstance(camera, ExposureControl):
        camera.set_exposure(exposure_us)
    if gain is not None and isinstance(camera, GainControl):
        camera.set_gain(gain)


def capture_frames(
    rig: Rig,
    sequence: PatternSequence,
    timeouts: TimeoutConfig,
    on_frame: Callable[[int, str, np.ndarray], None] | None = None,
    latency_s: float = 0.0,
    retries: int = 2,
    on_stale: Callable[[int, float], None] | None = None,
    check_stale: bool = True,
    out: np.ndarray | None = None,
    others: dict[str, np.ndarray] | None = None,
) -> CaptureStack:
    """Show each pattern and grab a frame exposed ``latency_s`` after the buffer swap;
    ``on_frame`` sees each frame as it arrives. The projector must hold
    ``capture_sequence(sequence)`` (the sequence itself unless the codec needs sync
    flashes; see scanner.sync).

    A frame that still shows what was on screen before (stale: the display latency is
    longer than the wait) is taken again with a longer wait, which then holds for the
    rest of the sequence; after ``retries`` tries the capture stops with a DeviceError
    that says what to do. ``on_stale(index, wait)`` hears of each stale frame. The first
    pattern is checked against a settled frame of the pattern least like it (or of its
    sync flash), so a camera lagging from the start is caught; sync flashes are settled
    too, so each one checks its pattern soundly. ``check_stale=False`` takes every frame
    as it comes (an HDR pass whose short exposure leaves too little signal to judge by,
    once another pass has checked the wait). ``out``: the (N, H, W[, 3]) array to fill
    (a stack reused view after view), else a new one.

    ``others``: the stacks to fill for the rig's other cameras, by name (two-camera
    stereo): each pattern is shown once, and once the reference camera's frame of it is
    known to be fresh every other camera grabs one after the same wait."""
    plan = capture_plan(sequence)
    w, h = rig.camera.size_wh
    fmt = camera_format(rig.camera)
    shape = (len(sequence), *fmt.shape(h, w))
    if out is not None and (out.shape != shape or out.dtype != np.dtype(fmt.dtype)):
        raise ValueError(f"capture into a {out.shape} {out.dtype} stack; the camera needs {shape} {fmt.dtype}")
    frames = out if out is not None else np.empty(shape, fmt.dtype)
    wait = latency_s  # grows when frames turn out stale, and stays for the later patterns
    swapped = [0.0]  # when the last pattern went on screen
    for name, stack in (others or {}).items():
        cam = rig.cameras[name]
        cw, ch = cam.size_wh
        want = (len(sequence), *camera_format(cam).shape(ch, cw))
        if stack.shape != want or stack.dtype != np.dtype(camera_format(cam).dtype):
            raise ValueError(f"camera {name}: capture into a {stack.shape} {stack.dtype} stack; "
                             f"it needs {want} {camera_format(cam).dtype}")

    def grab(index: int, settled: bool = False) -> np.ndarray:
        """The frame of pattern ``index``: after the wait, or ``settled`` long after it
        (a reference frame that surely shows its pattern)."""
        delay = max(PRIME_SETTLE_S, 3 * wait) if settled else wait
        t_swap = swapped[0] = rig.projector.show(index, timeouts.show_s)
        return rig.camera.grab(t_swap + delay, timeouts.frame_s + delay).image

    previous = None if plan.prime is None or not check_stale else grab(plan.prime, settled=True)
    for i, name in enumerate(sequence.names):
        for attempt in range(retries + 1):
            against = plan.check[i] if check_stale else None
            if isinstance(against, int):  # a settled sync flash first, then the pattern
                reference = grab(against, settled=True)
            else:
                reference = previous if against == "previous" else None
            image = grab(i)
            if reference is None or frame_changed(image, reference):
                break
            if on_stale is not None:
                on_stale(i, wait)
            if attempt == retries:
                raise DeviceError(
                    f"pattern {i} ({name}): the camera still saw the previous pattern after waiting "
                    f"{wait:.3f} s: either the display latency is longer than the rig's wait (run "
                    "'scanner calibrate --step latency') or the projector lights nothing the "
                    "camera sees (check that it is on and aimed at the scene)")
            wait = max(2.0 * wait, 0.05)
        if image.shape != frames.shape[1:] or image.dtype != frames.dtype:
            raise DeviceError(f"pattern {i} ({name}): the camera delivered a {image.shape} {image.dtype} "
                              f"image; it said it delivers {frames.shape[1:]} {frames.dtype}")
        frames[i] = image
        previous = image
        for cam_name, stack in (others or {}).items():  # the same pattern, fresh in the reference
            other = rig.cameras[cam_name].grab(swapped[0] + wait, timeouts.frame_s + wait).image
            if other.shape != stack.shape[1:] or other.dtype != stack.dtype:
                raise DeviceError(f"pattern {i} ({name}): camera {cam_name} delivered a {other.shape} "
                                  f"{other.dtype} image; it said it delivers {stack.shape[1:]} {stack.dtype}")
            stack[i] = other
        if on_frame is not None:
            on_frame(i, name, image)
    return CaptureStack(frames, sequence.names)


class StackPool:
    """Frame stacks allocated (and touched) once, reused view after view, so the capture
    loop never waits for memory; ``take`` waits while every stack is still in use."""

    def __init__(self, count: int, shape: tuple[int, ...], dtype: str) -> None:
        self._free: queue.SimpleQueue = queue.SimpleQueue()
        for _ in range(count):
            stack = np.empty(shape, dtype)
            stack.fill(0)  # the pages are the system's now, not at the first frame
            self._free.put(stack)

    def take(self, check: Callable[[], None], poll_s: float = 0.05) -> np.ndarray:
        """A free stack; ``check()`` runs while waiting (to raise a worker's error)."""
        while True:
            check()
            try:
                return self._free.get(timeout=poll_s)
            except queue.Empty:
                continue

    def give_back(self, stack: np.ndarray) -> None:
        self._free.put(stack)


class ScanProgress(Protocol):
    """What a user interface hears about a running scan."""

    def view_started(self, view: int, n_views: int, n_patterns: int) -> None: ...

    def pattern_done(self, view: int, index: int) -> None: ...

    def view_done(self, record: dict) -> None: ...

    # optional: ``set_started(name, prompt)`` before each scan set when no device places
    # the object (the user turns it over); it returns once the object is in place


@dataclass
class ScanResult:
    session_dir: Path | None
    views: list[dict]
    cloud: PointCloud
    status: str
    timings: dict[str, float] = field(default_factory=dict)
    view_clouds: dict[int, PointCloud] = field(default_factory=dict)  # camera frame, with pixels
    stage_reports: dict[str, dict] = field(default_factory=dict)  # e.g. "register": its report
    mesh: object | None = None  # scanner.mesh_session.MeshResult when the plan's stages end with mesh
    appearance: object | None = None  # scanner.brdf_session.BrdfResult when they end with brdf


class ScanController:
    """Runs one scan plan on an open rig and writes the session folder (if ``out_dir``)."""

    def __init__(
        self,
        rig: Rig,
        plan: ScanPlan | None = None,
        calibration: Calibration | None = None,
        out_dir: str | Path | None = None,
        save_frames: bool | None = None,
        progress: ScanProgress | None = None,
        rig_file: str | Path | None = None,
        frame_layout: str = "npy",
    ) -> None:
        if frame_layout not in ("npy", "png"):
            raise ValueError(f"frame_layout: 'npy' or 'png', not {frame_layout!r}")
        self.frame_layout = frame_layout  # png: one file a frame, as sessions before frames.npy
        self.rig = rig
        self.rig_file = Path(rig_file).resolve() if rig_file is not None else None
        self.plan = plan or rig.config.scan
        self.calibration = calibration or rig.calibration()
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.save_frames = self.plan.save_frames if save_frames is None else save_frames
        self.progress = progress
        self.codec = make_codec(self.plan.codec)
        self.others = list(rig.cameras)[1:]  # a stereo rig's second camera
        self.stereo = self._stereo_pair() if self.others else None
        self.pipeline = ScanPipeline.for_scan(
            self.calibration, self.plan.triangulation, build_scan_stages(self.plan, self.calibration),
            albedo_step(self.plan, rig.config.model_dump(mode="json"), self.calibration))
        self.projector_size = tuple(self.rig.projector.size_wh)
        self.sequence = self.codec.generate(self.projector_size)

    def _stereo_pair(self) -> StereoPair:
        """The calibrated pair of a two-camera rig; one line when it cannot scan with it."""
        if self.plan.hdr is not None:
            raise ConfigError("scan.hdr: HDR capture takes one camera; a stereo rig scans "
                              "without it (remove the hdr section)")
        ref = self.rig.camera
        for name in self.others:
            cam = self.rig.cameras[name]
            if tuple(cam.size_wh) != tuple(ref.size_wh) or camera_format(cam) != camera_format(ref):
                raise ConfigError(f"cameras.{name}: a stereo rig's cameras deliver the same frames "
                                  f"(size and format); {name} gives {cam.size_wh[0]}x{cam.size_wh[1]} "
                                  f"{camera_format(cam).as_dict()}, {self.rig.config.camera_name} "
                                  f"{ref.size_wh[0]}x{ref.size_wh[1]} {camera_format(ref).as_dict()}")
        return StereoPair.of(self.calibration)

    def manifest(self) -> dict:
        w, h = self.rig.camera.size_wh
        return {
            "software": {"name": "scanner", "version": __version__},
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "rig": self.rig.config.model_dump(mode="json"),
            "rig_file": str(self.rig_file) if self.rig_file else None,
            "calibration": self.calibration.model_dump(mode="json"),
            "codec": self.codec.params(),
            "pattern_names": list(self.sequence.names),
            "projector_size_wh": list(self.projector_size),
            "camera_size_wh": [w, h],
            "frame_format": camera_format(self.rig.camera).as_dict(),
            "save_frames": self.save_frames,
            **({"cameras": list(self.rig.cameras), "triangulation": "camera-camera"} if self.others else {}),
            **({"frame_store": frame_store(camera_format(self.rig.camera), (h, w), self.others)}
               if self.save_frames and self.frame_layout == "npy" else {}),
            **({"albedo": self.pipeline.albedo.settings.record()} if self.pipeline.albedo else {}),
        }

    def run(self, resume: SavedSession | None = None) -> ScanResult:
        """Scan every view of the plan; ``resume``: carry on that session, keeping the
        views it finished and scanning the others (their partial frames are discarded)."""
        plan, rig = self.plan, self.rig
        views: dict[int, ViewResult] = {}
        self._encoded: dict[int, np.ndarray] = {}  # each view's scan.ply records (scan frame)
        if resume is not None:
            views = self._restore(resume)
            writer = SessionWriter(resume.root, {**resume.manifest, "resumed": time.strftime(
                "%Y-%m-%dT%H:%M:%S%z")}, resume=True)
        else:
            writer = SessionWriter(self.out_dir, self.manifest()) if self.out_dir else None
        t_start = time.perf_counter()
        pending: list[Future] = []
        status = "failed"
        failure: BaseException | None = None
        frames_out = FrameWriter(writer) if writer and self.save_frames else None
        pool: StackPool | None = None
        other_pools: dict[str, StackPool] = {}

        def check() -> None:
            """Stop at the first failure of the worker or of a frame write."""
            self._raise_finished(pending)
            if frames_out is not None:
                frames_out.check()

        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="scan-worker") as worker:
            try:
                for name, camera in rig.cameras.items():  # as the calibration wizard chose
                    cam_cal = self.calibration.cameras.get(name, self.calibration.reference)
                    apply_exposure(camera, cam_cal.exposure_us, cam_cal.gain)
                rig.projector.load(capture_sequence(self.sequence))
                if plan.hdr is None:  # HDR views are fused into stacks of their own
                    pool = StackPool(STACKS_IN_FLIGHT, self._stack_shape(), camera_format(rig.camera).dtype)
                    other_pools = {n: StackPool(STACKS_IN_FLIGHT, self._stack_shape(),
                                                camera_format(rig.camera).dtype) for n in self.others}
                if self.stereo is None:
                    # the ray tables are built while the first view is captured, not after it
                    pending.append(worker.submit(ray_tables, self.calibration))
                placed = None  # the set the object lies for
                if views and not isinstance(rig.turntable, ObjectPlacer):
                    placed = plan.set_of_view(max(views))  # resumed: it still lies as for the last view
                todo = [v for v in range(len(plan.angles_deg)) if v not in views]
                for view, angle_deg in enumerate(plan.angles_deg):
                    if view in views:
                        continue  # finished before the scan was resumed
                    angle = float(np.radians(angle_deg))
                    buffer = pool.take(check) if pool is not None else None
                    other_buffers = {n: p.take(check) for n, p in other_pools.items()}
                    if plan.sets is not None and plan.set_of_view(view) != placed:
                        placed = plan.set_of_view(view)
                        self._begin_set(placed)
                    t0 = time.perf_counter()
                    if rig.turntable is not None:
                        angle = rig.turntable.move_to(angle, plan.timeouts.move_s)
                    t_move = time.perf_counter() - t0
                    if self.progress:
                        self.progress.view_started(view, len(plan.angles_deg), len(self.sequence))
                    t1 = time.perf_counter()
                    if buffer is not None:
                        stack = CaptureStack(buffer, self.sequence.names)
                        other_stacks = {n: CaptureStack(b, self.sequence.names) for n, b in other_buffers.items()}
                        if frames_out is not None:
                            frames_out.begin(view, stack)
                            for n, st in other_stacks.items():
                                frames_out.begin((view, n), st)

                        def on_frame(i: int, name: str, image: np.ndarray, view: int = view) -> None:
                            if frames_out is not None:
                                frames_out.frame(view, i)
                                for n in self.others:
                                    frames_out.frame((view, n), i)
                            check()  # a failed write stops the scan now
                            if self.progress:
                                self.progress.pattern_done(view, i)

                        capture_frames(rig, self.sequence, plan.timeouts, on_frame,
                                       latency_s=self.calibration.display_latency_s, out=buffer,
                                       others=other_buffers)
                    else:
                        fused = self._capture_hdr()  # the fused stack is the view's
                        stack = fused.stack
                        if frames_out is not None:
                            frames_out.begin(view, stack)
                        for i in range(len(self.sequence)):
                            if frames_out is not None:
                                frames_out.frame(view, i)
                            if self.progress:
                                self.progress.pattern_done(view, i)
                        check()
                        if writer:
                            pending.append(worker.submit(writer.write_exposure_map, view,
                                                         fused.exposure_index, fused.exposures_us))
                    if frames_out is not None:
                        frames_out.end(view)
                        for n in self.others:
                            frames_out.end((view, n))
                    t_capture = time.perf_counter() - t1
                    timings = {"move_s": t_move, "capture_s": t_capture}
                    pending.append(worker.submit(self._process_view, writer, view, angle, stack,
                                                 timings, views, frames_out, pool, buffer,
                                                 plan.set_of_view(view),
                                                 {n: (other_pools[n], b) for n, b in other_buffers.items()},
                                                 more_views=view != todo[-1]))
                    check()
                for fut in pending:
                    fut.result()
                status = "complete"
            except Terminated as exc:
                status, failure = f"aborted: {exc.signal_name}", exc
                raise
            except (KeyboardInterrupt, ScanAborted) as exc:
                status, failure = "aborted by user", exc
                raise
            except Exception as exc:
                status, failure = f"failed: {exc}", exc
                raise
            finally:
                if frames_out is not None:
                    frames_out.close()  # every frame captured reaches the disk before we leave
                for fut in pending:  # and every view captured is written
                    if not fut.cancelled():
                        try:
                            fut.result()
                        except Exception:  # noqa: BLE001 - the first error is already raised
                            pass
                stage_failure = None
                try:  # the scan stages run on a complete scan only
                    cloud = self.pipeline.merge(list(views.values()), stages=status == "complete")
                except ScannerError as exc:  # e.g. views too far apart to register: kept unregistered
                    stage_failure = exc
                    cloud = self.pipeline.merge(list(views.values()), stages=False)
                merged = {v.index: v for v in self.pipeline.merged_views}
                records = [merged[k].record() for k in sorted(views)]
                summary = self._summary(records, time.perf_counter() - t_start)
                summary.update(self.pipeline.stage_timings)
                if writer and self.pipeline.scan_stages:
                    writer.update_views(records, {**self.pipeline.reports, **(
                        {"stages_failed": str(stage_failure)} if stage_failure else {})})
                encoded = None
                if not self.pipeline.scan_stages and len(cloud):  # views encoded as they came in
                    encoded = [self._encoded.get(k) for k in sorted(views)]
                    encoded = [e if e is not None else ply_records(views[k].in_scan_frame())
                               for e, k in zip(encoded, sorted(views))]
                if writer:
                    try:
                        writer.finish(status, cloud if len(cloud) else None, summary, encoded)
                    except Exception as exc:  # noqa: BLE001 - reported after the scan's own error
                        if failure is None:
                            raise
                        add_note(failure, f"then {exc}")
        if stage_failure is not None:
            raise stage_failure
        mesh = None
        if "mesh" in plan.stages and writer is not None:  # on the session written: scan.ply
            from .mesh_session import mesh_session

            mesh = mesh_session(writer.root)
        appearance = None
        if "brdf" in plan.stages and mesh is not None:  # on the mesh just written
            from .brdf_session import brdf_session

            appearance = brdf_session(writer.root)
        return ScanResult(writer.root if writer else None, records, cloud, status, summary,
                          {k: views[k].cloud for k in sorted(views)}, dict(self.pipeline.reports), mesh,
                          appearance)

    def _begin_set(self, index: int) -> None:
        """Have the object placed for scan set ``index``: by a device that can (the sim),
        else by the user, told through the progress interface."""
        scan_set = self.plan.sets[index]
        placer = self.rig.turntable
        if isinstance(placer, ObjectPlacer):
            placer.begin_set(scan_set.name, scan_set.prompt)
        elif self.progress is not None and hasattr(self.progress, "set_started"):
            self.progress.set_started(scan_set.name, scan_set.prompt)

    def _stack_shape(self) -> tuple[int, ...]:
        w, h = self.rig.camera.size_wh
        return (len(self.sequence), *camera_format(self.rig.camera).shape(h, w))

    def _restore(self, session: SavedSession) -> dict[int, ViewResult]:
        """The views a session finished, from their saved clouds; the frames of a view it
        did not finish are removed, so it is captured afresh. A finished view whose
        frames are damaged (a frames.npy cut short) is refused, naming it."""
        done: dict[int, ViewResult] = {}
        if session.manifest.get("save_frames", True):
            w, h = session.manifest["camera_size_wh"]
            for rec in session.manifest["views"]:
                session.check_frames(rec["index"], (h, w))
                for name in session.other_cameras:
                    session.check_frames(rec["index"], (h, w), camera=name)
        for rec in session.manifest["views"]:
            path = view_dir(session.root, rec["index"]) / "cloud.ply"
            try:
                cloud = read_ply(path)
            except (OSError, ValueError, SessionError) as exc:
                raise SessionError(f"{path}: cannot read the finished view's cloud ({exc}); "
                                   "run 'scanner process' on the session first") from None
            done[rec["index"]] = self.pipeline.restore(
                rec["index"], float(np.radians(rec["angle_deg"])), cloud,
                float(rec.get("coverage", 0.0)), rec.get("timings", {}),
                self.plan.set_of_view(rec["index"]) if rec["index"] < len(self.plan.angles_deg) else 0)
        for view in range(len(self.plan.angles_deg)):
            if view not in done and view_dir(session.root, view).exists():
                try:
                    shutil.rmtree(view_dir(session.root, view))
                except OSError as exc:
                    raise storage_error(exc, view_dir(session.root, view)) from None
        store = session.manifest.get("frame_store")
        if store:  # the counts of the frames just removed go too
            kept = {k: n for k, n in store.get("written", {}).items() if k.isdigit() and int(k) in done}
            session.manifest["frame_store"] = {**store, "written": kept}
            if "written_by_camera" in store:
                session.manifest["frame_store"]["written_by_camera"] = {
                    cam: {k: n for k, n in counts.items() if k.isdigit() and int(k) in done}
                    for cam, counts in store["written_by_camera"].items()}
        return done

    def _capture_hdr(self) -> FusedStack:
        """The view's sequence at each of the plan's exposures, fused (scanner.hdr); the
        camera's exposure is set back afterwards."""
        hdr, camera = self.plan.hdr, self.rig.camera
        if not isinstance(camera, ExposureControl):
            raise DeviceError("scan.hdr: the camera has no exposure control (set_exposure); "
                              "remove the hdr section or use a camera that has one")
        white = self.codec.reference_index("white", self.projector_size)
        if white is None:
            raise ConfigError(f"scan.hdr: the {self.codec.name} codec projects no fully lit "
                              "pattern to judge saturation by")
        before = self.calibration.camera_exposure_us or getattr(camera, "exposure_us", None)
        stacks = []
        try:  # the longest exposure first: it has the most signal to catch stale frames by
            for exposure in reversed(hdr.exposures_us):
                camera.set_exposure(exposure)
                stacks.insert(0, capture_frames(self.rig, self.sequence, self.plan.timeouts,
                                                latency_s=self.calibration.display_latency_s,
                                                check_stale=not stacks))
        finally:
            if before is not None:
                camera.set_exposure(before)
        return fuse_exposures(stacks, hdr.exposures_us, white, hdr.saturation_fraction)

    @staticmethod
    def _raise_finished(pending: list[Future]) -> None:
        """Re-raise a worker's error here, and forget the work that went well."""
        for fut in [f for f in pending if f.done()]:
            if fut.exception() is not None:
                raise fut.exception()
            pending.remove(fut)

    def _process_view(self, writer: SessionWriter | None, view: int, angle: float, stack: CaptureStack,
                      timings: dict, views: dict, frames_out: FrameWriter | None,
                      pool: StackPool | None, buffer: np.ndarray | None, set_index: int = 0,
                      others: dict[str, tuple[StackPool, np.ndarray]] | None = None,
                      more_views: bool = True) -> None:
        """Decode and triangulate a captured view, then record it once its frames are on
        disk too (a view the manifest lists is whole); its stack goes back to the pool.
        ``others``: a stereo rig's other camera's stack (and its pool), by name;
        ``more_views``: a view is still to be captured after this one."""
        others = others or {}
        try:
            try:
                if self.stereo is not None:
                    stacks = [stack] + [CaptureStack(b, self.sequence.names) for _, b in others.values()]
                    result = self.pipeline.decode_stereo_view(view, angle, self.codec, stacks,
                                                              self.projector_size, self.stereo,
                                                              timings, set_index=set_index)
                else:
                    result = self.pipeline.decode_view(view, angle, self.codec, stack, self.projector_size,
                                                       timings, set_index=set_index, more_views=more_views)
            except SceneMotionError as exc:  # no cloud for the view; its frames stay on disk
                if writer is not None and frames_out is not None:
                    add_note(exc, f"frames kept in {view_dir(writer.root, view)}; "
                                  "'scanner capture --resume' scans the view again")
                raise
            t1 = time.perf_counter()
            if frames_out is not None:
                frames_out.wait(view)
                for n in others:
                    frames_out.wait((view, n))
            result.timings["frames_wait_s"] = time.perf_counter() - t1
            t1 = time.perf_counter()
            record = result.record()
            if writer:
                writer.write_view(view, result.cloud, record, result.camera_shape,
                                  None if result.albedo is None else result.albedo.image)
            # the manifest holds this record: the write time reaches disk with the next save
            record["timings"]["write_s"] = result.timings["write_s"] = time.perf_counter() - t1
            views[view] = result
            if writer and not self.pipeline.scan_stages:  # its part of scan.ply, in the scan frame
                self._encoded[view] = ply_records(result.in_scan_frame())
            if self.progress:
                self.progress.view_done(result.record())
        finally:
            if frames_out is not None:
                frames_out.wait(view, raise_error=False)  # the writer reads the stack until then
                for n in others:
                    frames_out.wait((view, n), raise_error=False)
            if pool is not None and buffer is not None:
                pool.give_back(buffer)
            for other_pool, other_buffer in others.values():
                other_pool.give_back(other_buffer)

    @staticmethod
    def _summary(records: list[dict], total_s: float) -> dict:
        stages = ["move_s", "capture_s", "decode_s", "triangulate_s", "normals_s", "write_s"]
        sums = {s: float(sum(r["timings"].get(s, 0.0) for r in records)) for s in stages}
        return {"views": len(records), "points": int(sum(r["points"] for r in records)),
                "total_s": total_s, **sums}
