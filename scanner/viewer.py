"""``scanner view``: what to show of a file or a session folder, which way is up, and the
off-screen rendering of it to a PNG (scanner.preview); the interactive window is
drivers.model_window.

A session folder shows its mesh when it has one (session.json's ``mesh.files``, else
``mesh.ply``, ``.glb``, ``.obj``, ``.stl`` beside it), else its merged cloud ``scan.ply``.
The vertical is the scan frame's (the turntable axis, else the camera's -y) for a file of
a session; the camera's -y for a view's own cloud (``view-NNN/cloud.ply``: its camera
frame) and for the clouds of a ``process --captures`` folder; +y for glTF (its
convention: Open3D reads our mesh.glb with its node's z-up to +Y turn applied); +z for
any other file; ``--up`` overrides it. The first of the four views looks from where view
0's camera stood, where that is known."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from .calibration.model import Calibration
from .errors import ConfigError, SessionError, storage_error
from .files import write_file_atomic
from .mesh_session import scan_up, view_poses
from .model_files import read_model
from .preview import encode_grid, render_views
from .session import MANIFEST, SavedSession
from .types import PointCloud, TriangleMesh

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
        "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0)}
MESH_ORDER = ("ply", "glb", "obj", "stl")
CAMERA_UP = (0.0, -1.0, 0.0)  # image rows run down
CAPTURES_RECORD = "process.json"  # beside the clouds of 'scanner process --captures --out FOLDER'


@dataclass
class ViewTarget:
    """What ``scanner view`` shows: the file, its contents, the vertical, where the
    first view looks from (None: the x axis), and where its PNG goes by default."""

    path: Path
    model: PointCloud | TriangleMesh
    up: np.ndarray
    eye: np.ndarray | None
    default_png: Path

    @property
    def front(self) -> np.ndarray | None:
        """From the model's centre toward the eye (None where no eye is known)."""
        if self.eye is None:
            return None
        pts = self.model.vertices if isinstance(self.model, TriangleMesh) else self.model.points
        pts = np.asarray(pts, np.float64)
        return self.eye - (pts.min(axis=0) + pts.max(axis=0)) / 2

    def describe(self) -> str:
        m = self.model
        if isinstance(m, TriangleMesh):
            return f"{self.path}: mesh, {len(m.vertices):,} vertices, {len(m):,} triangles"
        return f"{self.path}: point cloud, {len(m):,} points"


def _session_frame(root: Path, manifest: dict) -> tuple[np.ndarray, np.ndarray]:
    """(up, eye) of a session's scan frame: its vertical and view 0's camera centre."""
    where = root / MANIFEST
    try:
        cal = Calibration.model_validate(manifest["calibration"])
    except (ValidationError, KeyError, TypeError):
        raise SessionError(f"{where}: calibration: not a valid calibration") from None
    up = np.asarray(scan_up(cal), np.float64)
    poses = view_poses(manifest, cal, where) if manifest.get("views") else [np.eye(4)]
    return up, np.asarray(poses[0][:3, 3], np.float64)


def _quiet_manifest(folder: Path) -> dict | None:
    """A folder's session.json if it reads as one (else None: shown without it)."""
    try:
        m = json.loads((folder / MANIFEST).read_text("utf-8"))
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return None
    return m if isinstance(m, dict) else None


def session_model(root: Path, manifest: dict | None) -> Path:
    """The file a session folder shows: its mesh, else scan.ply."""
    recorded = ((manifest or {}).get("mesh") or {}).get("files") or {}
    candidates = []
    if isinstance(recorded, dict):
        for fmt in MESH_ORDER:
            paths = recorded.get(fmt)
            if isinstance(paths, list) and paths and isinstance(paths[0], str):
                candidates.append(root / paths[0])
    candidates += [root / f"mesh.{fmt}" for fmt in MESH_ORDER] + [root / "scan.ply"]
    for path in candidates:
        if path.is_file():
            return path
    raise SessionError(f"{root}: holds no mesh and no merged cloud (scan.ply); run "
                       f"'scanner process {root}' or 'scanner mesh {root}' first")


def load_target(target: str | Path, up: str | None = None) -> ViewTarget:
    """The file or session folder ``target`` read, with its orientation; ``up`` (an AXES
    name) overrides the vertical. One-line errors for a missing, unknown or damaged one."""
    target = Path(target)
    if not target.exists():
        raise ConfigError(f"{target}: no such file or folder")
    eye = None
    if target.is_dir():
        if (target / MANIFEST).is_file():
            session = SavedSession.open(target)
            path = session_model(target, session.manifest)
            vertical, eye = _session_frame(target, session.manifest)
        elif (target / "scan.ply").is_file():  # scanner process --captures --out FOLDER
            path, vertical, eye = target / "scan.ply", np.asarray(CAMERA_UP), np.zeros(3)
        else:
            raise ConfigError(f"{target}: not a scan session folder (no {MANIFEST}, mesh or "
                              "scan.ply); give a session folder or a .ply, .obj, .stl or .glb file")
        default_png = target / "render.png"
    else:
        path = target
        default_png = target.with_name(target.stem + "-render.png")
        vertical = np.asarray(AXES["y"] if target.suffix.lower() in (".glb", ".gltf") else AXES["z"])
        parent = target.resolve().parent
        in_view = parent.name.startswith("view-") and any(
            (parent.parent / name).is_file() for name in (MANIFEST, CAPTURES_RECORD))
        if in_view or (parent / CAPTURES_RECORD).is_file():  # a view's cloud, or --captures: camera frame
            vertical, eye = np.asarray(CAMERA_UP), np.zeros(3)
        else:
            manifest = _quiet_manifest(parent)
            if manifest is not None:
                try:
                    vertical, eye = _session_frame(parent, manifest)
                except SessionError:
                    pass  # shown as a foreign file
    if path.suffix.lower() in (".glb", ".gltf"):  # read in glTF's frame: +Y up, metres
        vertical, eye = np.asarray(AXES["y"]), None
    model = read_model(path)
    if up is not None:
        vertical = np.asarray(AXES[up])
    return ViewTarget(path, model, np.asarray(vertical, np.float64), eye, default_png)


def png_path(option: str) -> Path:
    """``--png OUT``: a .png file whose folder exists or can be made."""
    out = Path(option)
    if out.suffix.lower() != ".png":
        raise ConfigError(f"--png {out}: expected a file name ending in .png")
    if out.is_dir():
        raise ConfigError(f"--png {out}: is a folder; give a file name ending in .png")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"--png {out}: {parent} is a file, not a folder")
            break
    return out


def render_png(target: ViewTarget, out: Path, tile_px: int) -> None:
    """The four views of ``target`` as one 2x2 PNG at ``out`` (DeviceError without an
    off-screen OpenGL context, StorageError when it cannot be written)."""
    grid = render_views(target.model, target.up, tile_px, front=target.front)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise storage_error(exc, out.parent) from None
    write_file_atomic(out, encode_grid(out, grid))
