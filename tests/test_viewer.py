"""`scanner view` through the CLI: the off-screen PNG of meshes of each format, of a cloud
and of a session (object pixels where the geometry puts them), the window on Xvfb, and
one-line errors for missing, unknown and damaged files."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from scanner.export.writers import write_mesh
from scanner.ply import write_ply
from scanner.types import PointCloud, TriangleMesh

from .conftest import ROOT
from .test_faults import one_line_error, small_rig

TILE = 128
COLOUR = (200, 120, 40)  # RGB of the test sphere


def view(*args, display: str | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    """``scanner view ARGS`` with DISPLAY set to ``display`` (None: no display at all)."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    if display is not None:
        env["DISPLAY"] = display
    return subprocess.run([sys.executable, "-m", "scanner", "view", *map(str, args)], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=timeout)


def sphere(radius: float = 20.0, centre=(5.0, -3.0, 60.0)) -> TriangleMesh:
    import open3d as o3d

    s = o3d.geometry.TriangleMesh.create_sphere(radius=radius, resolution=30)
    s.compute_vertex_normals()
    v = np.asarray(s.vertices, np.float32) + np.asarray(centre, np.float32)
    return TriangleMesh(v, np.asarray(s.triangles, np.int32), np.asarray(s.vertex_normals, np.float32),
                        np.tile(np.array(COLOUR, np.uint8), (len(v), 1)))


def tiles(path) -> list[np.ndarray]:
    """The four RGB views of a rendered PNG (2 x 2 tiles), checked for their size."""
    img = cv2.imread(str(path))
    assert img is not None, path
    img = img[..., ::-1]
    t = img.shape[0] // 2
    assert img.shape == (2 * t, 2 * t, 3)
    return [img[:t, :t], img[:t, t:], img[t:, :t], img[t:, t:]]


def drawn(tile: np.ndarray) -> np.ndarray:
    """Pixels that are not the white background."""
    return tile.min(axis=2) < 250


def disc_masks(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Inside and outside the disc a sphere fills in a view (its radius is the view's
    half-width over 1.05: scanner.preview's margin), 2 px in from the edge each way; the
    label in the top-left corner left out."""
    yy, xx = np.mgrid[:n, :n] + 0.5
    r = np.hypot(xx - n / 2, yy - n / 2)
    rim = n / 2 / 1.05
    label = (yy < 36) & (xx < 90)
    return r < rim - 2, (r > rim + 2) & ~label


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("meshes")
    write_mesh(folder, sphere(), ["ply", "obj", "stl", "glb"])
    return folder


@pytest.mark.parametrize("fmt", ["ply", "obj", "stl", "glb"])
def test_a_mesh_of_each_format_renders_where_it_is(meshes, tmp_path, fmt):
    out = tmp_path / "v.png"
    proc = view(meshes / f"mesh.{fmt}", "--png", out, "--size", TILE)
    assert proc.returncode == 0, proc.stderr
    assert "mesh" in proc.stdout and "3,480 triangles" in proc.stdout
    assert f"wrote {out}" in proc.stdout
    inside, outside = disc_masks(TILE)
    for tile in tiles(out):
        assert drawn(tile)[inside].mean() > 0.99 and not drawn(tile)[outside].any()
        centre = tile[TILE // 2 - 2: TILE // 2 + 2, TILE // 2 - 2: TILE // 2 + 2].reshape(-1, 3)
        if fmt == "stl":  # STL has no colour: grey, lit head-on at the centre
            np.testing.assert_allclose(centre, 204, atol=3)
        else:  # the vertex colour (OBJ: from its texture; glTF: its linear COLOR_0 back to sRGB)
            np.testing.assert_allclose(centre, np.tile(COLOUR, (len(centre), 1)), atol=4)


def test_a_point_cloud_renders_where_its_points_are(tmp_path):
    """A cloud of a sphere's surface (its own PLY: points, normals, colours), no session:
    the same disc as the mesh, in its colour."""
    n = 60_000
    k = np.arange(n) + 0.5
    phi, z = np.pi * (1 + 5 ** 0.5) * k, 1 - 2 * k / n  # a Fibonacci sphere
    unit = np.stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z], axis=1)
    cloud = PointCloud((30.0 * unit + [0, 0, 500]).astype(np.float32),
                       np.tile(np.array(COLOUR, np.uint8), (n, 1)), unit.astype(np.float32))
    write_ply(tmp_path / "ball.ply", cloud)
    proc = view(tmp_path / "ball.ply", "--png", tmp_path / "ball.png", "--size", TILE)
    assert proc.returncode == 0, proc.stderr
    assert "point cloud, 60,000 points" in proc.stdout
    inside, outside = disc_masks(TILE)
    for tile in tiles(tmp_path / "ball.png"):
        assert drawn(tile)[inside].mean() > 0.97 and not drawn(tile)[outside].any()
        c = tile[TILE // 2 - 3: TILE // 2 + 3, TILE // 2 - 3: TILE // 2 + 3].reshape(-1, 3).astype(float)
        assert np.median(c, axis=0) == pytest.approx(COLOUR, abs=6)


def test_without_a_display_it_renders_beside_the_file_and_says_so(meshes, tmp_path):
    src = shutil.copy(meshes / "mesh.ply", tmp_path / "part.ply")
    proc = view(src, "--size", 64)
    assert proc.returncode == 0, proc.stderr
    assert "no display" in proc.stdout and f"wrote {tmp_path / 'part-render.png'}" in proc.stdout
    assert all(drawn(t).mean() > 0.5 for t in tiles(tmp_path / "part-render.png"))


def test_a_display_where_no_window_opens_falls_back_to_the_png(meshes, tmp_path):
    src = shutil.copy(meshes / "mesh.ply", tmp_path / "part.ply")
    proc = view(src, "--size", 64, display=":987")  # no X server there
    assert proc.returncode == 0, proc.stderr
    warning = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(warning) == 1 and warning[0].startswith("scanner: warning: ")
    assert "rendering off screen instead" in warning[0]
    assert (tmp_path / "part-render.png").is_file()


def test_bad_inputs_are_one_line(meshes, tmp_path, capsys, monkeypatch):
    """Each a single error line, exit 2 (in this process, as `scanner view` runs them:
    fewer interpreter starts)."""
    from scanner import cli

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)

    def error(args, *words):
        code = cli.main(["view", *map(str, args)])
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert code == 2 and len(lines) == 1 and "Traceback" not in err, (code, err)
        assert lines[0].startswith("scanner: error: ")
        for w in words:
            assert w in lines[0], (w, lines[0])

    error([tmp_path / "nothing.ply"], "no such file or folder")
    (tmp_path / "notes.txt").write_text("hello")
    error([tmp_path / "notes.txt"], "unknown format '.txt'")
    error([tmp_path], "not a scan session folder")
    error([meshes / "mesh.ply", "--png", tmp_path / "v.jpg"], "ending in .png")
    error([meshes / "mesh.ply", "--size", 5], "--size 5")
    data = (meshes / "mesh.ply").read_bytes()
    (tmp_path / "cut.ply").write_bytes(data[: len(data) // 2])
    error([tmp_path / "cut.ply", "--png", tmp_path / "o.png"], "cut.ply: damaged (truncated")
    (tmp_path / "head.ply").write_bytes(data[:40])
    error([tmp_path / "head.ply", "--png", tmp_path / "o.png"], "damaged PLY header")
    (tmp_path / "text.ply").write_text("not a ply at all\n")
    error([tmp_path / "text.ply", "--png", tmp_path / "o.png"], "not a PLY file")
    junk = bytes(np.random.default_rng(0).integers(0, 256, 400, dtype=np.uint8))
    for fmt in ("obj", "stl", "glb"):
        (tmp_path / f"junk.{fmt}").write_bytes(junk)
        error([tmp_path / f"junk.{fmt}", "--png", tmp_path / "o.png"], f"junk.{fmt}: holds no triangle")
    assert not (tmp_path / "o.png").exists()
    # and through a fresh interpreter, as a user runs it
    one_line_error(view(tmp_path / "cut.ply"), 2, "damaged (truncated")


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A one-view session of the default rig's scene, camera scaled down 4x."""
    from .test_config_errors import run_cli

    tmp = tmp_path_factory.mktemp("viewsession")
    rig = small_rig(tmp, base="sim-rig.yaml")
    proc = run_cli("capture", "--rig", rig, "--out", tmp / "s", "--quiet")
    assert proc.returncode == 0, proc.stderr
    return tmp / "s"


def letter_l(z_mm: float = 600.0) -> PointCloud:
    """An L of points facing the camera at ``z_mm`` (camera frame: x right, y down): its
    upright bar on the left, its foot at the bottom, as the camera sees it."""
    g = np.mgrid[-40:40:0.5, -40:40:0.5].reshape(2, -1).T  # (x, y) mm
    keep = (g[:, 0] < -25) | (g[:, 1] > 25)
    xy = g[keep]
    pts = np.column_stack([xy, np.full(len(xy), z_mm)]).astype(np.float32)
    normals = np.tile(np.array([0, 0, -1], np.float32), (len(pts), 1))
    return PointCloud(pts, np.tile(np.array(COLOUR, np.uint8), (len(pts), 1)), normals)


def centroid(tile: np.ndarray) -> tuple[float, float]:
    """(x, y) of the drawn pixels' centre, as fractions of the tile (label left out)."""
    lit = drawn(tile)
    lit[:36, :90] = False
    ys, xs = np.nonzero(lit)
    return xs.mean() / tile.shape[1], ys.mean() / tile.shape[0]


@pytest.mark.slow
def test_a_session_shows_its_cloud_from_its_camera_then_its_mesh(session, tmp_path, meshes):
    """Without a mesh a session shows scan.ply, the first view from view 0's camera with
    the camera's up: an L of points in place of its cloud shows upright bar left and foot
    down, as the camera sees it, and mirrored from behind (180 degrees); with a mesh
    beside it, the mesh. Viewing writes render.png and changes nothing else."""
    s = shutil.copytree(session, tmp_path / "s")
    proc = view(s, "--size", 256)
    assert proc.returncode == 0, proc.stderr
    assert f"showing {s / 'scan.ply'}: point cloud, {sum(v['points'] for v in json.loads((s / 'session.json').read_text())['views']):,} points" in proc.stdout
    assert "no display" in proc.stdout and f"wrote {s / 'render.png'}" in proc.stdout
    for tile in tiles(s / "render.png"):
        assert 0.03 < drawn(tile).mean() < 0.8
    write_ply(s / "scan.ply", letter_l())
    proc = view(s, "--png", tmp_path / "l.png", "--size", 256)
    assert proc.returncode == 0, proc.stderr
    front, side, back, other = tiles(tmp_path / "l.png")
    (fx, fy), (bx, by) = centroid(front), centroid(back)
    print(f"L's centre: from the camera ({fx:.2f}, {fy:.2f}), from behind ({bx:.2f}, {by:.2f})")
    assert fx < 0.45 and fy > 0.55 and bx > 0.55 and by > 0.55
    for edge_on in (side, other):  # seen edge-on (20 degrees above): a thin band
        assert drawn(edge_on).mean() < 0.5 * drawn(front).mean()
    write_mesh(s, sphere(), ["ply"])
    before = (s / "session.json").read_bytes()
    proc = view(s, "--png", tmp_path / "m.png", "--size", TILE)
    assert proc.returncode == 0, proc.stderr
    assert f"showing {s / 'mesh.ply'}: mesh" in proc.stdout
    inside, outside = disc_masks(TILE)
    assert drawn(tiles(tmp_path / "m.png")[0])[inside].mean() > 0.99
    assert (s / "session.json").read_bytes() == before


@pytest.mark.slow
def test_a_views_own_cloud_is_shown_from_its_camera(session, tmp_path):
    """view-NNN/cloud.ply is in its camera's frame, whatever the session's scan frame."""
    s = shutil.copytree(session, tmp_path / "s")
    write_ply(s / "view-000" / "cloud.ply", letter_l())
    proc = view(s / "view-000" / "cloud.ply", "--png", tmp_path / "l.png", "--size", 256)
    assert proc.returncode == 0, proc.stderr
    fx, fy = centroid(tiles(tmp_path / "l.png")[0])
    assert fx < 0.45 and fy > 0.55
    # a foreign file: +z up, so the L lies flat, seen from 20 degrees above its plane
    shutil.copy(s / "view-000" / "cloud.ply", tmp_path / "loose.ply")
    proc = view(tmp_path / "loose.ply", "--png", tmp_path / "loose.png", "--size", 256)
    assert proc.returncode == 0, proc.stderr
    assert drawn(tiles(tmp_path / "loose.png")[0]).mean() < 0.5 * drawn(tiles(tmp_path / "l.png")[0]).mean()


def _window(display_name: str, title: str):
    """The X window whose name holds ``title`` and its (x, y, w, h) on the root, or None."""
    from Xlib import display

    d = display.Display(display_name)
    try:
        root = d.screen().root
        stack = [root]
        while stack:
            w = stack.pop()
            try:
                name = w.get_wm_name()
            except Exception:  # noqa: BLE001 - a window that went away meanwhile
                continue
            if isinstance(name, bytes):
                name = name.decode("utf-8", "replace")
            if name and title in name:
                g = w.get_geometry()
                pos = w.translate_coords(root, 0, 0)
                return (-pos.x, -pos.y, g.width, g.height)
            stack.extend(w.query_tree().children)
        return None
    finally:
        d.close()


def _press(display_name: str, key: str) -> None:
    from Xlib import XK, X, display
    from Xlib.ext import xtest

    d = display.Display(display_name)
    try:
        code = d.keysym_to_keycode(XK.string_to_keysym(key))
        xtest.fake_input(d, X.KeyPress, code)
        xtest.fake_input(d, X.KeyRelease, code)
        d.sync()
    finally:
        d.close()


def test_with_a_display_it_opens_a_window_showing_the_object_and_q_closes_it(xvfb, meshes):
    from .test_projectors import screen

    env = {**os.environ, "DISPLAY": xvfb}
    env.pop("WAYLAND_DISPLAY", None)
    proc = subprocess.Popen([sys.executable, "-m", "scanner", "view", str(meshes / "mesh.ply")],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        where = None
        while where is None:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no window appeared"
            time.sleep(0.5)
            where = _window(xvfb, "scanner view: mesh.ply")
        time.sleep(2.0)  # a few frames drawn
        x, y, w, h = where
        x0, y0 = max(x, 0), max(y, 0)
        w, h = min(w, 1280 - x0), min(h, 800 - y0)
        img = screen(xvfb, x0, y0, (w, h))
        white = img.min(axis=2) > 240
        orange = (img[..., 0].astype(int) - img[..., 2] > 60)  # the sphere's colour, shaded
        print(f"window {where}: {white.mean():.3f} background, {orange.mean():.3f} sphere")
        assert white.mean() > 0.3 and 0.05 < orange.mean() < 0.7
        ys, xs = np.nonzero(orange)  # one blob near the middle
        assert abs(xs.mean() / w - 0.5) < 0.1 and abs(ys.mean() / h - 0.5) < 0.1
        _press(xvfb, "q")
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "in a window" in out and "wrote" not in out


def test_a_captures_folder_is_shown_in_its_camera_frame(tmp_path):
    """`process --captures --out FOLDER` output (process.json, scan.ply, view-NNN/): camera
    frame, so an L of points shows as the camera sees it, from the folder or its files."""
    folder = tmp_path / "clouds"
    (folder / "view-000").mkdir(parents=True)
    (folder / "process.json").write_text("{}")
    write_ply(folder / "scan.ply", letter_l())
    write_ply(folder / "view-000" / "cloud.ply", letter_l())
    for target in (folder, folder / "scan.ply", folder / "view-000" / "cloud.ply"):
        proc = view(target, "--png", tmp_path / "l.png", "--size", 256)
        assert proc.returncode == 0, proc.stderr
        fx, fy = centroid(tiles(tmp_path / "l.png")[0])
        assert fx < 0.45 and fy > 0.55, target
