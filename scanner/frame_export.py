"""``scanner export-frames``: a session's frames as one PNG each (at the camera's depth,
colour as colour), for tools that want image files; the session itself keeps each
view's frames as one frames.npy (scanner.session)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from .errors import SessionError
from .files import write_file_atomic
from .frames import encode_png
from .framefile import read_frames
from .session import SavedSession, frame_stack_path

EXPORT_THREADS = 2  # PNG encoding releases the GIL


def export_frames(root: str | Path, out: str | Path) -> list[Path]:
    """Every whole frame of every view that has frames (a view the capture left
    unfinished: the frames it got) as ``OUT/view-NNN/NNN-NAME.png``; the files written.
    Every view's file is checked before anything is written."""
    session = SavedSession.open(root)
    m = session.manifest
    if not m.get("save_frames", True):
        raise SessionError(f"{session.root}: this session was captured with --no-frames; no frames to export")
    if session.layout == "png":
        raise SessionError(f"{session.root}: the frames are PNG files already (view-NNN/frames/)")
    w, h = m["camera_size_wh"]
    written = m["frame_store"].get("written", {})
    views = sorted(int(k) for k, n in written.items() if k.isdigit() and n > 0)
    if not views:
        raise SessionError(f"{session.root}: no view has frames on disk; nothing to export")
    infos = {v: session.check_frames(v, (h, w), partial=True) for v in views}
    names = m["pattern_names"]
    fmt = session.frame_format
    out = Path(out)
    paths: list[Path] = []
    with ThreadPoolExecutor(EXPORT_THREADS) as pool:
        for v in views:
            frames = np.empty((infos[v].count, *fmt.shape(h, w)), fmt.dtype)
            try:
                read_frames(frame_stack_path(session.root, v), infos[v], frames)
            except (OSError, ValueError) as exc:
                raise SessionError(f"{session.root}: view {v:03d}: cannot read frames.npy ({exc})") from None
            folder = out / f"view-{v:03d}"
            folder.mkdir(parents=True, exist_ok=True)
            targets = [folder / f"{i:03d}-{names[i]}.png" for i in range(len(frames))]
            list(pool.map(lambda i: write_file_atomic(targets[i], encode_png(frames[i])), range(len(frames))))
            paths += targets
    return paths
