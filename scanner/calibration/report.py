"""Calibration report figures (PNG, drawn with OpenCV): per-view residuals, residual
vectors over the image, and pose coverage."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


def _bgr(i: int) -> tuple[int, int, int]:
    r, g, b = COLOURS[i % len(COLOURS)]
    return (b, g, r)


def residual_bars(path: Path, series: dict[str, list[float]]) -> None:
    """One bar per view and series (e.g. camera, projector), in px."""
    n = max(len(v) for v in series.values())
    w, h, pad = 120 + 60 * n, 360, 50
    img = np.full((h, w, 3), 255, np.uint8)
    top = max(max(v) for v in series.values() if v) or 1.0
    scale = (h - 2 * pad) / top
    cv2.putText(img, "reprojection error per view (px)", (pad, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.6, 0, 1)
    for s, (name, values) in enumerate(series.items()):
        for i, e in enumerate(values):
            x = pad + 60 * i + 22 * s
            cv2.rectangle(img, (x, h - pad), (x + 20, int(h - pad - e * scale)), _bgr(s), -1)
        cv2.putText(img, name, (w - 110, 50 + 20 * s), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _bgr(s), 1)
    for i in range(n):
        cv2.putText(img, str(i), (pad + 60 * i + 12, h - pad + 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, 0, 1)
    cv2.putText(img, f"max {top:.3f}", (5, pad), cv2.FONT_HERSHEY_SIMPLEX, 0.45, 0, 1)
    cv2.line(img, (pad - 5, h - pad), (w - 10, h - pad), 0, 1)
    cv2.imwrite(str(path), img)


def residual_vectors(path: Path, size_wh, observed: list[np.ndarray], projected: list[np.ndarray],
                     gain: float = 100.0) -> None:
    """Arrows from each detected corner to its reprojection, magnified ``gain`` times."""
    w, h = size_wh
    s = 800.0 / max(w, h)
    img = np.full((int(h * s), int(w * s), 3), 255, np.uint8)
    for i, (o, p) in enumerate(zip(observed, projected)):
        for a, b in zip(o.reshape(-1, 2), p.reshape(-1, 2)):
            start = (int(a[0] * s), int(a[1] * s))
            end = (int((a[0] + gain * (b[0] - a[0])) * s), int((a[1] + gain * (b[1] - a[1])) * s))
            cv2.arrowedLine(img, start, end, _bgr(i), 1, tipLength=0.3)
    cv2.putText(img, f"residuals x{gain:g}", (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.6, 0, 1)
    cv2.imwrite(str(path), img)


COVERAGE_CELLS = 3  # the image is judged in thirds: what the wizard asks for, the report shows


def covered_cells(corners: list[np.ndarray], size_wh, cells: int = COVERAGE_CELLS) -> np.ndarray:
    """(cells, cells) bool: which parts of the image hold a detected corner of some pose."""
    w, h = size_wh
    hit = np.zeros((cells, cells), bool)
    for c in corners:
        pts = c.reshape(-1, 2)
        cx = np.clip((pts[:, 0] / w * cells).astype(int), 0, cells - 1)
        cy = np.clip((pts[:, 1] / h * cells).astype(int), 0, cells - 1)
        hit[cy, cx] = True
    return hit


def coverage(path: Path, size_wh, corners: list[np.ndarray], cells: int = COVERAGE_CELLS) -> float:
    """Detected corners of every pose over the image; returns the covered cell fraction."""
    w, h = size_wh
    s = 800.0 / max(w, h)
    img = np.full((int(h * s), int(w * s), 3), 255, np.uint8)
    for i, c in enumerate(corners):
        for x, y in c.reshape(-1, 2):
            cv2.circle(img, (int(x * s), int(y * s)), 3, _bgr(i), -1)
    hit = covered_cells(corners, size_wh, cells)
    for k in range(1, cells):
        cv2.line(img, (int(k * w * s / cells), 0), (int(k * w * s / cells), img.shape[0]), (200, 200, 200), 1)
        cv2.line(img, (0, int(k * h * s / cells)), (img.shape[1], int(k * h * s / cells)), (200, 200, 200), 1)
    frac = float(hit.mean())
    cv2.putText(img, f"coverage {100 * frac:.0f} % of {cells}x{cells} cells", (10, 25),
                cv2.FONT_HERSHEY_SIMPLEX, 0.6, 0, 1)
    cv2.imwrite(str(path), img)
    return frac


def pose_preview(path: Path, image: np.ndarray, corners: np.ndarray | None, board_size,
                 earlier: list[np.ndarray], message: str) -> np.ndarray:
    """What the camera saw at one pose: the detected board, the corners of the poses so
    far (coverage) and what the wizard said; written to ``path`` and returned (BGR) for
    the preview window."""
    img = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    for i, c in enumerate(earlier):
        for x, y in c.reshape(-1, 2):
            cv2.circle(img, (int(x), int(y)), 4, _bgr(i), 1)
    if corners is not None and len(corners) == board_size[0] * board_size[1]:
        cv2.drawChessboardCorners(img, tuple(board_size), corners.reshape(-1, 1, 2).astype(np.float32), True)
    elif corners is not None:  # the corners of a ChArUco board that were identified
        for x, y in corners.reshape(-1, 2):
            cv2.drawMarker(img, (int(round(x)), int(round(y))), (0, 200, 0), cv2.MARKER_CROSS, 12, 2)
    cv2.rectangle(img, (0, 0), (img.shape[1], 34), (0, 0, 0), -1)
    cv2.putText(img, message[:110], (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1)
    cv2.imwrite(str(path), img)
    return img
