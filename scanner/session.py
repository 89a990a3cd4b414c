"""A scan session on disk: session.json, view-NNN/{frames.npy, cloud.ply, depth.png,
coverage.png, confidence.png, albedo.png}, scan.ply (albedo.png where the scan plan
measures albedo: scanner.appearance.albedo_png).

The manifest is rewritten atomically after every view, so whatever was captured before
a failure stays readable, and ``scanner process`` can redo everything from the frames.
A view's frames are one ``frames.npy`` stack (scanner.framefile), described by the
manifest's ``frame_store``; sessions from before it (no ``frame_store``) hold one PNG a
frame, ``view-NNN/frames/NNN-NAME.png``, and are read (and resumed) as they are.
"""

from __future__ import annotations

import errno
import json
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .appearance.albedo_png import ALBEDO_PNG, write_albedo_png
from .calibration.model import Calibration, PositiveSize
from .errors import SessionError, StorageError, storage_error
from .files import discard, write_file_atomic, write_json_atomic
from .framefile import FrameFileInfo, FrameFileWriter, read_frames, read_info
from .frames import FrameFormat, encode_png, read_image
from .ply import write_ply, write_ply_records
from .types import CaptureStack, PointCloud
from .view_maps import encode_view_maps, has_pixel_grid, manifest_entry
from .yamlio import format_validation_error

MANIFEST = "session.json"


def view_dir(root: Path, view: int) -> Path:
    return root / f"view-{view:03d}"


def frame_path(root: Path, view: int, index: int, name: str) -> Path:
    """One frame as PNG: the layout of sessions before ``frame_store``, and of an export."""
    return view_dir(root, view) / "frames" / f"{index:03d}-{name}.png"


FRAME_STACK = "frames.npy"


def frame_stack_path(root: Path, view: int, camera: str | None = None) -> Path:
    """A view's frames as one stack (scanner.framefile); ``camera``: a stereo rig's
    other camera, whose frames are ``frames-NAME.npy`` beside the reference camera's."""
    return view_dir(root, view) / (FRAME_STACK if camera is None else f"frames-{camera}.npy")


def frame_store(fmt: FrameFormat, shape: tuple[int, int], others: list[str] | None = None) -> dict:
    """The manifest's ``frame_store`` for frames of ``fmt`` and (H, W) ``shape``: where a
    view's frames are and how they are laid out; ``written`` gets each view's count
    (``written_by_camera`` those of a stereo rig's ``others`` cameras, same layout)."""
    store = {"layout": "npy", "file": f"view-NNN/{FRAME_STACK}", "dtype": fmt.dtype,
             "channels": fmt.channels, "frame_shape": list(fmt.shape(*shape)),
             "order": "pattern_names", "written": {}}
    if others:
        store["other_cameras"] = {n: f"view-NNN/frames-{n}.npy" for n in others}
        store["written_by_camera"] = {n: {} for n in others}
    return store


class ViewFrames(Protocol):
    """The frames of one view being written, in pattern order."""

    def add(self, index: int, name: str, image: np.ndarray) -> None: ...

    def seal(self) -> int:
        """Finish the view's frames (also after a failure: those written stay); the count."""
        ...

    def discard(self) -> None: ...


class _StackFrames:
    """A view's frames appended to its frames.npy."""

    def __init__(self, path: Path, count: int, frame_shape: tuple[int, ...], dtype: np.dtype) -> None:
        self.file = FrameFileWriter(path, count, frame_shape, dtype)

    def add(self, index: int, name: str, image: np.ndarray) -> None:
        if index != self.file.written:
            raise ValueError(f"{self.file.path}: frame {index} after {self.file.written} frames")
        self.file.append(image)

    def seal(self) -> int:
        return self.file.seal()

    def discard(self) -> None:
        self.file.discard()


class _PngFrames:
    """A view's frames as one PNG each (the earlier layout; ``scanner export-frames``)."""

    def __init__(self, root: Path, view: int) -> None:
        self.root, self.view, self.count = root, view, 0

    def add(self, index: int, name: str, image: np.ndarray) -> None:
        write_file_atomic(frame_path(self.root, self.view, index, name), encode_png(image))
        self.count += 1

    def seal(self) -> int:
        return self.count

    def discard(self) -> None:
        pass


RESERVE = ".space-reserve"  # freed to save session.json when the disk fills up
RESERVE_BYTES = 256 * 1024


class SessionWriter:
    """Writes one session folder as the scan goes.

    Every file appears under its final name only once fully written. A little space is
    held back (``RESERVE``) and freed when a write of session.json finds the disk full,
    so the manifest can still say why the scan stopped. ``resume``: carry on an existing
    session, whose manifest (``SavedSession.manifest``) is given. Frames are written as
    the manifest's ``frame_store`` says (none: the PNG layout of earlier sessions). The
    manifest may be changed from several threads (frames, views): each change and each
    save holds the writer's lock."""

    def __init__(self, root: str | Path, manifest: dict, resume: bool = False) -> None:
        self.root = Path(root)
        if not resume and (self.root / MANIFEST).exists():
            raise SessionError(f"{self.root}: already holds a session (choose another --out)")
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise storage_error(exc, self.root) from None
        self.manifest = dict(manifest)
        self.manifest.setdefault("views", [])
        self.manifest["status"] = "running"
        self._lock = threading.RLock()
        self._hold_reserve()
        self.save()

    @property
    def layout(self) -> Literal["npy", "png"]:
        return "npy" if self.manifest.get("frame_store") else "png"

    def _hold_reserve(self) -> None:
        write_file_atomic(self.root / RESERVE, bytes(RESERVE_BYTES))

    def save(self) -> None:
        with self._lock:
            self._save()

    def _save(self) -> None:
        path = self.root / MANIFEST
        try:
            write_json_atomic(path, self.manifest)
        except OSError as exc:
            reserve = self.root / RESERVE
            if exc.errno not in (errno.ENOSPC, errno.EDQUOT) or not reserve.exists():
                raise storage_error(exc, path) from None
            discard(reserve)  # the space held back for this
            try:
                write_json_atomic(path, self.manifest)
            except OSError as again:
                raise storage_error(again, path) from None

    def open_frames(self, view: int, count: int, frame_shape: tuple[int, ...], dtype: np.dtype,
                    camera: str | None = None) -> ViewFrames:
        """Start writing a view's ``count`` frames in the session's layout (``camera``: a
        stereo rig's other camera; frames.npy layout only)."""
        folder = view_dir(self.root, view) / ("frames" if self.layout == "png" else "")
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise storage_error(exc, folder) from None
        if self.layout == "png":
            if camera is not None:
                raise SessionError("a stereo session keeps its frames as frames.npy files")
            return _PngFrames(self.root, view)
        return _StackFrames(frame_stack_path(self.root, view, camera), count, frame_shape, dtype)

    def record_frames(self, view: int, count: int, camera: str | None = None) -> None:
        """How many frames of ``view`` are on disk (saved with the next save)."""
        with self._lock:
            if self.layout == "npy":
                store = self.manifest["frame_store"] = dict(self.manifest["frame_store"])
                if camera is None:
                    store["written"] = {**store.get("written", {}), str(view): int(count)}
                else:
                    by = dict(store.get("written_by_camera", {}))
                    by[camera] = {**by.get(camera, {}), str(view): int(count)}
                    store["written_by_camera"] = by

    def write_exposure_map(self, view: int, index: np.ndarray, exposures_us: tuple[float, ...]) -> None:
        """Which exposure each pixel of an HDR view came from (0 = the shortest), as a PNG
        of the index; the exposures go into the manifest."""
        path = view_dir(self.root, view) / "exposure-index.png"
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise storage_error(exc, path.parent) from None
        write_file_atomic(path, encode_png(np.ascontiguousarray(index, np.uint8)))
        with self._lock:
            self.manifest["hdr_exposures_us"] = list(exposures_us)

    def write_view(self, view: int, cloud: PointCloud, record: dict,
                   shape: tuple[int, int] | None = None, albedo: np.ndarray | None = None
                   ) -> list[Path]:
        """The view's cloud.ply and, where the cloud knows its camera pixels on the (H, W)
        grid ``shape``, its depth, coverage and confidence images (scanner.view_maps), and
        its albedo image (``ALBEDO_PNG``) where measured; then its record, so a view the
        manifest lists has all its files. The paths."""
        vd = view_dir(self.root, view)
        try:
            vd.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise storage_error(exc, vd) from None
        write_ply(vd / "cloud.ply", cloud)
        written = [vd / "cloud.ply"]
        if has_pixel_grid(cloud, shape):
            for name, png in encode_view_maps(cloud, shape).items():
                write_file_atomic(vd / name, png)
                written.append(vd / name)
            with self._lock:
                self.manifest["view_maps"] = manifest_entry()
        if albedo is not None:
            write_albedo_png(vd / ALBEDO_PNG, albedo)
            written.append(vd / ALBEDO_PNG)
        with self._lock:
            views = [v for v in self.manifest["views"] if v["index"] != view]
            self.manifest["views"] = sorted(views + [record], key=lambda v: v["index"])
            self._save()
        return written

    def update_views(self, records: list[dict], fields: dict) -> None:
        """Replace the view records (their transforms refined by the scan stages) and add
        top-level ``fields`` (the stages' reports); saved with the next save."""
        with self._lock:
            by_index = {r["index"]: r for r in records}
            self.manifest["views"] = [{**v, **by_index.get(v["index"], {})} for v in self.manifest["views"]]
            self.manifest.update(fields)

    def finish(self, status: str, cloud: PointCloud | None = None, summary: dict | None = None,
               records: list[np.ndarray] | None = None) -> None:
        """Write scan.ply (if ``cloud``, or the PLY ``records`` of its parts already
        encoded) and the final status. The status is saved even when scan.ply cannot be
        written; that error is raised after it."""
        failure = None
        with self._lock:
            self.manifest.pop("scan_ply", None)  # an earlier run's failure to write it
        if cloud is not None or records is not None:
            try:
                if records is not None:
                    write_ply_records(self.root / "scan.ply", records)
                else:
                    write_ply(self.root / "scan.ply", cloud)
            except StorageError as exc:
                failure = exc
                with self._lock:
                    self.manifest["scan_ply"] = f"not written: {failure}"
        with self._lock:
            self.manifest["status"] = status
            if summary:
                self.manifest["summary"] = summary
            self._save()
        discard(self.root / RESERVE)
        if failure is not None:
            raise failure


class _Loose(BaseModel):
    model_config = ConfigDict(extra="allow", allow_inf_nan=False)


class ViewRecordFields(_Loose):
    """What offline processing needs of a view's record (the rest is kept as written)."""

    index: int = Field(ge=0, le=9999)
    angle_deg: float
    timings: dict[str, float] = Field(default_factory=dict)
    points: int = Field(0, ge=0)
    coverage: float = Field(0.0, ge=0, le=1)
    set: int = Field(0, ge=0, le=9999, description="the scan set (sessions before sets: 0)")


class FrameStoreFields(_Loose):
    """How a session's frames are stored (sessions before it have none: PNG frames)."""

    layout: Literal["npy"]
    written: dict[str, int] = Field(default_factory=dict)


class FrameFormatFields(_Loose):
    """What the camera delivered (sessions before frame formats have none: grey 8-bit)."""

    channels: Literal[1, 3] = 1
    dtype: Literal["uint8", "uint16"] = "uint8"


class ManifestFields(_Loose):
    """What offline processing needs of session.json, checked before anything is read."""

    rig: dict
    calibration: dict
    codec: dict
    pattern_names: list[str] = Field(min_length=1)
    views: list[ViewRecordFields]
    camera_size_wh: PositiveSize
    projector_size_wh: PositiveSize
    save_frames: bool = True
    frame_store: FrameStoreFields | None = None
    frame_format: FrameFormatFields | None = None


@dataclass
class SavedSession:
    """A session folder opened for offline processing."""

    root: Path
    manifest: dict

    @classmethod
    def open(cls, root: str | Path) -> "SavedSession":
        root = Path(root)
        path = root / MANIFEST
        if not path.is_file():
            raise SessionError(f"{root}: no {MANIFEST} (not a scan session folder)")
        try:
            manifest = json.loads(path.read_bytes().decode("utf-8"))
        except OSError as exc:
            raise SessionError(f"{path}: cannot read ({exc.strerror or exc})") from None
        except UnicodeDecodeError as exc:
            raise SessionError(f"{path}: not a text file (byte offset {exc.start} is not UTF-8)") from None
        except json.JSONDecodeError as exc:
            raise SessionError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
        except RecursionError:
            raise SessionError(f"{path}: nested too deeply to read") from None
        if not isinstance(manifest, dict):
            raise SessionError(f"{path}: expected a JSON object of session fields at the top level")
        try:
            ManifestFields.model_validate(manifest)
        except ValidationError as exc:
            raise SessionError(format_validation_error(path, exc, manifest)) from None
        indices = [v["index"] for v in manifest["views"]]
        if len(set(indices)) != len(indices):
            raise SessionError(f"{path}: views: an index appears twice ({indices})")
        return cls(root, manifest)

    def calibration(self) -> Calibration:
        """The calibration the session was captured with, validated; SessionError naming
        session.json when it is damaged, or holds no projector with one camera (what such
        a session was triangulated with: two-camera stereo needs none)."""
        where = self.root / MANIFEST
        try:
            cal = Calibration.model_validate(self.manifest["calibration"])
        except ValidationError as exc:
            raise SessionError(format_validation_error(where, exc, self.manifest)) from None
        if not cal.has_projector and len(cal.cameras) < 2:
            raise SessionError(f"{where}: calibration: holds no projector (a one-camera session "
                               "is triangulated with it): the file is damaged")
        return cal

    @property
    def view_indices(self) -> list[int]:
        return [v["index"] for v in self.manifest["views"]]

    @property
    def frame_format(self) -> FrameFormat:
        """What the camera delivered (sessions from before frame formats: grey 8-bit);
        ``open`` has checked it (ManifestFields.frame_format)."""
        f = self.manifest.get("frame_format") or {}
        return FrameFormat(int(f.get("channels", 1)), str(f.get("dtype", "uint8")))

    @property
    def layout(self) -> Literal["npy", "png"]:
        """``npy``: one frames.npy per view; ``png``: one PNG per frame (earlier sessions)."""
        return "npy" if self.manifest.get("frame_store") else "png"

    def _expected(self, shape: tuple[int, int]) -> tuple[FrameFormat, str]:
        fmt = self.frame_format
        bits = "16-bit" if fmt.dtype == "uint16" else "8-bit"
        kind = "grey" if fmt.channels == 1 else "colour"
        return fmt, f"{shape[1]}x{shape[0]} {bits} {kind}"

    @property
    def other_cameras(self) -> list[str]:
        """The other cameras of a stereo session (their frames beside the reference's)."""
        store = self.manifest.get("frame_store") or {}
        others = store.get("other_cameras") or {}
        if not isinstance(others, dict) or not all(isinstance(k, str) and k.isidentifier() for k in others):
            raise SessionError(f"{self.root / MANIFEST}: frame_store.other_cameras: expected a "
                               f"mapping of camera names (got {others!r})")
        return list(others)

    def check_frames(self, view: int, shape: tuple[int, int], partial: bool = False,
                     camera: str | None = None) -> FrameFileInfo | None:
        """SessionError naming the view (and frame) unless a frames.npy view holds every
        frame of the sequence (``partial``: the first ones, as a capture that stopped
        leaves them), whole and as the manifest says; reads only its header and size.
        None for a PNG session (its frames are checked as they are read)."""
        if self.layout == "png":
            return None
        names = tuple(self.manifest["pattern_names"])
        fmt, expected = self._expected(shape)
        path = frame_stack_path(self.root, view, camera)
        rel = path.relative_to(self.root)
        where = f"{self.root}: view {view:03d}"
        if not path.is_file():
            raise SessionError(f"{where}: frames missing ({rel})")
        try:
            info = read_info(path)
        except OSError as exc:
            raise SessionError(f"{where}: cannot read {rel} ({exc.strerror or exc})") from None
        except ValueError as exc:
            raise SessionError(f"{where}: {rel}: {exc}") from None
        if info.frame_shape != fmt.shape(*shape) or info.dtype != np.dtype(fmt.dtype):
            raise SessionError(f"{where}: {rel}: expected {expected} frames, got "
                               f"{info.frame_shape} {info.dtype.name}")
        store = self.manifest["frame_store"]
        written = store.get("written", {}) if camera is None else \
            (store.get("written_by_camera") or {}).get(camera, {})
        recorded = written.get(str(view)) if isinstance(written, dict) else None
        if recorded is not None and recorded != info.count:
            raise SessionError(f"{where}: {rel} holds {info.count} frames, session.json says "
                               f"{recorded} were written (damaged or replaced)")
        if info.whole < min(info.count, len(names)):
            k = info.whole
            raise SessionError(f"{where}, frame {k:03d} ({names[k]}): truncated ({rel} ends "
                               f"{info.extra_bytes} bytes into it, after {k} whole frames of {info.count})")
        if info.count < len(names) and not partial:
            k = info.count
            raise SessionError(f"{where}, frame {k:03d} ({names[k]}): missing ({rel} holds {k} of "
                               f"{len(names)} frames: the capture stopped there)")
        if info.count > len(names) or info.extra_bytes:
            raise SessionError(f"{where}: {rel}: holds more than the {len(names)} frames of the "
                               f"sequence ({info.count} in its header, {info.extra_bytes} bytes after them)")
        return info

    def load_frames(self, view: int, shape: tuple[int, int], camera: str | None = None) -> CaptureStack:
        """All frames of a view (``camera``: a stereo session's other camera's); names
        the view and frame if one is missing or damaged."""
        names = tuple(self.manifest["pattern_names"])
        fmt, expected = self._expected(shape)
        frames = np.empty((len(names), *fmt.shape(*shape)), fmt.dtype)
        if self.layout == "npy":
            info = self.check_frames(view, shape, camera=camera)
            path = frame_stack_path(self.root, view, camera)
            try:
                read_frames(path, info, frames)
            except (OSError, ValueError) as exc:  # changed since the check
                raise SessionError(f"{self.root}: view {view:03d}: cannot read "
                                   f"{path.relative_to(self.root)} ({exc})") from None
            return CaptureStack(frames, names)
        for i, name in enumerate(names):
            path = frame_path(self.root, view, i, name)
            where = f"{self.root}: view {view:03d}, frame {i:03d} ({name})"
            if not path.is_file():
                raise SessionError(f"{where}: missing ({path.name})")
            img = read_image(str(path))
            if img is None:
                raise SessionError(f"{where}: unreadable or truncated PNG")
            if img.shape != frames.shape[1:] or img.dtype != frames.dtype:
                raise SessionError(f"{where}: expected {expected}, got {img.shape} {img.dtype}")
            frames[i] = img
        return CaptureStack(frames, names)
