"""A scan session on disk: session.json, view-NNN/{frames/, cloud.ply}, scan.ply.

The manifest is rewritten atomically after every view, so whatever was captured before
a failure stays readable, and ``scanner process`` can redo everything from the frames.
"""

from __future__ import annotations

import errno
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .calibration.model import PositiveSize
from .errors import SessionError, StorageError, storage_error
from .files import discard, write_file_atomic, write_json_atomic
from .frames import FrameFormat, encode_png, read_image
from .ply import write_ply
from .types import CaptureStack, PointCloud
from .yamlio import format_validation_error

MANIFEST = "session.json"


def view_dir(root: Path, view: int) -> Path:
    return root / f"view-{view:03d}"


def frame_path(root: Path, view: int, index: int, name: str) -> Path:
    return view_dir(root, view) / "frames" / f"{index:03d}-{name}.png"


RESERVE = ".space-reserve"  # freed to save session.json when the disk fills up
RESERVE_BYTES = 256 * 1024


class SessionWriter:
    """Writes one session folder as the scan goes.

    Every file appears under its final name only once fully written. A little space is
    held back (``RESERVE``) and freed when a write of session.json finds the disk full,
    so the manifest can still say why the scan stopped. ``resume``: carry on an existing
    session, whose manifest (``SavedSession.manifest``) is given."""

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
        self._hold_reserve()
        self.save()

    def _hold_reserve(self) -> None:
        write_file_atomic(self.root / RESERVE, bytes(RESERVE_BYTES))

    def save(self) -> None:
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

    def write_frame(self, view: int, index: int, name: str, image: np.ndarray) -> None:
        path = frame_path(self.root, view, index, name)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise storage_error(exc, path.parent) from None
        write_file_atomic(path, encode_png(image))  # at the camera's depth, colour as colour

    def write_exposure_map(self, view: int, index: np.ndarray, exposures_us: tuple[float, ...]) -> None:
        """Which exposure each pixel of an HDR view came from (0 = the shortest), as a PNG
        of the index; the exposures go into the manifest."""
        path = view_dir(self.root, view) / "exposure-index.png"
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise storage_error(exc, path.parent) from None
        write_file_atomic(path, encode_png(np.ascontiguousarray(index, np.uint8)))
        self.manifest["hdr_exposures_us"] = list(exposures_us)

    def write_view(self, view: int, cloud: PointCloud, record: dict) -> None:
        vd = view_dir(self.root, view)
        try:
            vd.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise storage_error(exc, vd) from None
        write_ply(vd / "cloud.ply", cloud)
        views = [v for v in self.manifest["views"] if v["index"] != view]
        self.manifest["views"] = sorted(views + [record], key=lambda v: v["index"])
        self.save()

    def finish(self, status: str, cloud: PointCloud | None = None, summary: dict | None = None) -> None:
        """Write scan.ply (if ``cloud``) and the final status. The status is saved even
        when scan.ply cannot be written; that error is raised after it."""
        failure = None
        self.manifest.pop("scan_ply", None)  # an earlier run's failure to write it
        if cloud is not None:
            try:
                write_ply(self.root / "scan.ply", cloud)
            except StorageError as exc:
                failure = exc
                self.manifest["scan_ply"] = f"not written: {failure}"
        self.manifest["status"] = status
        if summary:
            self.manifest["summary"] = summary
        self.save()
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

    @property
    def view_indices(self) -> list[int]:
        return [v["index"] for v in self.manifest["views"]]

    @property
    def frame_format(self) -> FrameFormat:
        """What the camera delivered (sessions from before frame formats: grey 8-bit)."""
        f = self.manifest.get("frame_format") or {}
        try:
            fmt = FrameFormat(int(f.get("channels", 1)), str(f.get("dtype", "uint8")))
        except (TypeError, ValueError):
            fmt = None
        if fmt is None or fmt.channels not in (1, 3) or fmt.dtype not in ("uint8", "uint16"):
            raise SessionError(f"{self.root / MANIFEST}: frame_format: expected channels 1 or 3 "
                               f"and dtype uint8 or uint16 (got {f!r})")
        return fmt

    def load_frames(self, view: int, shape: tuple[int, int]) -> CaptureStack:
        """All frames of a view; names the view and frame if one is missing or damaged."""
        names = tuple(self.manifest["pattern_names"])
        fmt = self.frame_format
        frames = np.empty((len(names), *fmt.shape(*shape)), fmt.dtype)
        bits = "16-bit" if fmt.dtype == "uint16" else "8-bit"
        kind = "grey" if fmt.channels == 1 else "colour"
        for i, name in enumerate(names):
            path = frame_path(self.root, view, i, name)
            where = f"{self.root}: view {view:03d}, frame {i:03d} ({name})"
            if not path.is_file():
                raise SessionError(f"{where}: missing ({path.name})")
            img = read_image(str(path))
            if img is None:
                raise SessionError(f"{where}: unreadable or truncated PNG")
            if img.shape != frames.shape[1:] or img.dtype != frames.dtype:
                raise SessionError(f"{where}: expected {shape[1]}x{shape[0]} {bits} {kind}, got "
                                   f"{img.shape} {img.dtype}")
            frames[i] = img
        return CaptureStack(frames, names)
