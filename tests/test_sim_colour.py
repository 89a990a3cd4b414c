"""Colour and motion in the sim (issue 11, "Colour in the sim"): RGB patterns through the
projector's colour mixing matrix, body and texture colours, ambient light of a colour,
a Bayer sensor demosaiced with OpenCV, bodies moving on the sim clock; the default
frames unchanged. Small cameras (200 x 160) and a few frames each."""

from __future__ import annotations


import numpy as np
import pytest
import yaml

from scanner import ConfigError, build_rig
from scanner.config import parse_rig
from scanner.controller import capture_frames
from scanner.fitting import fit_plane, fit_sphere
from scanner.sync import capture_sequence
from scanner.types import PatternSequence
from sim.world import LUMA, SimWorld

from .conftest import CONFIGS

RIG = CONFIGS / "sim-rig.yaml"
PROJ_WH = (1280, 800)
MIXING = [[1.0, 0.1, 0.0], [0.08, 1.0, 0.1], [0.0, 0.12, 1.0]]
WHITE_PLANE = {"kind": "plane", "name": "wall", "size_mm": [2000.0, 2000.0], "albedo": 1.0,
               "pose": {"translation_mm": [0.0, 0.0, 650.0]}}


def rig_data(objects: list[dict], ambient: float = 0.0, width: int = 200, height: int = 160,
             **camera) -> dict:
    """The default rig's mapping at a small camera (same field of view), with a scene of
    ``objects`` and the camera fields ``camera``."""
    data = yaml.safe_load(RIG.read_text())
    lens = data["camera"]["lens"]
    s = width / lens["size_wh"][0]
    lens.update(size_wh=[width, height], fx=lens["fx"] * s, fy=lens["fy"] * s, cx=lens["cx"] * s,
                cy=lens["cy"] * s)
    data["camera"].update(camera)
    data["scene"] = {"ambient": ambient, "objects": objects}
    return data


def world_of(data: dict) -> SimWorld:
    return SimWorld(parse_rig(data, RIG))


def pattern(rgb) -> np.ndarray:
    """A flat projector pattern: (H, W, 3) for an RGB triple, (H, W) for one level."""
    w, h = PROJ_WH
    if np.ndim(rgb) == 0:
        return np.full((h, w), rgb, np.uint8)
    return np.broadcast_to(np.asarray(rgb, np.uint8), (h, w, 3)).copy()


def frame(world: SimWorld, pat: np.ndarray | None, seed: int = 0) -> np.ndarray:
    """One frame in DN of 8 bits, float64."""
    world.set_pattern(pat)
    image = world.render(np.random.default_rng(seed))
    return image / (257.0 if image.dtype == np.uint16 else 1.0)


def lit(world: SimWorld) -> np.ndarray:
    truth = world.ground_truth()
    return truth.lit & truth.pure


def test_primaries_on_a_white_plane_give_the_mixing_matrix_columns():
    """Each primary alone (minus the black frame) over white light with identity mixing is
    that primary's column of the matrix, in every camera channel; a grey camera sees the
    column's Rec. 601 luminance."""
    data = rig_data([WHITE_PLANE], color=True)
    ref = world_of(data)
    data["projector"]["color_mixing"] = MIXING
    mixed = world_of(data)
    ok = lit(ref)
    assert ok.mean() > 0.5
    unit = np.median(frame(ref, pattern(255))[ok] - frame(ref, pattern(0))[ok], axis=0)  # (3,)
    assert np.allclose(unit, unit[0], rtol=0.01) and unit[0] > 150
    black = frame(mixed, pattern((0, 0, 0)))
    for p in range(3):
        rgb = [0, 0, 0]
        rgb[p] = 255
        column = np.median(frame(mixed, pattern(rgb), seed=p + 1)[ok] - black[ok], axis=0) / unit
        print(f"primary {p}: camera sees {np.round(column, 4)}, matrix column {np.array(MIXING)[:, p]}")
        np.testing.assert_allclose(column, np.array(MIXING)[:, p], atol=0.012)
    grey_data = rig_data([WHITE_PLANE])
    grey_data["projector"]["color_mixing"] = MIXING
    grey = world_of(grey_data)
    plain = world_of(rig_data([WHITE_PLANE]))
    grey_unit = np.median(frame(plain, pattern(255))[ok] - frame(plain, pattern(0))[ok])
    green = np.median(frame(grey, pattern((0, 255, 0)))[ok] - frame(grey, pattern((0, 0, 0)))[ok])
    assert green / grey_unit == pytest.approx(LUMA @ np.array(MIXING)[:, 1], abs=0.012)


@pytest.mark.parametrize("defocus", [False, True], ids=["fixed-blur", "defocus"])
def test_rgb_path_agrees_with_the_grey_path(defocus):
    """Ambient light with less blue sends a colour camera through the RGB path (three
    planes of light); its red and green channels are the grey path's frame bit for bit,
    with fixed blur or with camera and projector defocus; blue has less ambient."""
    data = rig_data([], color=True)
    data["scene"] = yaml.safe_load((CONFIGS / "scenes" / "vdi2634.yaml").read_text())
    data["scene"]["objects"][0]["color"] = [1.0, 0.45, 0.2]
    if defocus:
        data["camera"]["defocus"] = {"focus_mm": 650, "aperture_mm": 8}
        data["projector"]["defocus"] = {"focus_mm": 600, "aperture_mm": 10}
    grey_path = world_of(data)
    data["scene"]["ambient_color"] = [1.0, 1.0, 0.5]
    rgb_path = world_of(data)
    stripes = np.tile((np.arange(PROJ_WH[0]) // 7 % 2 * 255).astype(np.uint8), (PROJ_WH[1], 1))
    a, b = frame(grey_path, stripes), frame(rgb_path, stripes)
    assert rgb_path._emission.ndim == 3 and grey_path._emission.ndim == 2
    np.testing.assert_array_equal(a[..., :2], b[..., :2])
    assert (b[..., 2] <= a[..., 2]).all() and (b[..., 2] < a[..., 2]).mean() > 0.5


def test_rgb_sequence_through_the_sim_devices():
    """An RGB PatternSequence loaded into the sim projector and captured as a scan does
    (sync flashes included): each primary's share of white in every camera channel is
    its matrix entry over the channel's row sum."""
    data = rig_data([WHITE_PLANE], color=True)
    data["projector"]["color_mixing"] = MIXING
    cfg = parse_rig(data, RIG)
    images = np.stack([pattern(c) for c in ((255,) * 3, (255, 0, 0), (0, 255, 0), (0, 0, 255),
                                            (0, 0, 0))])
    seq = PatternSequence(images, ("white", "red", "green", "blue", "black"))
    assert seq.is_rgb and seq.size_wh == PROJ_WH
    with build_rig(cfg) as rig:
        rig.projector.load(capture_sequence(seq))  # as the controller loads it
        stack = capture_frames(rig, seq, cfg.scan.timeouts)
        ok = lit(rig.backend(SimWorld))
    assert stack.frames.shape == (5, 160, 200, 3)
    f = stack.frames.astype(np.float64)
    white = f[0][ok] - f[4][ok]
    m = np.array(MIXING)
    for p in range(3):
        share = np.median((f[1 + p][ok] - f[4][ok]) / white, axis=0)
        np.testing.assert_allclose(share, m[:, p] / m.sum(axis=1), atol=0.01)


def test_body_texture_and_ambient_colours():
    """A coloured sphere's channels keep its colour's ratios; a coloured checker's dark
    and light squares take their two colours; with the projector dark, the ambient
    light's colour alone (grey camera: its luminance)."""
    checker = {"kind": "checker", "inner_corners": [5, 4], "square_mm": 60.0, "dark": 0.3,
               "light": 0.9, "colors": [[0.2, 0.3, 0.9], [0.9, 0.8, 0.1]]}
    sphere = {"kind": "sphere", "name": "ball", "radius_mm": 40.0, "albedo": 0.9,
              "color": [0.9, 0.5, 0.2], "pose": {"translation_mm": [60.0, 40.0, 550.0]}}
    plane = {**WHITE_PLANE, "texture": checker}
    world = world_of(rig_data([sphere, plane], color=True))
    img = frame(world, pattern(255))
    truth = world.ground_truth()
    ok = lit(world)
    ball = ok & (truth.object_id == 0)
    rel = np.median(img[ball] / img[ball][:, :1], axis=0)
    np.testing.assert_allclose(rel, np.array([0.9, 0.5, 0.2]) / 0.9, atol=0.02)
    wall = ok & (truth.object_id == 1)
    albedo = np.full(truth.seen.shape, np.nan)
    albedo[wall] = world.bodies[1].albedo_at(truth.points[wall])
    for level, color in ((0.3, checker["colors"][0]), (0.9, checker["colors"][1])):
        sel = wall & (np.abs(albedo - level) < 1e-3)
        assert sel.sum() > 500
        shade = np.median(img[sel] / np.asarray(color), axis=0)  # the same in every channel
        np.testing.assert_allclose(shade, shade.mean(), rtol=0.03)

    tint = (1.0, 0.5, 0.25)
    dark = world_of(rig_data([WHITE_PLANE], ambient=0.2, color=True))
    dark_data = rig_data([WHITE_PLANE], ambient=0.2, color=True)
    dark_data["scene"]["ambient_color"] = list(tint)
    amb = frame(world_of(dark_data), None)
    white = frame(dark, None)
    seen = world_of(dark_data).ground_truth().seen
    expected = 230 * 0.2 * np.asarray(tint)
    np.testing.assert_allclose(np.median(white[seen], axis=0), 230 * 0.2, atol=1.0)
    np.testing.assert_allclose(np.median(amb[seen], axis=0), expected, atol=1.0)
    grey_data = rig_data([WHITE_PLANE], ambient=0.2)
    grey_data["scene"]["ambient_color"] = list(tint)
    grey = frame(world_of(grey_data), None)
    assert np.median(grey[seen]) == pytest.approx(230 * 0.2 * LUMA @ np.asarray(tint), abs=1.0)


@pytest.mark.parametrize("mosaic", ["RGGB", "BGGR", "GRBG", "GBRG"])
def test_bayer_mosaic_round_trip(mosaic):
    """A Bayer sensor, demosaiced: a flat colour within a few DN of the full-colour
    sensor's, and a projected edge where the full-colour sensor sees it (one colour
    edge in every channel, at the same column within a pixel)."""
    plane = {**WHITE_PLANE, "albedo": 0.9, "color": [0.9, 0.55, 0.3]}
    full = world_of(rig_data([plane], color=True))
    bayer = world_of(rig_data([plane], color=True, bayer=mosaic))
    edge = pattern(40)
    edge[:, PROJ_WH[0] // 2:] = 230
    ok = lit(full)
    inner = np.zeros_like(ok)
    inner[4:-4, 4:-4] = True
    flat_a, flat_b = frame(full, pattern(255)), frame(bayer, pattern(255))
    assert flat_b.shape == flat_a.shape
    med_a = np.median(flat_a[ok & inner], axis=0)
    med_b = np.median(flat_b[ok & inner], axis=0)
    print(f"{mosaic}: full colour {med_a}, demosaiced {med_b}")
    assert med_a[0] > med_a[1] + 30 and med_a[1] > med_a[2] + 30  # R, G, B far apart
    np.testing.assert_allclose(med_b, med_a, atol=2.0)
    a, b = frame(full, edge), frame(bayer, edge)
    rows = slice(20, 140)
    for c in range(3):
        pa, pb = a[rows, :, c].mean(axis=0), b[rows, :, c].mean(axis=0)
        mid = (pa.min() + pa.max()) / 2
        xa, xb = (np.interp(mid, p[60:140], np.arange(60, 140)) for p in (pa, pb))
        assert abs(xa - xb) < 1.0, (c, xa, xb)
    deep = world_of(rig_data([plane], color=True, bayer=mosaic, bit_depth=12))
    deep.set_pattern(pattern(255))
    img = deep.render(np.random.default_rng(0))
    assert img.dtype == np.uint16 and img.shape == (160, 200, 3)
    np.testing.assert_allclose(np.median(img[ok & inner] / 257.0, axis=0), med_a, atol=2.0)


def test_moving_sphere_and_spinning_plane_follow_the_sim_clock():
    """Ground truth at two times: the sphere's fitted centre moves by v dt, the plane's
    normal turns by omega dt about its own centre; the sim camera's frames (through the
    devices, at the exposure's start) see the sphere where the truth is at that time."""
    v = np.array([200.0, -50.0, 0.0])
    sphere = {"kind": "sphere", "name": "ball", "radius_mm": 30.0, "albedo": 0.9,
              "pose": {"translation_mm": [0.0, 0.0, 600.0]}, "motion": {"velocity_mm_s": v.tolist()}}
    plane = {**WHITE_PLANE, "size_mm": [800.0, 800.0], "albedo": 0.3,
             "pose": {"translation_mm": [0.0, 0.0, 900.0]},
             "motion": {"angular_velocity_deg_s": [0.0, 30.0, 0.0]}}
    cfg = parse_rig(rig_data([sphere, plane]), RIG)
    white = PatternSequence(pattern(255)[None], ("white",))
    with build_rig(cfg) as rig:
        world = rig.backend(SimWorld)
        rig.projector.load(white)
        t0 = rig.projector.show(0, 1.0)
        centres, normals, centroids, balls, brights = [], [], [], [], []
        for t in (0.0, 0.1):
            grabbed = rig.camera.grab(t0 + t, 1.0)
            assert grabbed.t_start == pytest.approx(t0 + t)
            truth = world.ground_truth()  # the poses of the frame just rendered
            assert world.time == pytest.approx(t0 + t)
            ball = truth.object_id == 0
            centres.append(fit_sphere(truth.points[ball]).center)
            normals.append(fit_plane(truth.points[truth.object_id == 1]).normal)
            bright = grabbed.image > 100  # the lit sphere (the plane behind is darker)
            ys, xs = np.nonzero(bright)
            centroids.append(np.array([xs.mean(), ys.mean()]))
            balls.append(ball)
            brights.append(bright)
    dt = 0.1
    np.testing.assert_allclose(centres[1] - centres[0], v * dt, atol=1e-6)
    turned = np.degrees(np.arccos(np.clip(abs(normals[0] @ normals[1]), -1, 1)))
    assert turned == pytest.approx(30.0 * dt, abs=1e-6)
    for k in (0, 1):  # each frame's sphere is where the truth at its own time has it
        assert brights[k].sum() > 300
        assert (brights[k] & balls[k]).sum() / brights[k].sum() > 0.99
        assert (brights[k] & balls[1 - k]).sum() / brights[k].sum() < 0.9
    expected = np.diff(world.camera_lens.project(np.array(centres)), axis=0)[0]
    print(f"image centroid moved {centroids[1] - centroids[0]} px; sphere centre's image {expected}")
    assert np.abs(centroids[1] - centroids[0] - expected).max() < 0.5
    assert world.ground_truth(0.0) is not truth  # the truth at another time: recast


def test_static_scenes_keep_their_cast_over_time():
    world = world_of(rig_data([WHITE_PLANE]))
    world.set_pattern(pattern(255))
    world.render(np.random.default_rng(0), 0.0)
    cast, truth = world._view(), world.ground_truth()
    world.render(np.random.default_rng(1), 12.5)
    assert world._view() is cast and world.ground_truth(3.0) is truth


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["camera"].update(bayer="RGGB"), r"camera\.bayer: a Bayer mosaic needs color: true"),
    (lambda d: d["camera"].update(color=True, bayer="RGBG"), r"camera\.bayer"),
    (lambda d: d["projector"].update(color_mixing=[[1, 0, 0], [0, 1, -0.1], [0, 0, 1]]),
     r"projector\.color_mixing\.1\.2"),
    (lambda d: d["projector"].update(color_mixing=[[1, 0, 0], [0, 1, 0]]), r"projector\.color_mixing"),
    (lambda d: d["scene"].update(ambient_color=[1, 1.5, 1]), r"scene\.ambient_color\.1"),
    (lambda d: d["scene"]["objects"][0].update(motion={"velocity_mm_s": [1, 2]}),
     r"scene\.objects\.0\.motion\.velocity_mm_s"),
    (lambda d: d["scene"]["objects"][0].update(motion={"spin": [1, 2, 3]}),
     r"scene\.objects\.0\.motion\.spin"),
    (lambda d: d["scene"]["objects"][0].update(texture={"kind": "noise", "colors": [[1, 1, 1]]}),
     r"scene\.objects\.0\.texture\.colors\.1: Field required"),
])
def test_colour_and_motion_mistakes_name_the_field(edit, match):
    data = rig_data([dict(WHITE_PLANE)])
    edit(data)
    with pytest.raises(ConfigError, match=match):
        parse_rig(data, RIG)
