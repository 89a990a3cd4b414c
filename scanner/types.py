"""Data that flows between the stages of a scan (see DESIGN.md, data flow)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .frames import FRAME_DTYPES, FrameFormat, stack_to_grey8


@dataclass(frozen=True)
class Frame:
    """One camera image with the times its exposure started and ended (seconds on the
    camera's clock: monotonic for real cameras, the sim's SimClock for the sim camera)."""

    image: np.ndarray  # (H, W) grey or (H, W, 3) RGB, uint8 or uint16 (scanner.frames)
    t_start: float
    t_end: float


@dataclass(frozen=True)
class PatternSequence:
    """All patterns of one codec for one projector, as a single uint8 array: (N, Hp, Wp)
    grey, or (N, Hp, Wp, 3) RGB (one level per projector primary; a grey pattern is the
    same level on all three primaries)."""

    images: np.ndarray
    names: tuple[str, ...]

    def __post_init__(self) -> None:
        rgb = self.images.ndim == 4 and self.images.shape[3] == 3
        if not (self.images.ndim == 3 or rgb) or self.images.dtype != np.uint8:
            raise ValueError("pattern images must be an (N, H, W) grey or (N, H, W, 3) RGB uint8 "
                             f"array, got {self.images.shape} {self.images.dtype}")
        if len(self.names) != self.images.shape[0]:
            raise ValueError("one name per pattern is required")

    @property
    def is_rgb(self) -> bool:
        """True for (N, H, W, 3) RGB patterns, False for grey ones."""
        return self.images.ndim == 4

    def __len__(self) -> int:
        return int(self.images.shape[0])

    @property
    def size_wh(self) -> tuple[int, int]:
        return int(self.images.shape[2]), int(self.images.shape[1])


@dataclass(frozen=True)
class CaptureStack:
    """The frames of one view, one per pattern, in pattern order: (N, H, W) grey or
    (N, H, W, 3) RGB, uint8 or uint16, as the camera delivered them."""

    frames: np.ndarray
    pattern_names: tuple[str, ...]

    def __post_init__(self) -> None:
        if self.frames.ndim not in (3, 4) or (self.frames.ndim == 4 and self.frames.shape[3] != 3) \
                or self.frames.dtype not in FRAME_DTYPES:
            raise ValueError("capture frames must be an (N, H, W) or (N, H, W, 3) uint8 or uint16 "
                             f"array, got {self.frames.shape} {self.frames.dtype}")
        if len(self.pattern_names) != self.frames.shape[0]:
            raise ValueError("one pattern name per frame is required")

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.frames.shape[1]), int(self.frames.shape[2])

    @property
    def format(self) -> FrameFormat:
        return FrameFormat.of(self.frames[0])

    def grey8(self) -> "CaptureStack":
        """The same stack as 8-bit luminance (itself when it is already grey 8-bit)."""
        grey = stack_to_grey8(self.frames)
        return self if grey is self.frames else CaptureStack(grey, self.pattern_names)


@dataclass(frozen=True)
class CorrespondenceMap:
    """Per camera pixel: projector coordinates (u column, v row), validity and photometry.

    u and v are float32 projector pixel coordinates (pixel centres at integers) and NaN
    where ``valid`` is False; ``v`` is None for codecs that code columns only, and may be
    NaN at valid pixels of a code that knows only the column there (the Salvi 1998 grid
    along its vertical slits: ray-plane triangulates them, ray-ray leaves them out).
    ``confidence`` is in [0, 1]; ``texture`` is the fully lit image and ``ambient`` the
    unlit one, at the camera's depth and channels (colour stays colour), so texture -
    ambient is the projector's contribution (codecs without a white and a black frame,
    as the colour stripe code, give that contribution itself as ``texture``). ``projector_size_wh`` is the projector the
    codes were decoded for (the codec sets it; None: unknown), so triangulation can refuse
    a calibration of another projector instead of reading its ray tables out of range.
    """

    u: np.ndarray
    v: np.ndarray | None
    valid: np.ndarray
    confidence: np.ndarray
    texture: np.ndarray
    ambient: np.ndarray
    subpixel: bool = False
    projector_size_wh: tuple[int, int] | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.valid.shape[0]), int(self.valid.shape[1])

    @property
    def coverage(self) -> float:
        return float(np.count_nonzero(self.valid)) / self.valid.size


@dataclass
class PointCloud:
    """Points in mm with optional uint8 colours, unit normals, source pixel indices, the
    gap between the rays that made each point, and the decoder's confidence in it."""

    points: np.ndarray  # (N, 3) float32
    colors: np.ndarray | None = None  # (N, 3) uint8
    normals: np.ndarray | None = None  # (N, 3) float32
    pixels: np.ndarray | None = None  # (N,) int32 flat camera pixel index (row * width + column)
    gaps: np.ndarray | None = field(default=None)  # (N,) float32 ray gap in mm
    confidence: np.ndarray | None = None  # (N,) float32 in [0, 1], from the correspondence map

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def transformed(self, dst_from_src: np.ndarray) -> "PointCloud":
        """The same cloud with points and normals mapped by a 4x4 rigid transform."""
        rot = dst_from_src[:3, :3].astype(np.float64)
        t = dst_from_src[:3, 3].astype(np.float64)
        pts = (self.points.astype(np.float64) @ rot.T + t).astype(np.float32)
        nrm = None if self.normals is None else (self.normals @ rot.T.astype(np.float32))
        return PointCloud(pts, self.colors, nrm, self.pixels, self.gaps, self.confidence)

    @staticmethod
    def concatenate(clouds: list["PointCloud"]) -> "PointCloud":
        """One cloud holding all points of ``clouds`` (attributes kept where all have them)."""
        if not clouds:
            return PointCloud(np.zeros((0, 3), np.float32))

        def cat(name: str) -> np.ndarray | None:
            parts = [getattr(c, name) for c in clouds]
            return None if any(p is None for p in parts) else np.concatenate(parts)

        return PointCloud(cat("points"), cat("colors"), cat("normals"), None, cat("gaps"),
                          cat("confidence"))


@dataclass(frozen=True)
class DecodedCloud:
    """A view decoded and triangulated in one pass (``Codec.decode_points``): its cloud in
    the camera frame (with the camera pixel of each point), the camera's pixel grid
    (rows, columns) and the fraction of its pixels decoded valid."""

    cloud: PointCloud
    shape: tuple[int, int]
    coverage: float


@dataclass
class TriangleMesh:
    """A triangle mesh in mm: vertices, triangles (indices into them, counter-clockwise
    seen from outside), unit vertex normals and uint8 vertex colours where known."""

    vertices: np.ndarray  # (V, 3) float32
    triangles: np.ndarray  # (T, 3) int32
    normals: np.ndarray | None = None  # (V, 3) float32
    colors: np.ndarray | None = None  # (V, 3) uint8

    def __len__(self) -> int:
        return int(self.triangles.shape[0])

    def face_normals(self) -> np.ndarray:
        """Unit normals of the triangles (T, 3) float32, by the right-hand rule."""
        v = self.vertices.astype(np.float64)
        a, b, c = (v[self.triangles[:, k]] for k in range(3))
        n = np.cross(b - a, c - a)
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return (n / np.where(length > 0, length, 1.0)).astype(np.float32)
