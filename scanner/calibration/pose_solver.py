"""The camera and projector solves from detected board poses, with their outlier
handling, quality gates, report figures and the lines that say what was found: one
implementation for the live wizard and for calibration from image or capture folders."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from ..types import CorrespondenceMap
from . import report
from .detection import BoardDetection
from .model import LensParams, RigidTransform, StepRecord
from .solve import CAMERA_GATE, PROJECTOR_GATE, LensCalibration, calibrate_lens, calibrate_stereo, projector_samples


def now() -> str:
    """A step record's date: UTC, to the second."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def intrinsics_text(lens: LensParams) -> str:
    return (f"fx {lens.fx:.1f} fy {lens.fy:.1f} cx {lens.cx:.1f} cy {lens.cy:.1f} px, "
            f"dist {np.round(lens.dist, 4).tolist()}")


def moved_beyond_uncertainty(before: LensCalibration, after: LensParams) -> list[str]:
    """The intrinsics (fx fy cx cy) that the joint refinement moved by more than their
    standard deviation in the lens-only fit, each as "cx 589.6 -> 598.8 (+9.2, +-3.1)"."""
    out = []
    for name in ("fx", "fy", "cx", "cy"):
        a, b, sd = getattr(before.lens, name), getattr(after, name), before.std.get(name)
        if sd is not None and abs(b - a) > sd:
            out.append(f"{name} {a:.1f} -> {b:.1f} ({b - a:+.1f}, +-{sd:.1f})")
    return out


class PoseSolver:
    """Solves the camera (``solve_camera``) and then the projector with the extrinsics
    (``solve_projector``) from board poses of a ``size_wh`` camera, writing the report
    figures into ``out_dir`` and saying what it found through ``say``. What it finds is
    left in ``camera``, ``projector``, ``proj_from_cam``, ``errors`` and ``records``."""

    def __init__(self, size_wh: tuple[int, int], out_dir: Path, say: Callable[[str], None],
                 camera: LensParams | None = None) -> None:
        self.size_wh = tuple(size_wh)
        self.out = Path(out_dir)
        self.say = say
        self.camera: LensParams | None = camera  # an earlier calibration's, until solved
        self.projector: LensParams | None = None
        self.proj_from_cam: RigidTransform | None = None
        self.camera_result: LensCalibration | None = None
        self.projector_result: LensCalibration | None = None
        self.detections: list[BoardDetection] = []
        self.errors: dict[str, float] = {}
        self.records: dict[str, StepRecord] = {}

    def solve_camera(self, detections: list[BoardDetection], then_projector: bool = False) -> LensCalibration:
        cam = calibrate_lens([d.object_points for d in detections], [d.image_points for d in detections],
                             self.size_wh, gate=CAMERA_GATE, what="camera")
        if cam.dropped_corners:
            self.say("camera: left out corners found far from where the fit puts them: " + ", ".join(
                f"{n} in pose {v}" for v, n in cam.dropped_corners.items()))
        dropped = sorted(set(range(len(detections))) - set(cam.used_views))
        if dropped:
            self.say(f"camera: left out pose(s) {dropped}: their error is far above the others'")
        self.camera = cam.lens
        self.camera_result = cam
        self.detections = detections
        self.errors["camera_rms_px"] = cam.rms_px
        self.records["camera"] = StepRecord(date=now(), images=len(detections),
                                            errors={"rms_px": cam.rms_px,
                                                    "max_view_px": max(cam.view_errors_px)})
        cov = report.coverage(self.out / "coverage.png", self.size_wh,
                              [detections[i].image_points for i in cam.used_views])
        found = f"RMS {cam.rms_px:.3f} px, coverage {100 * cov:.0f} %"
        if then_projector:  # what is saved comes after the joint refinement: said there
            self.say(f"camera: {len(cam.used_views)} poses, {found}")
        else:
            self.say(f"camera: {intrinsics_text(cam.lens)}, {found}")
            report.residual_bars(self.out / "residuals.png", {"camera": cam.view_errors_px})
            self._residual_vectors()
        return cam

    def _residual_vectors(self) -> None:
        cam = self.camera_result
        lens = cam.lens.lens()  # the camera-only fit, with its own board poses
        projected = [cv2.projectPoints(self.detections[v].object_points, cam.rvecs[k], cam.tvecs[k],
                                       lens.K, lens.dist)[0] for k, v in enumerate(cam.used_views)]
        report.residual_vectors(self.out / "residual-vectors.png", self.size_wh,
                                [self.detections[v].image_points for v in cam.used_views], projected)

    def solve_projector(self, detections: list[BoardDetection], corrs: list[CorrespondenceMap],
                        psize: tuple[int, int]) -> None:
        cam = self.camera_result
        if cam is None:  # camera from an earlier calibration: find each board pose
            lens = self.camera.lens()
            poses = [cv2.solvePnP(d.object_points, d.image_points, lens.K, lens.dist)[1:] for d in detections]
            views = list(range(len(detections)))
        else:
            poses = list(zip(cam.rvecs, cam.tvecs))
            views = cam.used_views
        samples = [projector_samples(corrs[v], detections[v], self.camera, poses[k][0], poses[k][1], psize)
                   for k, v in enumerate(views)]
        proj = calibrate_lens([s.board_points for s in samples], [s.projector_pixels for s in samples],
                              psize, fix_k3=True, gate=PROJECTOR_GATE, what="projector")
        self.projector_result = proj
        used = [samples[i] for i in proj.used_views]
        stereo = calibrate_stereo(used, self.camera, proj.lens)
        self.camera, self.projector, self.proj_from_cam = stereo.camera, stereo.projector, stereo.proj_from_cam
        self.errors.update(projector_rms_px=proj.rms_px, stereo_rms_px=stereo.rms_px)
        self.records["projector"] = StepRecord(date=now(), images=len(used),
                                               errors={"rms_px": proj.rms_px, "stereo_rms_px": stereo.rms_px})
        series = {"projector": proj.view_errors_px}
        if cam is not None:
            series = {"camera": cam.view_errors_px, **series}
        report.residual_bars(self.out / "residuals.png", series)
        if cam is not None:
            self._residual_vectors()
        t = stereo.proj_from_cam.translation_mm
        # what is saved: both lenses as the joint refinement left them
        self.say(f"camera: {intrinsics_text(stereo.camera)} (saved, refined jointly with the projector)")
        self.say(f"projector: {intrinsics_text(stereo.projector)} (saved), RMS {proj.rms_px:.3f} px alone; "
                 f"camera to projector T ({t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f}) mm, stereo RMS "
                 f"{stereo.rms_px:.3f} px")
        for who, alone, refined in (("camera", cam, stereo.camera), ("projector", proj, stereo.projector)):
            moved = moved_beyond_uncertainty(alone, refined) if alone is not None else []
            if moved:
                self.say(f"{who}: the joint refinement moved {', '.join(moved)}: more than the "
                         "lens-only fit's uncertainty (1 sigma); add poses that tilt the board and "
                         "cover the image to pin them down")
