"""An interactive window showing a point cloud or a mesh: Open3D's visualizer (mouse to
turn, zoom and pan; Q or closing the window quits), its camera set up from the scene's
vertical and front. Events are polled from Python so Ctrl-C and SIGTERM stop it."""

from __future__ import annotations

import re
import time
import warnings
from typing import Callable

import numpy as np

from scanner.errors import DeviceError
from scanner.types import PointCloud, TriangleMesh


def _geometry(model: PointCloud | TriangleMesh):
    import open3d as o3d

    if isinstance(model, TriangleMesh):
        g = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(model.vertices, np.float64)),
                                      o3d.utility.Vector3iVector(np.asarray(model.triangles, np.int32)))
        if model.normals is not None:
            g.vertex_normals = o3d.utility.Vector3dVector(np.asarray(model.normals, np.float64))
        else:
            g.compute_vertex_normals()
    else:
        g = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(model.points, np.float64)))
        if model.normals is not None:
            g.normals = o3d.utility.Vector3dVector(np.asarray(model.normals, np.float64))
    if model.colors is not None:
        colours = o3d.utility.Vector3dVector(np.asarray(model.colors, np.float64) / 255.0)
        if isinstance(model, TriangleMesh):
            g.vertex_colors = colours
        else:
            g.colors = colours
    return g


def show(model: PointCloud | TriangleMesh, title: str, up: np.ndarray, front: np.ndarray | None,
         opened: Callable[[], None] | None = None, size_wh: tuple[int, int] = (1024, 768)) -> None:
    """Show ``model`` until the window is closed; ``opened`` is called once it is up.
    DeviceError when no window can be opened: the window system is probed with glfw
    first, since Open3D's create_window reports success without a display server."""
    import open3d as o3d

    from . import glfw_session

    with warnings.catch_warnings(record=True) as caught:  # glfw warns of what failed
        warnings.simplefilter("always")
        try:  # Open3D "opens" a window even where none can show: ask the window system first
            glfw_session.acquire("scanner view")
        except DeviceError as exc:
            why = "; ".join(re.sub(r"^\(\d+\) b?'?|'$", "", str(w.message)) for w in caught)
            raise DeviceError(f"{exc} ({why})" if why else str(exc)) from None
    glfw_session.release()
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    vis = o3d.visualization.Visualizer()
    if not vis.create_window(window_name=title, width=size_wh[0], height=size_wh[1]):
        raise DeviceError("scanner view: no window could be opened (Open3D's visualizer)")
    try:
        vis.add_geometry(_geometry(model))
        opt = vis.get_render_option()
        if opt is not None:
            opt.point_size = 2.0
            opt.mesh_show_back_face = True
        ctl = vis.get_view_control()
        pts = np.asarray(model.vertices if isinstance(model, TriangleMesh) else model.points, np.float64)
        up = np.asarray(up, np.float64) / np.linalg.norm(up)
        f = np.array([1.0, 0.0, 0.0]) if front is None else np.asarray(front, np.float64)
        f = f - (f @ up) * up
        if np.linalg.norm(f) < 1e-6:
            f = np.cross(up, [0.0, 0.0, 1.0]) if abs(up[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        f = f / np.linalg.norm(f) + 0.36 * up  # 20 degrees above, as the off-screen views
        ctl.set_lookat((pts.min(axis=0) + pts.max(axis=0)) / 2)
        ctl.set_front(f / np.linalg.norm(f))
        ctl.set_up(up)
        ctl.set_zoom(0.8)
        if opened is not None:
            opened()
        while vis.poll_events():
            vis.update_renderer()
            time.sleep(0.01)
    finally:
        vis.destroy_window()
