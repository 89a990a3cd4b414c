"""A scan session on disk: session.json, view-NNN/{frames/, cloud.ply}, scan.ply.

The manifest is rewritten atomically after every view, so whatever was captured before
a failure stays readable, and ``scanner process`` can redo everything from the frames.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import SessionError
from .frames import FrameFormat, read_image, write_image
from .ply import write_ply
from .types import CaptureStack, PointCloud

MANIFEST = "session.json"


def view_dir(root: Path, view: int) -> Path:
    return root / f"view-{view:03d}"


def frame_path(root: Path, view: int, index: int, name: str) -> Path:
    return view_dir(root, view) / "frames" / f"{index:03d}-{name}.png"


def write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".json.part")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


class SessionWriter:
    """Writes one session folder as the scan goes."""

    def __init__(self, root: str | Path, manifest: dict) -> None:
        self.root = Path(root)
        if (self.root / MANIFEST).exists():
            raise SessionError(f"{self.root}: already holds a session (choose another --out)")
        self.root.mkdir(parents=True, exist_ok=True)
        self.manifest = dict(manifest)
        self.manifest.setdefault("views", [])
        self.manifest["status"] = "running"
        self.save()

    def save(self) -> None:
        write_json_atomic(self.root / MANIFEST, self.manifest)

    def write_frame(self, view: int, index: int, name: str, image: np.ndarray) -> None:
        path = frame_path(self.root, view, index, name)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.stem + ".part.png")
        if not write_image(str(tmp), image):  # at the camera's depth, colour as colour
            raise SessionError(f"{path}: could not write frame")
        os.replace(tmp, path)

    def write_view(self, view: int, cloud: PointCloud, record: dict) -> None:
        vd = view_dir(self.root, view)
        vd.mkdir(parents=True, exist_ok=True)
        write_ply(vd / "cloud.ply", cloud)
        views = [v for v in self.manifest["views"] if v["index"] != view]
        self.manifest["views"] = sorted(views + [record], key=lambda v: v["index"])
        self.save()

    def finish(self, status: str, cloud: PointCloud | None = None, summary: dict | None = None) -> None:
        if cloud is not None:
            write_ply(self.root / "scan.ply", cloud)
        self.manifest["status"] = status
        if summary:
            self.manifest["summary"] = summary
        self.save()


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
            manifest = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise SessionError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
        for key in ("rig", "calibration", "codec", "pattern_names", "views"):
            if key not in manifest:
                raise SessionError(f"{path}: missing field {key!r}")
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
