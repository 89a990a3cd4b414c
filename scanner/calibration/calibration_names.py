"""Calibration entries by name, as other tools write them (OpenCV FileStorage, JSON):
which names mean what, and the flat name -> array form of a Calibration.

Names are matched case-insensitively and "distorsion" is read as "distortion". The
layouts understood, tried in this order:

- OpenCV's stereo sample: ``M1 D1 M2 D2`` (and ``R T``: camera 2 from camera 1), image
  size as ``image_size`` / ``imageSize`` / ``image_width`` + ``image_height``.
- Per camera: ``camN_intrinsics`` (or ``_matrix``, ``_K``), ``camN_distortion`` (or
  ``_dist``, ``_D``), ``camN_size`` (or ``_image_size``); ``R T`` between two cameras, or
  ``camN_R camN_T`` for camera N from the first.
- One camera (ours, procam-calibration's, OpenCV's calibration sample): ``camera_matrix``
  / ``cam_int`` / ``K``, ``camera_distortion`` / ``cam_dist`` / ``distortion_coefficients``,
  ``camera_size_wh`` / ``image_size`` / ``image_width`` + ``image_height``, or
  procam-calibration's ``img_shape`` (height, width).

A projector (with one camera): ``projector_matrix`` / ``proj_int``, ``projector_distortion``
/ ``proj_dist``, ``projector_size_wh`` / ``projector_size``, and ``R T`` (or
``rotation translation``): projector from camera, T in mm. Entries that carry no
parameter (RMS figures, dates, rectification maps) are ignored by name; any other name
is an error, so nothing in a file is silently dropped."""

from __future__ import annotations

import re
from typing import Any

import cv2
import numpy as np

from ..errors import ConfigError
from ..geometry import make_transform
from .model import Calibration, CameraCalibration, LensParams, RigidTransform

Entries = dict[str, Any]  # name -> ndarray, float or str

CAMERA_K = ("camera_matrix", "cam_int", "k", "intrinsics", "camera_intrinsics", "intrinsic_matrix")
CAMERA_D = ("camera_distortion", "cam_dist", "distortion_coefficients", "dist", "d",
            "distortion", "dist_coeffs", "camera_dist")
CAMERA_SIZE = ("camera_size_wh", "camera_size", "image_size", "imagesize", "image_size_wh", "size")
PROJ_K = ("projector_matrix", "proj_int", "projector_intrinsics", "proj_matrix")
PROJ_D = ("projector_distortion", "proj_dist", "projector_dist")
PROJ_SIZE = ("projector_size_wh", "projector_size", "proj_size")
ROT = ("r", "rotation", "roration")  # roration: procam-calibration's published file
TRANS = ("t", "translation")
WIDTH_HEIGHT = ("image_width", "image_height")
SHAPE_HW = ("img_shape", "image_shape")  # procam-calibration's: numpy's (height, width)
# entries that hold no parameter of the model (figures, dates, derived matrices)
IGNORED = {"rms", "stereo_rms", "cam_rms", "proj_rms", "camera_rms", "projector_rms",
           "calibration_time", "calibrationdate", "calibration_date", "nframes", "nr_of_frames",
           "avg_reprojection_error", "reprojection_error", "per_view_reprojection_errors",
           "extrinsic_parameters", "flags", "calibration_flags", "aspectratio", "fix_aspect_ratio",
           "board_width", "board_height", "board_size", "square_size", "e", "f", "r1", "r2",
           "p1", "p2", "q", "roi1", "roi2", "image_points", "grid_points", "calibrationtime"}
PER_CAMERA = re.compile(r"^cam(?:era)?_?(\d+)_(intrinsics?|matrix|camera_matrix|k|distortion|"
                        r"distortion_coefficients|dist|d|size|size_wh|image_size|r|rotation|t|translation)$")
PER_CAMERA_KIND = {"intrinsic": "K", "intrinsics": "K", "matrix": "K", "camera_matrix": "K", "k": "K",
                   "distortion": "D", "distortion_coefficients": "D", "dist": "D", "d": "D",
                   "size": "size", "size_wh": "size", "image_size": "size", "r": "R",
                   "rotation": "R", "t": "T", "translation": "T"}


def canonical(name: str) -> str:
    return name.lower().replace("distorsion", "distortion")


class _Reader:
    """Looks names up case-insensitively, and remembers which it used for what."""

    def __init__(self, entries: Entries, where: str) -> None:
        self.where = where
        self.by_name: dict[str, str] = {}
        for name in entries:
            key = canonical(name)
            if key in self.by_name:
                raise ConfigError(f"{where}: entries {self.by_name[key]} and {name} are the same name "
                                  "but for case; keep one")
            self.by_name[key] = name
        self.entries = entries
        self.used: dict[str, str] = {}  # what -> the file's name for it

    def has(self, *names: str) -> bool:
        return any(n in self.by_name for n in names)

    def get(self, what: str, names: tuple[str, ...], required: bool = True):
        for n in names:
            if n in self.by_name:
                original = self.by_name[n]
                self.used[what] = original
                return self.entries[original]
        if required:
            raise ConfigError(f"{self.where}: no {what} (looked for {', '.join(names)}; names are "
                              "matched ignoring case)")
        return None

    def unknown(self) -> list[str]:
        used = set(self.used.values())
        return [n for n in self.entries if n not in used and canonical(n) not in IGNORED]


def _matrix(value, what: str, where: str, shape: tuple[int, int]) -> np.ndarray:
    a = np.asarray(value, np.float64) if not isinstance(value, str) else None
    if a is None or a.size != shape[0] * shape[1] or not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: {what}: expected {shape[0]}x{shape[1]} finite numbers")
    return a.reshape(shape)


def _dist(value, what: str, where: str) -> np.ndarray:
    a = np.asarray(value, np.float64).ravel() if not isinstance(value, str) else np.array([np.nan])
    if not np.all(np.isfinite(a)) or a.size > 14:
        raise ConfigError(f"{where}: {what}: expected up to 14 finite distortion terms")
    if np.any(a[5:] != 0):
        raise ConfigError(f"{where}: {what}: {a.size} distortion terms with non-zero ones past the "
                          "fifth; the model holds k1 k2 p1 p2 k3 (OpenCV's five-term model)")
    return a[:5]


def _size(value, what: str, where: str) -> tuple[int, int]:
    a = np.asarray(value, np.float64).ravel() if not isinstance(value, str) else np.array([])
    if a.size != 2 or not np.all(a > 0) or not np.all(a == np.round(a)):
        raise ConfigError(f"{where}: {what}: expected width and height (two positive whole numbers)")
    return int(a[0]), int(a[1])


def _rotation(value, what: str, where: str) -> np.ndarray:
    a = np.asarray(value, np.float64) if not isinstance(value, str) else np.array([np.nan])
    if a.size == 3 and np.all(np.isfinite(a)):  # a rotation vector (radians)
        return cv2.Rodrigues(a.reshape(3, 1))[0]
    r = _matrix(a, what, where, (3, 3))
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-5) or np.linalg.det(r) < 0:
        raise ConfigError(f"{where}: {what}: not a rotation matrix")
    return r


def _transform(reader: _Reader, rot_names, trans_names, what: str) -> RigidTransform:
    r = _rotation(reader.get(f"{what} rotation", rot_names), f"{what} rotation", reader.where)
    t = _matrix(reader.get(f"{what} translation", trans_names), f"{what} translation", reader.where, (3, 1))
    return RigidTransform.from_matrix(make_transform(r, t.ravel()))


def _lens(reader: _Reader, who: str, k_names, d_names, size_names, given) -> LensParams:
    K = _matrix(reader.get(f"{who} matrix", k_names), f"{who} matrix", reader.where, (3, 3))
    d = _dist(reader.get(f"{who} distortion", d_names), f"{who} distortion", reader.where)
    size = reader.get(f"{who} image size", size_names, required=False)
    if size is not None:
        wh = _size(size, f"{who} image size", reader.where)
    elif who == "camera" and reader.has(*SHAPE_HW):
        h, w = _size(reader.get(f"{who} image shape (height, width)", SHAPE_HW), f"{who} image shape",
                     reader.where)
        wh = (w, h)
    elif who.startswith("camera") and reader.has(*WIDTH_HEIGHT):
        w = reader.get(f"{who} image width", ("image_width",))
        h = reader.get(f"{who} image height", ("image_height",))
        wh = _size([w, h], f"{who} image size", reader.where)
    elif given is not None:
        wh = tuple(given)
        reader.used[f"{who} image size"] = "given on the command line"
    else:
        raise ConfigError(f"{reader.where}: no {who} image size (looked for {', '.join(size_names)}); "
                          f"give it ({'--projector-size' if who == 'projector' else '--camera-size'} WxH)")
    try:
        return LensParams.from_matrix(wh, K, d)
    except ValueError as exc:
        raise ConfigError(f"{reader.where}: {who}: {str(exc).splitlines()[-1].strip()}") from None


def calibration_from_entries(entries: Entries, where: str,
                             camera_size_wh: tuple[int, int] | None = None,
                             projector_size_wh: tuple[int, int] | None = None,
                             ) -> tuple[Calibration, dict[str, str]]:
    """A Calibration from a file's flat entries, and which of its names gave what
    (what -> name); ConfigError for a missing, malformed or unknown entry."""
    reader = _Reader(entries, where)
    cameras: dict[str, CameraCalibration] = {}
    layout = "one camera"
    per_camera: dict[int, dict[str, str]] = {}
    for key, original in reader.by_name.items():
        m = PER_CAMERA.match(key)
        if m:
            per_camera.setdefault(int(m.group(1)), {})[PER_CAMERA_KIND[m.group(2)]] = key
    if reader.has("m1", "m2"):
        layout = "OpenCV stereo sample"
        for n in (1, 2):
            lens = _lens(reader, f"camera {n}", (f"m{n}",), (f"d{n}",),
                         (f"size{n}", f"image_size{n}", "image_size", "imagesize", "size"), camera_size_wh)
            cameras[f"cam{n}"] = CameraCalibration(lens=lens)
        if reader.has(*ROT) or reader.has(*TRANS):
            pose = _transform(reader, ROT, TRANS, "camera 2 from camera 1")
            cameras["cam2"] = cameras["cam2"].model_copy(update={"cam_from_reference": pose})
    elif per_camera:
        layout = "per camera (camN_...)"
        first = min(per_camera)
        for n in sorted(per_camera):
            kinds = per_camera[n]
            if "K" not in kinds or "D" not in kinds:
                missing = "intrinsics" if "K" not in kinds else "distortion"
                raise ConfigError(f"{where}: camera {n} has no {missing} entry (cam{n}_{missing})")
            lens = _lens(reader, f"camera {n}", (kinds["K"],), (kinds["D"],),
                         (kinds["size"],) if "size" in kinds else (), camera_size_wh)
            pose = None
            if n != first and ("R" in kinds or "T" in kinds):
                pose = _transform(reader, (kinds.get("R", f"cam{n}_r"),), (kinds.get("T", f"cam{n}_t"),),
                                  f"camera {n} from camera {first}")
            cameras[f"cam{n}"] = CameraCalibration(lens=lens, cam_from_reference=pose)
        if len(cameras) == 2 and (reader.has(*ROT) or reader.has(*TRANS)) and not reader.has(*PROJ_K):
            second = sorted(per_camera)[1]
            pose = _transform(reader, ROT, TRANS, f"camera {second} from camera {first}")
            cameras[f"cam{second}"] = cameras[f"cam{second}"].model_copy(update={"cam_from_reference": pose})
    else:
        lens = _lens(reader, "camera", CAMERA_K, CAMERA_D, CAMERA_SIZE, camera_size_wh)
        cameras["camera"] = CameraCalibration(lens=lens)
    projector = None
    if reader.has(*PROJ_K):
        if len(cameras) != 1:
            raise ConfigError(f"{where}: a projector with {len(cameras)} cameras; import the cameras and "
                              "the projector from files of one camera each")
        projector = _lens(reader, "projector", PROJ_K, PROJ_D, PROJ_SIZE, projector_size_wh)
        name = next(iter(cameras))
        pose = _transform(reader, ROT, TRANS, "projector from camera")
        cameras[name] = cameras[name].model_copy(update={"proj_from_cam": pose})
    unknown = reader.unknown()
    if unknown:
        raise ConfigError(f"{where}: unknown entries {', '.join(unknown)} (read as {layout}: "
                          f"{', '.join(f'{k} {v}' for k, v in reader.used.items())}); rename them "
                          "to names this reader knows (docs/codecs.md, calibration files)")
    cal = Calibration(cameras=cameras, projector=projector, source=f"imported from {where} ({layout})")
    return cal, {"layout": layout, **reader.used}


def entries_of(cal: Calibration) -> Entries:
    """A Calibration as flat entries for FileStorage or JSON: one camera as
    ``camera_size_wh camera_matrix camera_distortion`` (and ``projector_...``, ``R T``),
    two or more as ``camN_size camN_intrinsics camN_distortion`` and ``camN_R camN_T``."""
    out: Entries = {}
    cams = list(cal.cameras.values())
    if len(cams) == 1:
        lens = cams[0].lens.lens()
        out.update(camera_size_wh=np.array(cams[0].lens.size_wh, np.float64), camera_matrix=lens.K,
                   camera_distortion=lens.dist.reshape(1, -1))
    else:
        for n, cam in enumerate(cams, 1):
            lens = cam.lens.lens()
            out[f"cam{n}_size"] = np.array(cam.lens.size_wh, np.float64)
            out[f"cam{n}_intrinsics"] = lens.K
            out[f"cam{n}_distortion"] = lens.dist.reshape(1, -1)
            if cam.cam_from_reference is not None:
                m = cam.cam_from_reference.matrix()
                out[f"cam{n}_R"], out[f"cam{n}_T"] = m[:3, :3], m[:3, 3].reshape(3, 1)
    if cal.has_projector and len(cams) == 1:
        proj = cal.projector.lens()
        m = cal.proj_from_cam.matrix()
        out.update(projector_size_wh=np.array(cal.projector.size_wh, np.float64), projector_matrix=proj.K,
                   projector_distortion=proj.dist.reshape(1, -1), R=m[:3, :3], T=m[:3, 3].reshape(3, 1))
    return out
