"""A preview image of a mesh or a point cloud: four views around the scan frame's vertical
(azimuths 0, 90, 180 and 270 degrees, 20 degrees above the horizon) rendered off screen
with moderngl (drivers.gl_context: EGL, so no display is needed) and tiled 2x2 into one
PNG. Lit by a headlight; vertex colours where there are some. A mesh's inside, seen
through a hole, is drawn dark blue so holes show; a cloud's points are small squares
shaded by their normals either way round (a view's normals face its camera)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .errors import DeviceError, StorageError
from .files import write_file_atomic
from .types import PointCloud, TriangleMesh

TILE_PX = 512
AZIMUTHS_DEG = (0.0, 90.0, 180.0, 270.0)
ELEVATION_DEG = 20.0

_VERTEX = """
#version 330
uniform mat4 mvp;
uniform mat3 view_rot;
in vec3 in_pos;
in vec3 in_normal;
in vec3 in_color;
out vec3 v_normal;
out vec3 v_color;
void main() {
    gl_Position = mvp * vec4(in_pos, 1.0);
    v_normal = view_rot * in_normal;
    v_color = in_color;
}
"""

_FRAGMENT = """
#version 330
in vec3 v_normal;
in vec3 v_color;
out vec4 color;
void main() {
    vec3 n = normalize(v_normal);
    if (gl_FrontFacing) {
        color = vec4(v_color * (0.2 + 0.8 * max(n.z, 0.0)), 1.0);
    } else {
        color = vec4(vec3(0.15, 0.2, 0.45) * (0.3 + 0.7 * abs(n.z)), 1.0);
    }
}
"""


_POINT_FRAGMENT = """
#version 330
in vec3 v_normal;
in vec3 v_color;
uniform float lit;
out vec4 color;
void main() {
    float shade = lit > 0.5 ? 0.3 + 0.7 * abs(normalize(v_normal).z) : 1.0;
    color = vec4(v_color * shade, 1.0);
}
"""


def view_matrices(centre: np.ndarray, radius: float, up: np.ndarray, azimuth_deg: float,
                  elevation_deg: float, front: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(mvp 4x4, view rotation 3x3) of an orthographic camera looking at the sphere
    (``centre``, ``radius``) from ``azimuth_deg`` around ``up``, ``elevation_deg`` above;
    azimuth 0 looks from ``front`` (made orthogonal to ``up``; default the x axis)."""
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    ref = np.array([1.0, 0.0, 0.0]) if front is None else np.asarray(front, np.float64)
    ref = ref - (ref @ up) * up
    if np.linalg.norm(ref) < 1e-6:
        ref = np.array([1.0, 0.0, 0.0]) - up[0] * up
    if np.linalg.norm(ref) < 1e-6:
        ref = np.array([0.0, 1.0, 0.0]) - up[1] * up
    ref /= np.linalg.norm(ref)
    side = np.cross(up, ref)
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    toward_eye = np.cos(e) * (np.cos(a) * ref + np.sin(a) * side) + np.sin(e) * up
    zc = toward_eye / np.linalg.norm(toward_eye)
    xc = np.cross(up, zc)
    xc /= np.linalg.norm(xc)
    yc = np.cross(zc, xc)
    rot = np.stack([xc, yc, zc])
    r = max(float(radius), 1e-6) * 1.05
    proj = np.diag([1 / r, 1 / r, -1 / (1.5 * r), 1.0])
    view = np.eye(4)
    view[:3, :3] = rot
    view[:3, 3] = -rot @ np.asarray(centre, np.float64)
    return proj @ view, rot


def render_views(model: TriangleMesh | PointCloud, up: np.ndarray, tile_px: int = TILE_PX,
                 backend: str = "egl", front: np.ndarray | None = None,
                 point_px: float | None = None) -> np.ndarray:
    """The 2x2 grid of views (2 tile_px x 2 tile_px x 3, RGB uint8) of a mesh or a cloud
    (``point_px``: its points' size, default from the tile and the count); DeviceError
    when no OpenGL context can be made."""
    import moderngl

    from drivers.gl_context import standalone_context

    is_mesh = isinstance(model, TriangleMesh)
    v = np.asarray(model.vertices if is_mesh else model.points, np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    centre = (lo + hi) / 2
    radius = float(np.linalg.norm(v - centre, axis=1).max())
    normals = model.normals if model.normals is not None else np.zeros_like(v, np.float32)
    colors = (np.asarray(model.colors, np.float32) / 255.0 if model.colors is not None
              else np.full((len(v), 3), 0.8, np.float32))
    data = np.concatenate([v.astype(np.float32), np.asarray(normals, np.float32),
                           colors], axis=1).astype("f4")
    if point_px is None:  # about enough squares to cover what the points would
        point_px = float(np.clip(1.6 * tile_px / np.sqrt(max(len(v), 1)), 1.0, 6.0))
    ctx = standalone_context(backend, who="mesh preview" if is_mesh else "cloud preview")
    tiles = []
    try:
        with ctx:
            prog = ctx.program(vertex_shader=_VERTEX,
                               fragment_shader=_FRAGMENT if is_mesh else _POINT_FRAGMENT)
            vbo = ctx.buffer(data.tobytes())
            layout = [(vbo, "3f 3f 3f", "in_pos", "in_normal", "in_color")]
            ibo = ctx.buffer(np.asarray(model.triangles, "u4").tobytes()) if is_mesh else None
            vao = ctx.vertex_array(prog, layout, ibo) if is_mesh else ctx.vertex_array(prog, layout)
            if not is_mesh:
                prog["lit"].value = 1.0 if model.normals is not None else 0.0
                ctx.point_size = point_px
            fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((tile_px, tile_px), 4)],
                                  depth_attachment=ctx.depth_renderbuffer((tile_px, tile_px)))
            fbo.use()
            ctx.enable(moderngl.DEPTH_TEST)
            for az in AZIMUTHS_DEG:
                mvp, rot = view_matrices(centre, radius, up, az, ELEVATION_DEG, front)
                prog["mvp"].write(mvp.T.astype("f4").tobytes())  # GL reads columns first
                prog["view_rot"].write(rot.T.astype("f4").tobytes())
                fbo.clear(1.0, 1.0, 1.0, 1.0, depth=1.0)
                vao.render(moderngl.TRIANGLES if is_mesh else moderngl.POINTS)
                img = np.frombuffer(fbo.read(components=3, alignment=1), np.uint8)
                img = img.reshape(tile_px, tile_px, 3)[::-1].copy()
                cv2.putText(img, f"{az:.0f} deg", (10, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8,
                            (60, 60, 60), 2, cv2.LINE_AA)
                tiles.append(img)
            for obj in (vao, fbo, ibo, vbo, prog):
                if obj is not None:
                    obj.release()
    finally:
        ctx.release()
    return np.concatenate([np.concatenate(tiles[:2], axis=1), np.concatenate(tiles[2:], axis=1)], axis=0)


def encode_grid(path: Path, grid: np.ndarray) -> bytes:
    """The grid as PNG bytes (StorageError naming ``path`` if it cannot be encoded)."""
    ok, png = cv2.imencode(".png", cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
    if not ok:
        raise StorageError(f"{path}: could not encode the preview")
    return png.tobytes()


def write_preview(path: Path, mesh: TriangleMesh, up: np.ndarray) -> str | None:
    """Render the preview to ``path`` (PNG). None when written; else the one-line reason
    it could not be (no OpenGL context: a headless machine without EGL), for a warning.
    An empty mesh has nothing to show: the reason says so."""
    if len(mesh) == 0:
        return "the mesh has no triangle to show"
    try:
        grid = render_views(mesh, up)
    except DeviceError as exc:
        return str(exc)
    write_file_atomic(Path(path), encode_grid(Path(path), grid))
    return None
