"""The stages of a scan after decoding, one chain for live capture (``scanner capture``)
and offline processing (``scanner process``):

    per view:        triangulate -> normals -> frame (camera frame at this view -> scan frame)
    after all views: scan stages (registration will refine each view's frame) -> merge

A stage is a small callable with a ``name``; registration, meshing and export plug in as
further stages without either workflow changing. Each stage's time is recorded."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from .appearance.view_albedo import AlbedoStep, ViewAlbedo
from .calibration.model import Calibration
from .codecs.base import Codec, with_projector_size
from .config import TriangulationConfig
from .errors import SceneMotionError
from . import point_buffers
from .stereo import StereoPair, triangulate_stereo
from .geometry import invert_transform, make_transform, rotation_about_axis
from .triangulation import Triangulator, organized_normals, triangulate
from .types import CaptureStack, CorrespondenceMap, PointCloud


def table_from_camera(calibration: Calibration, angle_rad: float) -> np.ndarray:
    """4x4 map from the camera frame at turntable ``angle_rad`` into the turntable frame.

    The turntable frame has its origin on the axis, z along the axis and x along the
    camera's x axis made orthogonal to it; it turns with the table (angle 0 = view 0)."""
    ax = calibration.turntable
    if ax is None:
        return np.eye(4)
    a = np.asarray(ax.direction, np.float64)
    a /= np.linalg.norm(a)
    c = np.asarray(ax.point_mm, np.float64)
    x = np.array([1.0, 0.0, 0.0]) - a[0] * a
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - a[1] * a
    x /= np.linalg.norm(x)
    cam_from_table0 = make_transform(np.stack([x, np.cross(a, x), a], axis=1), c)
    undo = rotation_about_axis(a, -angle_rad)
    cam0_from_cam = make_transform(undo, c - undo @ c)
    return invert_transform(cam_from_table0) @ cam0_from_cam


@dataclass(frozen=True)
class ViewResult:
    """One view after the view stages: its cloud in the camera frame of that view, and
    the transform into the scan's common frame (the turntable frame, when there is one)."""

    index: int
    angle_rad: float
    cloud: PointCloud
    coverage: float
    scan_from_view: np.ndarray = field(default_factory=lambda: np.eye(4))
    timings: dict[str, float] = field(default_factory=dict)
    camera_shape: tuple[int, int] | None = None  # the pixel grid cloud.pixels index (rows, cols)
    set_index: int = 0  # the scan set (how the object lay: upright, turned over)
    albedo: ViewAlbedo | None = None  # with the scan plan's colour: albedo (AlbedoStep)

    def in_scan_frame(self) -> PointCloud:
        if np.array_equal(self.scan_from_view, np.eye(4)):
            return self.cloud
        return self.cloud.transformed(self.scan_from_view)

    def record(self) -> dict:
        """What session.json keeps of the view."""
        out = {"index": self.index, "angle_deg": float(np.degrees(self.angle_rad)),
               "points": len(self.cloud), "coverage": self.coverage, "timings": dict(self.timings),
               "set": self.set_index,
               "scan_from_view": [[float(x) for x in row] for row in self.scan_from_view]}
        if self.albedo is not None:
            out["albedo"] = dict(self.albedo.stats)
        return out


class ViewStage(Protocol):
    """A step applied to each view in turn. ``corr`` is None where the view was decoded
    and triangulated in one pass (``ScanPipeline.decode_view``): a stage that needs the
    map sets ``uses_map = True`` (stages without the attribute are taken to need it), and
    a view decoded so is then decoded the two-step way."""

    name: str

    def __call__(self, view: ViewResult, corr: CorrespondenceMap) -> ViewResult: ...


class ScanStage(Protocol):
    """A step applied to all views together once they are in (e.g. registration)."""

    name: str

    def __call__(self, views: list[ViewResult]) -> list[ViewResult]: ...


@dataclass(frozen=True)
class Triangulate:
    """Camera pixels and their projector coordinates -> points in the camera frame (mm)."""

    calibration: Calibration
    config: TriangulationConfig
    name: str = "triangulate"
    uses_map = True

    def triangulator(self) -> Triangulator:
        """The triangulator this stage runs (ray tables shared through their cache)."""
        return Triangulator(self.calibration, self.config.method, self.config.max_gap_mm)

    def __call__(self, view: ViewResult, corr: CorrespondenceMap) -> ViewResult:
        cloud = triangulate(corr, self.calibration, self.config.method, self.config.max_gap_mm)
        return replace(view, cloud=cloud)


@dataclass(frozen=True)
class Normals:
    """Unit normals from the pixel grid's neighbours, oriented toward the camera."""

    name: str = "normals"
    uses_map = False  # the pixel grid's shape is the view's

    def __call__(self, view: ViewResult, corr: CorrespondenceMap | None) -> ViewResult:
        cloud = view.cloud
        if len(cloud):
            shape = view.camera_shape if view.camera_shape is not None else corr.shape
            cloud = replace(cloud, normals=organized_normals(cloud, shape))
        return replace(view, cloud=cloud)


@dataclass(frozen=True)
class TurntableFrame:
    """The view's transform into the turntable frame, from the calibrated axis and the
    angle the table reached (identity without a turntable)."""

    calibration: Calibration
    name: str = "frame"
    uses_map = False

    def __call__(self, view: ViewResult, corr: CorrespondenceMap | None) -> ViewResult:
        if self.calibration.turntable is None:
            return view
        return replace(view, scan_from_view=table_from_camera(self.calibration, view.angle_rad))


STAGE_TIMING_KEYS = {"triangulate": "triangulate_s", "normals": "normals_s", "frame": "frame_s"}


class ScanPipeline:
    """The stage chain of one scan; ``capture`` and ``process`` both run exactly this."""

    def __init__(self, view_stages: list[ViewStage], scan_stages: list[ScanStage] | None = None,
                 albedo: AlbedoStep | None = None) -> None:
        self.view_stages = list(view_stages)
        self.scan_stages = list(scan_stages or [])
        self.albedo = albedo  # run by decode_view (it needs the frames), after the view stages

    @classmethod
    def for_scan(cls, calibration: Calibration, triangulation: TriangulationConfig,
                 scan_stages: list[ScanStage] | None = None,
                 albedo: AlbedoStep | None = None) -> "ScanPipeline":
        """The chain a scan plan asks for (its scan stages: scanner.scan_stages; its
        albedo step where the plan's colour is albedo: scanner.scan_stages.albedo_step)."""
        stages: list[ViewStage] = [Triangulate(calibration, triangulation)]
        if triangulation.normals:
            stages.append(Normals())
        stages.append(TurntableFrame(calibration))
        return cls(stages, scan_stages, albedo)

    def view(self, index: int, angle_rad: float, corr: CorrespondenceMap,
             timings: dict[str, float] | None = None, set_index: int = 0) -> ViewResult:
        """Run every view stage on one decoded view."""
        result = ViewResult(index, float(angle_rad), PointCloud(np.zeros((0, 3), np.float32)),
                            corr.coverage, timings=dict(timings or {}), camera_shape=corr.shape,
                            set_index=set_index)
        return self._run(result, corr, self.view_stages)

    def _run(self, result: ViewResult, corr: CorrespondenceMap | None,
             stages: list[ViewStage]) -> ViewResult:
        for stage in stages:
            t0 = time.perf_counter()
            result = stage(result, corr)
            key = STAGE_TIMING_KEYS.get(stage.name, f"{stage.name}_s")
            result.timings[key] = result.timings.get(key, 0.0) + time.perf_counter() - t0
        return result

    def fused_triangulator(self) -> Triangulator | None:
        """The triangulator of a chain whose first stage triangulates and whose others
        need no correspondence map: such views may be decoded and triangulated in one
        pass (``Codec.decode_points``). None for any other chain."""
        if not self.view_stages or not isinstance(self.view_stages[0], Triangulate):
            return None
        if any(getattr(stage, "uses_map", True) for stage in self.view_stages[1:]):
            return None
        return self.view_stages[0].triangulator()

    def decode_view(self, index: int, angle_rad: float, codec: Codec, stack: CaptureStack,
                    projector_size_wh: tuple[int, int],
                    timings: dict[str, float] | None = None, set_index: int = 0,
                    more_views: bool = True) -> ViewResult:
        """Decode one view's frame stack with ``codec`` and run every view stage on it:
        what ``scanner process`` calls. Where the codec has a one-pass decode and
        triangulation for this chain's method (``Codec.decode_points``: plain Gray code,
        either method), that replaces decoding and the triangulate stage; the timings then
        hold its seconds as ``fused_s``, and as ``decode_s`` (decoding and triangulation
        together) with ``triangulate_s`` 0, so decode_s + triangulate_s is the same sum
        either way. Otherwise the codec decodes and every stage runs on the map. After a
        one-pass view, the next view's output arrays are mapped in a background thread
        (``scanner.point_buffers``: off the next pass's path, while its frames come in),
        unless ``more_views`` is False (the scan's last view: none would use them).

        First the codec's still-scene test (``Codec.stillness``, its seconds as
        ``stillness_s``): a view whose frames show the scene moving is refused with
        SceneMotionError, before anything is decoded."""
        timings = dict(timings or {})
        timings.pop("fused_s", None)  # a record of an earlier run's path
        timings.pop("stillness_s", None)
        t0 = time.perf_counter()
        still = codec.stillness(stack, projector_size_wh)
        if still is not None:
            timings["stillness_s"] = time.perf_counter() - t0
            if still.moved:
                raise SceneMotionError(still.message(index, codec.name))
        t0 = time.perf_counter()
        triangulator = self.fused_triangulator()
        done = None if triangulator is None else codec.decode_points(stack, projector_size_wh,
                                                                     triangulator)
        if done is not None:
            seconds = time.perf_counter() - t0
            result = ViewResult(index, float(angle_rad), done.cloud, done.coverage,
                                camera_shape=done.shape, timings={
                                    **timings, "fused_s": seconds, "decode_s": seconds,
                                    "triangulate_s": 0.0}, set_index=set_index)
            result = self._run(result, None, self.view_stages[1:])
        else:
            corr = with_projector_size(codec.decode(stack, projector_size_wh), projector_size_wh)
            result = self.view(index, angle_rad, corr,
                               {**timings, "decode_s": time.perf_counter() - t0}, set_index)
        if self.albedo is not None:  # from the frames and the camera-frame points
            t0 = time.perf_counter()
            albedo, cloud = self.albedo(result.cloud, result.camera_shape, stack, codec,
                                        projector_size_wh)
            result = replace(result, cloud=cloud, albedo=albedo)
            result.timings["albedo_s"] = time.perf_counter() - t0
        if done is not None and more_views:  # the next view's, mapped while its frames come in
            point_buffers.POOL.prepare(stack.shape[0] * stack.shape[1])
        return result

    def decode_stereo_view(self, index: int, angle_rad: float, codec: Codec,
                           stacks: list[CaptureStack], projector_size_wh: tuple[int, int],
                           pair: StereoPair, timings: dict[str, float] | None = None,
                           set_index: int = 0) -> ViewResult:
        """A two-camera view: each camera's stack (the reference camera's first) passes
        the codec's still-scene test and is decoded; the cameras are matched through
        their codes and their rays intersected (scanner.stereo, the triangulate stage's
        ``max_gap_mm``: camera ray to camera ray); the view stages after triangulation
        run as for one camera. The projector's calibration is not used."""
        timings = {k: v for k, v in (timings or {}).items() if k not in ("fused_s", "stillness_s")}
        t0 = time.perf_counter()
        for stack in stacks:
            still = codec.stillness(stack, projector_size_wh)
            if still is not None and still.moved:
                raise SceneMotionError(still.message(index, codec.name))
        timings["stillness_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        corrs = [with_projector_size(codec.decode(s, projector_size_wh), projector_size_wh)
                 for s in stacks]
        timings["decode_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        first = self.view_stages[0] if self.view_stages else None
        gap = first.config.max_gap_mm if isinstance(first, Triangulate) else TriangulationConfig().max_gap_mm
        cloud = triangulate_stereo(corrs[0], corrs[1], pair, gap)
        timings["triangulate_s"] = time.perf_counter() - t0
        result = ViewResult(index, float(angle_rad), cloud, corrs[0].coverage, timings=timings,
                            camera_shape=corrs[0].shape, set_index=set_index)
        rest = self.view_stages[1:] if isinstance(first, Triangulate) else self.view_stages
        return self._run(result, corrs[0], rest)

    def restore(self, index: int, angle_rad: float, cloud: PointCloud, coverage: float,
                timings: dict[str, float] | None = None, set_index: int = 0) -> ViewResult:
        """A view finished earlier (a resumed scan), from its saved camera-frame cloud,
        with this chain's transform into the scan frame."""
        result = ViewResult(index, float(angle_rad), cloud, coverage, timings=dict(timings or {}),
                            set_index=set_index)
        for stage in self.view_stages:
            if isinstance(stage, TurntableFrame):
                result = stage(result, None)
        return result

    def merge(self, views: list[ViewResult], stages: bool = True) -> PointCloud:
        """Run the scan stages (unless ``stages`` is False: a scan that stopped early),
        then put every view's cloud into the scan frame, in view order. The views as the
        stages left them are kept in ``merged_views``, each stage's report (a stage's
        ``report`` attribute, a JSON-ready dict) in ``reports`` by stage name, and each
        stage's time in ``stage_timings``."""
        point_buffers.POOL.release()  # the scan's views are decoded: no next view's outputs
        views = sorted(views, key=lambda v: v.index)
        self.reports: dict[str, dict] = {}
        self.stage_timings: dict[str, float] = {}
        for stage in self.scan_stages if stages else []:
            t0 = time.perf_counter()
            views = stage(views)
            self.stage_timings[f"{stage.name}_s"] = time.perf_counter() - t0
            report = getattr(stage, "report", None)
            if report is not None:
                self.reports[stage.name] = report
        self.merged_views = views
        return PointCloud.concatenate([v.in_scan_frame() for v in views])
