"""The calibration wizard: exposure, display latency, projector response (gamma), camera,
projector (with the camera-projector extrinsics), turntable axis, and a validation scan
of a known artefact; and, as a second model, Salvi et al. (1998) on a two-plane object.
Each step says what it found; every pose it captures is written to the calibration
folder at once, so a failure later keeps what was captured. The result is a Calibration
file (schema version, provenance) that a rig file refers to.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import cv2
import numpy as np

from ..codecs.base import make_codec
from ..config import RigConfig, TimeoutConfig
from ..controller import apply_exposure, camera_format, capture_frames
from ..sync import capture_sequence
from ..errors import CalibrationError
from ..protocols import ResponseCompensation
from ..rig import build_rig
from ..types import CaptureStack, PatternSequence
from . import report
from .boards import Board
from .detection import BoardDetection, detect_board
from .model import Calibration, CameraCalibration, LensParams, RigidTransform, StepRecord, TurntableAxis
from .opencv_io import export_opencv
from .response import DEFAULT_LEVELS, fit_response, grey_patterns
from .pose_solver import PoseSolver, moved_beyond_uncertainty, now as _now  # noqa: F401 (re-exported)
from .solve import calibrate_lens, projector_samples
from .station import STEPS, PoseAdvice, Station
from .turntable_axis import fit_axis

if TYPE_CHECKING:
    from ..validation import ArtefactConfig

GOOD_POSES = 6  # with every ninth of the image covered and the error below GOOD_RMS_PX
GOOD_RMS_PX = 0.5


def _no_advice() -> PoseAdvice:
    return PoseAdvice("")


def _no_pose(step: str) -> CalibrationError:
    """A station that ended a step without placing anything: nothing to compute from."""
    return CalibrationError(f"{step}: the station gave no pose, so nothing was captured: place the "
                            "board (or card, or artefact) when asked and confirm")


class CalibrationWizard:
    """Runs calibration steps on a rig; ``previous`` supplies what a step does not redo."""

    def __init__(
        self,
        config: RigConfig,
        board: Board,
        station: Station,
        out_dir: str | Path,
        previous: Calibration | None = None,
        say: Callable[[str], None] = print,
        artefact: ArtefactConfig | None = None,
        preview: Callable[[np.ndarray], None] | None = None,
    ) -> None:
        self.config = config
        self.preview = preview  # shows each pose's preview image (a window), besides the file
        self.artefact = artefact
        self.board = board
        self.station = station
        self.out = Path(out_dir)
        self.say = say
        self.camera: LensParams | None = previous.camera if previous else None
        self.projector: LensParams | None = previous.projector if previous else None
        self.proj_from_cam: RigidTransform | None = previous.proj_from_cam if previous else None
        self.turntable: TurntableAxis | None = previous.turntable if previous else None
        self.gamma: float | None = previous.projector_gamma if previous else None
        self.exposure: float | None = previous.camera_exposure_us if previous else None
        self.gain: float | None = previous.camera_gain if previous else None
        self.latency: float = previous.display_latency_s if previous else 0.0
        self.records: dict[str, StepRecord] = dict(previous.steps) if previous else {}
        self.errors: dict[str, float] = dict(previous.errors) if previous else {}
        self.timeouts: TimeoutConfig = config.scan.timeouts
        # a stereo rig's other cameras: lens and pose from the reference (the stereo step)
        self.others: dict[str, CameraCalibration] = {
            n: c for n, c in (previous.cameras.items() if previous else []) if n != config.camera_name
            and n in config.cameras}
        self._corners: list[np.ndarray] = []
        self._rms_so_far: float | None = None

    # ------------------------------------------------------------------ driver
    def run(self, steps: list[str]) -> Calibration:
        unknown = [s for s in steps if s not in STEPS]
        if unknown:
            raise CalibrationError(f"unknown step {unknown[0]!r}; steps are {', '.join(STEPS)}")
        (self.out / "poses").mkdir(parents=True, exist_ok=True)
        order = [s for s in STEPS if s in steps]
        if "projector" in order and "camera" not in order and self.camera is None:
            raise CalibrationError("the projector step needs a camera calibration: run the camera "
                                   "step too (or give --from with an earlier calibration)")
        if "exposure" in order:
            self.step_exposure()
        if "latency" in order:
            self.step_latency()
        if "response" in order:
            self.step_response()
        if "camera" in order or "projector" in order:
            self.step_camera_projector(camera="camera" in order, projector="projector" in order)
        if "stereo" in order and len(self.config.cameras) > 1:  # a one-camera rig has no pair
            self.step_stereo()
        if "turntable" in order:
            if self.config.turntable is None:
                self.say("turntable: the rig has no turntable; step skipped")
            else:
                self.step_turntable()
        if "validate" in order:
            if self.artefact is None:
                self.say("validate: no artefact file given (--artefact); step skipped")
            else:
                self.step_validate()
        return self.result()

    def calibration(self) -> Calibration:
        """The calibration as it stands."""
        stereo = len(self.config.cameras) > 1
        if self.camera is None or (not stereo and (self.projector is None or self.proj_from_cam is None)):
            raise CalibrationError("camera and projector are not calibrated yet: run the camera "
                                   "and projector steps")
        if stereo and any(n not in self.others for n in list(self.config.cameras)[1:]):
            raise CalibrationError("the stereo rig's second camera is not calibrated yet: run the "
                                   "stereo step (with the camera step, or --from an earlier calibration)")
        camera = CameraCalibration(lens=self.camera, proj_from_cam=self.proj_from_cam,
                                   exposure_us=self.exposure, gain=self.gain)
        cameras = {self.config.camera_name: camera, **self.others}
        return Calibration(cameras=cameras, projector=self.projector if self.proj_from_cam else None,
                           turntable=self.turntable, projector_gamma=self.gamma,
                           display_latency_s=self.latency,
                           source=f"scanner calibrate ({self.config.name})", errors=self.errors,
                           steps=self.records)

    def result(self) -> Calibration:
        cal = self.calibration()
        cal.save(self.out / "calibration.yaml")
        export_opencv(cal, self.out / "opencv.yaml")
        return cal

    # ------------------------------------------------------------------ steps
    def step_exposure(self) -> None:
        from ..protocols import ExposureControl, GainControl
        from .exposure import choose_exposure

        cfg = self.station.config_for("response")
        with build_rig(cfg) as rig:
            if not isinstance(rig.camera, ExposureControl):
                self.say("exposure: this camera has no exposure control; set it in the rig file")
                return
            seq = PatternSequence(grey_patterns(rig.projector.size_wh, (255, 0)), ("white", "black"))
            rig.projector.load(capture_sequence(seq))
            start = getattr(cfg.camera, "exposure_us", None) or 10000.0

            def capture(exposure_us: float):
                rig.camera.set_exposure(exposure_us)
                stack = self._capture(rig, seq)
                return stack.frames[0], stack.frames[1]

            gains = isinstance(rig.camera, GainControl)
            if not gains:
                self.say("exposure: this camera has no gain control the wizard can use; its gain "
                         "stays as the rig file sets it")
            res = None
            for _ in self.station.poses("response", rig, _no_advice):
                res = choose_exposure(capture, start,
                                      max_exposure_us=getattr(rig.camera, "max_exposure_us", None),
                                      set_gain=rig.camera.set_gain if gains else None,
                                      max_gain=rig.camera.max_gain if gains else 1.0,
                                      start_gain=self.gain or 1.0)  # a rerun starts where it was
            if res is None:
                raise _no_pose("exposure")
        self.exposure = res.exposure_us
        self.gain = res.gain if gains else None
        self.records["exposure"] = StepRecord(
            date=_now(), images=2 * res.tries, errors={"saturated_fraction": res.saturated},
            notes=f"gain {res.gain:.2f}, brightest {res.bright_dn:.0f}, contrast {res.contrast_dn:.0f}")
        self.say(f"exposure: {res.exposure_us:.0f} us, gain {res.gain:.2f} (brightest lit pixels "
                 f"{res.bright_dn:.0f}, {100 * res.saturated:.2f} % saturated, white - black "
                 f"{res.contrast_dn:.0f} grey levels)")

    def step_latency(self) -> None:
        from .latency import exposure_warning, measure_latency

        cfg = self.station.config_for("response")
        with build_rig(cfg) as rig:
            self._set_exposure(rig)
            res = None
            for _ in self.station.poses("response", rig, _no_advice):
                res = measure_latency(rig, self.timeouts)
            if res is None:
                raise _no_pose("latency")
        self.latency = res.safe_wait_s
        self.records["latency"] = StepRecord(date=_now(), images=0, errors={"latency_s": res.latency_s},
                                             notes=f"samples {[round(s, 4) for s in res.samples_s]}")
        self.say(f"latency: the camera sees a new pattern {1e3 * res.latency_s:.1f} ms after the swap; "
                 f"scans wait {1e3 * res.safe_wait_s:.1f} ms")
        exposure = (self.exposure or getattr(cfg.camera, "exposure_us", None) or 0) * 1e-6
        warning = exposure_warning(exposure, getattr(cfg.projector, "frame_period_s", None))
        if warning:
            self.say(f"latency: warning: {warning}")

    def _capture(self, rig, seq: PatternSequence) -> CaptureStack:
        """The frames of ``seq`` as 8-bit luminance: calibration works on grey images
        whatever the camera's depth and channels."""
        return capture_frames(rig, seq, self.timeouts, latency_s=self.latency).grey8()

    def _set_exposure(self, rig) -> None:
        """Later steps capture at the chosen exposure and gain."""
        apply_exposure(rig.camera, self.exposure, self.gain)

    def step_response(self) -> None:
        cfg = self.station.config_for("response")
        with build_rig(cfg) as rig:
            self._set_exposure(rig)
            if isinstance(rig.projector, ResponseCompensation):
                rig.projector.set_gamma(None)  # measure the raw response, not a compensated one
            seq = PatternSequence(grey_patterns(rig.projector.size_wh, DEFAULT_LEVELS),
                                  tuple(f"grey-{g:03d}" for g in DEFAULT_LEVELS))
            rig.projector.load(capture_sequence(seq))
            stack = None
            for _ in self.station.poses("response", rig, _no_advice):
                stack = self._capture(rig, seq)
            if stack is None:
                raise _no_pose("response")
        for name, frame in zip(stack.pattern_names, stack.frames):
            cv2.imwrite(str(self.out / "poses" / f"response-{name}.png"), frame)
        resp = fit_response(stack.frames, DEFAULT_LEVELS)
        self.gamma = resp.gamma
        self.errors["response_fit_rms"] = resp.rms
        self.records["response"] = StepRecord(date=_now(), images=len(stack.frames),
                                              errors={"fit_rms": resp.rms})
        self.say(f"response: projector gamma {resp.gamma:.3f} (fit RMS {resp.rms:.4f})")

    def _hint(self) -> PoseAdvice:
        """Which pose to add next, from the image coverage and the tilts so far, and
        whether coverage, poses and error are good enough to stop."""
        w, h = self.config_size()
        if not self._corners:
            return PoseAdvice("hold the board facing the camera, filling most of the image.")
        cells = report.covered_cells(self._corners, (w, h))  # thirds of the image
        names = [["top left", "top", "top right"], ["left", "centre", "right"],
                 ["bottom left", "bottom", "bottom right"]]
        empty = [names[r][c] for r in range(3) for c in range(3) if not cells[r, c]]
        n = len(self._corners)
        if empty:
            return PoseAdvice(f"move the board toward the {empty[0]} of the image ({n} poses so far).")
        if n < GOOD_POSES:
            return PoseAdvice(["tilt the board about 30 degrees to the left.",
                               "tilt it about 30 degrees to the right.", "tilt its top toward the camera.",
                               "tilt its bottom toward the camera.", "turn it in its plane by about 20 degrees.",
                               "hold it a little closer."][n % 6])
        if self._rms_so_far is not None and self._rms_so_far > GOOD_RMS_PX:
            return PoseAdvice(f"the error is still {self._rms_so_far:.2f} px: add poses, or check the "
                              "board is flat and in focus.")
        return PoseAdvice("coverage, poses and error are good enough.", enough=True)

    def _show(self, image: np.ndarray) -> None:
        if self.preview is not None:
            self.preview(image)

    def config_size(self) -> tuple[int, int]:
        from ..memory_budget import section_size_wh

        return section_size_wh(self.config.camera)

    def step_camera_projector(self, camera: bool, projector: bool) -> None:
        cfg = self.station.config_for("camera")
        codec = make_codec(cfg.scan.codec)
        if projector and not codec.config.dense:
            raise CalibrationError(f"projector step: the {codec.name} codec codes only some pixels "
                                   "(slits, boundaries); calibrating a projector needs a code of every "
                                   "lit pixel: run this step with a Gray code or phase-shift rig, e.g. "
                                   "--rig sim-rig or a copy of the rig with another scan.codec")
        if projector and getattr(codec.config, "rows", True) is False:
            raise CalibrationError(f"projector step: the {codec.name} codec codes projector columns "
                                   "only; calibrating a projector needs rows too (set scan.codec.rows: "
                                   "true for this step, e.g. with --rig sim-rig or a copy of the rig)")
        detections: list[BoardDetection] = []
        corrs = []
        with build_rig(cfg) as rig:
            self._set_exposure(rig)
            psize = tuple(rig.projector.size_wh)
            seq, white_index, code = self._sequence_with_white(codec if projector else None, psize)
            rig.projector.load(capture_sequence(seq))
            for n, _ in enumerate(self.station.poses("camera", rig, self._hint)):
                full = self._capture(rig, seq)
                white = full.frames[white_index]
                stack = CaptureStack(full.frames[code], full.pattern_names[code])  # the codec's own
                cv2.imwrite(str(self.out / "poses" / f"pose-{n:02d}-white.png"), white)
                preview = self.out / "poses" / f"pose-{n:02d}-preview.png"
                try:
                    det = detect_board(white, self.board)
                except CalibrationError as exc:
                    self._show(report.pose_preview(preview, white, None, self.board.inner_corners,
                                                   self._corners, f"pose {n}: no board found"))
                    self.say(f"pose {n}: {exc} (image kept as poses/pose-{n:02d}-white.png)")
                    continue
                self._show(report.pose_preview(preview, white, det.image_points,
                                               self.board.inner_corners, self._corners,
                                               f"pose {n}: {len(det.image_points)} corners"))
                np.save(self.out / "poses" / f"pose-{n:02d}-corners.npy", det.image_points)
                detections.append(det)
                self._corners.append(det.image_points)
                if projector:
                    corr = codec.decode(stack, psize)
                    np.savez_compressed(self.out / "poses" / f"pose-{n:02d}-projector.npz",
                                        u=corr.u.astype(np.float32),  # NaN: no code; sub-pixel kept
                                        v=corr.v.astype(np.float32))
                    corrs.append(corr)
                msg = f"pose {n}: {len(det.image_points)} corners"
                if len(detections) >= 3 and camera:
                    quick = calibrate_lens([d.object_points for d in detections],
                                           [d.image_points for d in detections], self.config_size(),
                                           gate=None, outliers=False)
                    msg += f", view error {quick.view_errors_px[-1]:.3f} px, RMS so far {quick.rms_px:.3f} px"
                    self._rms_so_far = quick.rms_px
                advice = self._hint()
                self.say(f"{msg}; {'' if advice.enough else 'next: '}{advice.text}")
        if camera:
            self._solve_camera(detections, then_projector=projector)
        if projector:
            self._solve_projector(detections, corrs, psize)

    def step_stereo(self) -> None:
        """A stereo rig's second camera: at each board pose (the projector white) every
        camera photographs the board; the second camera's lens is calibrated from its own
        images (the camera step's solver, gate and outlier handling; k3 held at 0), then
        its pose from the reference camera from the poses both found the board at, with
        both lenses refined jointly (stereoCalibrate; k3 kept). The projector is not
        needed for stereo scans."""
        from ..memory_budget import section_size_wh
        from .stereo_pair import calibrate_pair

        if self.camera is None:
            raise CalibrationError("stereo: the reference camera is not calibrated: run the camera "
                                   "step too (or give --from with an earlier calibration)")
        cfg = self.station.config_for("stereo")
        names = list(cfg.cameras)
        found: list[dict[str, BoardDetection | None]] = []
        with build_rig(cfg) as rig:
            self._set_exposure(rig)
            seq = PatternSequence(grey_patterns(tuple(rig.projector.size_wh), (255,)), ("white",))
            rig.projector.load(capture_sequence(seq))
            for n, _ in enumerate(self.station.poses("stereo", rig, _no_advice)):
                others = {name: np.empty((1, *camera_format(c).shape(c.size_wh[1], c.size_wh[0])),
                                         camera_format(c).dtype)
                          for name, c in rig.cameras.items() if name != names[0]}
                ref = capture_frames(rig, seq, self.timeouts, latency_s=self.latency, check_stale=False,
                                     others=others)
                images = {names[0]: ref.frames[0], **{k: v[0] for k, v in others.items()}}
                pose: dict[str, BoardDetection | None] = {}
                for name, image in images.items():
                    cv2.imwrite(str(self.out / "poses" / f"stereo-{n:02d}-{name}.png"), image)
                    try:
                        pose[name] = detect_board(image, self.board)
                    except CalibrationError:
                        pose[name] = None
                seen = [k for k, d in pose.items() if d is not None]
                self.say(f"stereo pose {n}: board found by {', '.join(seen) or 'no camera'}")
                found.append(pose)
        if not found:
            raise _no_pose("stereo")
        for name in names[1:]:
            mine = [p[name] for p in found if p[name] is not None]
            if len(mine) < 3:
                raise CalibrationError(f"stereo: camera {name} found the board at {len(mine)} pose(s); "
                                       "it needs 3 or more: place the board where it sees all of it")
            lens = calibrate_lens([d.object_points for d in mine], [d.image_points for d in mine],
                                  section_size_wh(cfg.cameras[name]), fix_k3=True, what=f"camera {name}")
            pair = calibrate_pair([(p[names[0]], p[name]) for p in found], self.camera, lens.lens)
            # the pair refines both lenses with the pose (each constrained by the other's views)
            self.camera = pair.lens_a
            self.others[name] = CameraCalibration(lens=pair.lens_b, cam_from_reference=pair.b_from_a)
            t = pair.b_from_a.translation_mm
            self.say(f"stereo: camera {name} RMS {lens.rms_px:.3f} px over {len(mine)} poses; pose from "
                     f"{names[0]}: T ({t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f}) mm, rotation "
                     f"{np.linalg.norm(pair.b_from_a.rotvec_deg):.2f} deg, pair RMS {pair.rms_px:.3f} px "
                     f"({pair.poses} poses)")
            self.errors[f"camera_{name}_rms_px"] = lens.rms_px
            self.errors[f"stereo_{name}_rms_px"] = pair.rms_px
            self.records[f"stereo-{name}"] = StepRecord(date=_now(), images=pair.poses,
                                                        errors={"rms_px": pair.rms_px})

    @staticmethod
    def _sequence_with_white(codec, psize) -> tuple[PatternSequence, int, slice]:
        """What a board pose shows: the codec's patterns (if the projector is calibrated)
        and a full white frame for finding the board. Returns the sequence, the white
        frame's index and the slice of the codec's own patterns. A codec with a white
        pattern of its own lends it; otherwise a white frame goes first."""
        white = PatternSequence(grey_patterns(psize, (255,)), ("white",))
        if codec is None:
            return white, 0, slice(1, 1)
        seq = codec.generate(psize)
        index = codec.reference_index("white", psize)
        if index is not None:
            return seq, index, slice(0, len(seq))
        both = PatternSequence(np.concatenate([white.images, seq.images]), white.names + seq.names)
        return both, 0, slice(1, len(both))

    def _solver(self) -> PoseSolver:
        return PoseSolver(self.config_size(), self.out, self.say, camera=self.camera)

    def _take(self, solver: PoseSolver) -> None:
        """What a solve found, into the wizard's calibration."""
        self.camera = solver.camera
        if solver.projector is not None:
            self.projector, self.proj_from_cam = solver.projector, solver.proj_from_cam
        self.errors.update(solver.errors)
        self.records.update(solver.records)

    def _solve_camera(self, detections: list[BoardDetection], then_projector: bool = False) -> None:
        solver = self._solver()
        self._camera_result = solver.solve_camera(detections, then_projector)
        self._pose_solver = solver
        self._take(solver)

    def _solve_projector(self, detections, corrs, psize) -> None:
        solver = getattr(self, "_pose_solver", None) or self._solver()
        solver.solve_projector(detections, corrs, psize)
        self._projector_result = solver.projector_result
        self._take(solver)

    def step_validate(self) -> None:
        """Scan the known artefact with the new calibration and measure it."""
        from ..controller import ScanController
        from ..validation import validate_cloud

        cal = self.calibration()
        cfg = self.station.config_for("validate")
        # one view of the artefact; the plan's stages (register, mesh) are for objects
        plan = cfg.scan.model_copy(update={"angles_deg": [0.0], "stages": []})
        result = None
        with build_rig(cfg) as rig:
            for _ in self.station.poses("validate", rig, _no_advice):
                result = ScanController(rig, plan=plan, calibration=cal.model_copy(update={"turntable": None}),
                                        out_dir=self.out / "validation", save_frames=False).run()
        if result is None:
            raise _no_pose("validate")
        rep = validate_cloud(result.cloud.points, self.artefact)
        self.errors.update({f"validate_{k}": v for k, v in rep.errors().items()})
        self.records["validate"] = StepRecord(date=_now(), images=len(plan.angles_deg), errors=rep.errors(),
                                              notes=rep.summary())
        self.say(f"validate: {rep.summary()}")

    def step_salvi1998(self, obj) -> dict:
        """The paper's model on the two-plane object for camera and projector, beside
        OpenCV's on the same data. The projector is an inverse camera: the Gray code is
        decoded on the object, whose faces' poses the camera gives."""
        from ..geometry import make_transform
        from .salvi1998 import calibrate_salvi1998, compare_with_opencv, detect_two_plane, match_orderings

        cfg = self.station.config_for("two-plane")
        codec = make_codec(cfg.scan.codec)
        with build_rig(cfg) as rig:
            self._set_exposure(rig)
            psize = tuple(rig.projector.size_wh)
            seq, white_index, code = self._sequence_with_white(codec, psize)
            rig.projector.load(capture_sequence(seq))
            full = None
            for _ in self.station.poses("two-plane", rig, _no_advice):
                full = self._capture(rig, seq)
            if full is None:
                raise _no_pose("two-plane")
        image = full.frames[white_index]
        stack = CaptureStack(full.frames[code], full.pattern_names[code])
        cv2.imwrite(str(self.out / "poses" / "two-plane-white.png"), image)
        faces = match_orderings(detect_two_plane(image, obj))
        pts = np.concatenate([o for o, _ in faces])
        pix = np.concatenate([i for _, i in faces])
        cam, disc = calibrate_salvi1998(pts, pix, f_mm=8.0)
        size = self.config_size()
        K, dist, rms = compare_with_opencv(pts, pix, size, cam)
        # the projector: decoded pixels on each face, back-projected with the OpenCV camera
        lens = LensParams.from_matrix(size, K, dist)
        _, rvec, tvec = cv2.solvePnP(pts, pix, K, dist)
        cam_from_object = make_transform(cv2.Rodrigues(rvec)[0], tvec.ravel())
        corr = codec.decode(stack, psize)
        proj_pts, proj_pix = [], []
        for face, (fp, fi) in enumerate(faces):
            object_from_face = obj.object_from_face(face)
            m = cam_from_object @ object_from_face
            samples = projector_samples(corr, BoardDetection(fi, fp), lens, cv2.Rodrigues(m[:3, :3])[0],
                                        m[:3, 3], psize)
            proj_pts.append(samples.board_points.astype(np.float64) @ object_from_face[:3, :3].T
                            + object_from_face[:3, 3])
            proj_pix.append(samples.projector_pixels.astype(np.float64))
        pcam, pdisc = calibrate_salvi1998(np.concatenate(proj_pts), np.concatenate(proj_pix), f_mm=8.0)

        def model(c, d):
            return {"fx": c.fx, "fy": c.fy, "cx": c.u0, "cy": c.v0, "k1_opencv": c.k1_opencv,
                    "image_max_px": d.image_max_px, "image_rms_px": d.image_rms_px,
                    "object_max_mm": d.object_max_mm, "object_rms_mm": d.object_rms_mm}

        table = {
            "points": int(len(pts)),
            "projector_points": int(sum(len(p) for p in proj_pts)),
            "salvi1998": model(cam, disc),
            "salvi1998_projector": model(pcam, pdisc),
            "opencv": {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]),
                       "k1": float(dist[0]), "image_rms_px": rms},
        }
        import json

        (self.out / "salvi1998.json").write_text(json.dumps(table, indent=2))
        self.records["salvi1998"] = StepRecord(date=_now(), images=len(stack.frames), errors={
            "camera_image_max_px": disc.image_max_px, "camera_image_rms_px": disc.image_rms_px,
            "camera_object_max_mm": disc.object_max_mm, "camera_object_rms_mm": disc.object_rms_mm,
            "projector_image_max_px": pdisc.image_max_px, "projector_image_rms_px": pdisc.image_rms_px})
        for who, (c, d, n) in (("camera", (cam, disc, len(pts))),
                               ("projector", (pcam, pdisc, table["projector_points"]))):
            self.say(f"salvi1998 {who} ({n} points): fx {c.fx:.1f} fy {c.fy:.1f} u0 {c.u0:.1f} "
                     f"v0 {c.v0:.1f} k1 {c.k1_opencv:+.4f}; discrepancy max {d.image_max_px:.3f} px, "
                     f"RMS {d.image_rms_px:.3f} px; in the object max {d.object_max_mm:.3f} mm, "
                     f"RMS {d.object_rms_mm:.3f} mm")
        o = table["opencv"]
        self.say(f"opencv camera on the same points: fx {o['fx']:.1f} fy {o['fy']:.1f} cx {o['cx']:.1f} "
                 f"cy {o['cy']:.1f} k1 {o['k1']:+.4f}; RMS {o['image_rms_px']:.3f} px")
        return table

    def step_turntable(self) -> None:
        if self.camera is None:
            raise CalibrationError("the turntable step needs the camera calibrated first")
        cfg = self.station.config_for("turntable")
        angles, corners, board_points = [], [], []
        with build_rig(cfg) as rig:
            self._set_exposure(rig)
            seq = PatternSequence(grey_patterns(rig.projector.size_wh, (255,)), ("white",))
            rig.projector.load(capture_sequence(seq))
            for angle in self.station.poses("turntable", rig, _no_advice):
                reached = rig.turntable.move_to(angle, self.timeouts.move_s)
                stack = self._capture(rig, seq)
                name = f"table-{math.degrees(reached):+06.1f}"
                cv2.imwrite(str(self.out / "poses" / f"{name}.png"), stack.frames[0])
                try:
                    det = detect_board(stack.frames[0], self.board)
                except CalibrationError as exc:
                    self.say(f"turntable at {math.degrees(reached):.1f} deg: {exc}")
                    continue
                angles.append(reached)
                corners.append(det.image_points)
                board_points.append(det.object_points)
            rig.turntable.move_to(0.0, self.timeouts.move_s)
        if len(angles) < 3:
            raise CalibrationError(f"turntable: the board was found at {len(angles)} table angle(s); "
                                   "at least 3 are needed: stand the board on the table facing the "
                                   "camera, evenly lit, so it stays in view as the table turns")
        fit = fit_axis(angles, board_points, corners, self.camera)
        self.turntable = fit.axis
        self.errors["turntable_rms_px"] = fit.rms_px
        self.records["turntable"] = StepRecord(date=_now(), images=len(angles),
                                               errors={"rms_px": fit.rms_px})
        d, p = fit.axis.direction, fit.axis.point_mm
        self.say(f"turntable: axis direction ({d[0]:.4f}, {d[1]:.4f}, {d[2]:.4f}) through "
                 f"({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm, RMS {fit.rms_px:.3f} px")
