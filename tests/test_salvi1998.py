"""The single-shot colour grid of Salvi, Batlle and Mouaddib 1998 (issue 11): the pattern
(29 x 29 slits, colour triplets once per axis, any projector), decoding an ideal view
(every cross-point identified and correct, columns to a few hundredths of a pixel), a
plane filling the sim camera's view, and (slow) the default validation scene: cross-points
identified against the sim's truth and the 3D error of the cloud."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from scanner import build_rig, load_rig
from scanner.codecs import grid_pattern
from scanner.codecs.base import make_codec
from scanner.config import parse_rig
from scanner.codecs.salvi1998 import Salvi1998Codec
from scanner.codecs.sequences import window_index
from scanner.controller import capture_frames
from scanner.triangulation import Triangulator
from scanner.types import CaptureStack
from sim.world import SimWorld

from .conftest import CONFIGS

RIG = CONFIGS / "sim-rig-salvi1998.yaml"


def test_pattern_slits_colours_and_crossings():
    codec = Salvi1998Codec()
    seq = codec.generate((1280, 800))
    assert seq.is_rgb and seq.names == ("grid",) and len(seq) == 1
    img = seq.images[0].astype(int)
    grid = codec.layout((1280, 800))
    assert grid.pitch_px == (45, 28) and len(grid.col_first) == len(grid.row_first) == 29
    symbols = grid_pattern.sequence()
    assert len(window_index(symbols, 3, 3)) == 27 and (window_index(symbols, 3, 3) >= 0).all()
    # a horizontal slit between two vertical ones lights its one primary at the level
    y = grid.row_first[5] + 1
    x = (grid.col_first[7] + grid.col_first[8]) // 2
    assert img[y, x].tolist() == [186 if c == symbols[5] else 0 for c in range(3)]
    # a vertical slit lights all primaries but one
    x = grid.col_first[11] + 1
    y = (grid.row_first[3] + grid.row_first[4]) // 2
    assert img[y, x].tolist() == [0 if c == symbols[11] else 186 for c in range(3)]
    # a crossing: a primary both light at full level
    y, x = grid.row_first[5] + 1, grid.col_first[11] + 1
    both = grid_pattern.horizontal_rgb(symbols[5]) & grid_pattern.vertical_rgb(symbols[11])
    either = grid_pattern.horizontal_rgb(symbols[5]) | grid_pattern.vertical_rgb(symbols[11])
    assert img[y, x].tolist() == [255 if b else 186 if e else 0 for b, e in zip(both, either)]
    # lit pixels: 29 slits of 3 per axis, the grid centred
    lit_cols = np.nonzero(img[(grid.row_first[0] + grid.row_first[1]) // 2].any(axis=1))[0]
    assert len(lit_cols) == 29 * 3
    assert lit_cols[0] == 1280 - 1 - lit_cols[-1] or abs(lit_cols[0] - (1279 - lit_cols[-1])) == 1


@pytest.mark.parametrize("size", [(1280, 800), (640, 480), (333, 217), (1920, 1080)])
def test_layout_fits_any_projector(size):
    grid = Salvi1998Codec().layout(size)
    w, h = size
    assert grid.col_first[0] >= 0 and grid.col_first[-1] + grid.width_px <= w
    assert grid.row_first[0] >= 0 and grid.row_first[-1] + grid.width_px <= h
    assert min(grid.pitch_px) >= grid.width_px + 2


def test_layout_refuses_a_projector_too_small():
    with pytest.raises(ValueError, match="pitch"):
        Salvi1998Codec().layout((120, 800))
    with pytest.raises(ValueError, match="projector rows"):
        Salvi1998Codec(pitch_px=(40, 40)).layout((1280, 800))


def ideal_view(codec: Salvi1998Codec, size, scale: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A camera at ``scale`` pixels per projector pixel that sees the pattern head on,
    blurred a little, with crosstalk, dark level and noise; the true projector (u, v) of
    each camera pixel centre."""
    img = codec.generate(size).images[0].astype(np.float32)
    lin = (img / 255.0) ** 2.2
    mix = np.array([[1.0, 0.06, 0.0], [0.05, 1.0, 0.07], [0.0, 0.08, 1.0]], np.float32)
    lin = lin @ mix.T
    big = cv2.resize(lin, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    big = cv2.GaussianBlur(big, (0, 0), 0.8)
    rng = np.random.default_rng(3)
    frame = np.clip(big * 180 + 8 + rng.normal(0, 1.0, big.shape), 0, 255).astype(np.uint8)
    h, w = frame.shape[:2]
    u = (np.arange(w) + 0.5) / scale - 0.5
    v = (np.arange(h) + 0.5) / scale - 0.5
    return frame, np.broadcast_to(u[None, :], (h, w)), np.broadcast_to(v[:, None], (h, w))


@pytest.mark.parametrize("size, params", [((640, 400), {}), ((500, 330), {"width_px": 2}),
                                          ((700, 350), {"pitch_px": (22, 11)})])
def test_ideal_view_round_trip(size, params):
    codec = Salvi1998Codec(**params)
    frame, u_true, v_true = ideal_view(codec, size)
    stack = CaptureStack(frame[None], ("grid",))
    dec = codec.decoder(size, frame.shape[:2])
    dec.feed(0, frame)
    corr = dec.result()
    grid = codec.layout(size)
    cross = dec.crossings
    # every cross-point of the grid inside the view is found, identified and right
    ident = (cross.col >= 0) & (cross.row >= 0)
    assert ident.sum() == 29 * 29
    scale = 2
    assert np.abs(cross.xy[:, 0] - ((grid.col_centre[cross.col] + 0.5) * scale - 0.5)).max() < 0.3
    assert np.abs(cross.xy[:, 1] - ((grid.row_centre[cross.row] + 0.5) * scale - 0.5)).max() < 0.3
    # columns along the vertical slits, at the pixel nearest each centre
    err = corr.u[corr.valid] - u_true[corr.valid]
    assert corr.valid.sum() > 29 * 0.9 * (grid.row_first[-1] - grid.row_first[0]) * scale
    assert np.sqrt(np.mean(err ** 2)) < 0.05 and np.abs(err).max() < 0.2
    # rows at the cross-points only
    known = np.isfinite(corr.v)
    assert known.sum() == 29 * 29 and corr.valid[known].all()
    assert np.abs(corr.v[known] - v_true[known]).max() < 0.25
    # the same map from the batch decode
    batch = codec.decode(stack, size)
    np.testing.assert_array_equal(batch.valid, corr.valid)


def test_refuses_grey_frames_and_bad_parameters():
    codec = Salvi1998Codec()
    dec = codec.decoder((640, 400), (100, 100))
    with pytest.raises(ValueError, match="colour frames"):
        dec.feed(0, np.zeros((100, 100), np.uint8))
    with pytest.raises(ValueError, match="one pattern"):
        dec.feed(1, np.zeros((100, 100, 3), np.uint8))
    with pytest.raises(ValueError, match="was not fed"):
        dec.result()
    with pytest.raises(ValueError):
        make_codec({"kind": "salvi1998", "width_px": 0})


def _scan(config):
    codec = make_codec(config.scan.codec)
    with build_rig(config) as rig:
        size = rig.projector.size_wh
        seq = codec.generate(size)
        rig.projector.load(seq)
        stack = capture_frames(rig, seq, config.scan.timeouts)
        world = rig.backend(SimWorld)
        truth = world.ground_truth()
        cal = rig.calibration()
    dec = codec.decoder(size, stack.shape)
    dec.feed(0, stack.frames[0])
    return codec, dec, dec.result(), truth, world, cal


def cross_point_figures(codec, dec, truth, size, margin: int = 8):
    """(visible, correct, identified, wrong by more than one slit): visible cross-points
    are grid points the camera sees lit, on a whole body's pixel, ``margin`` px inside
    the frame; an identified one is correct where the truth at its pixel names its slits."""
    grid = codec.layout(size)
    h, w = truth.u.shape
    inner = np.zeros((h, w), bool)
    inner[margin:-margin, margin:-margin] = True
    seen = truth.lit & truth.pure & inner
    du = np.abs(truth.u[..., None] - grid.col_centre).min(-1)
    dv = np.abs(truth.v[..., None] - grid.row_centre).min(-1)
    at = seen & (du < 0.5) & (dv < 0.5)
    cu = np.abs(truth.u[at][:, None] - grid.col_centre).argmin(1)
    cv = np.abs(truth.v[at][:, None] - grid.row_centre).argmin(1)
    visible = set(zip(cu.tolist(), cv.tolist()))
    cross = dec.crossings
    ident = (cross.col >= 0) & (cross.row >= 0)
    xi = np.clip(np.rint(cross.xy[:, 0]).astype(int), 0, w - 1)
    yi = np.clip(np.rint(cross.xy[:, 1]).astype(int), 0, h - 1)
    tu, tv = truth.u[yi, xi], truth.v[yi, xi]
    ku = np.abs(np.nan_to_num(tu, nan=-1e6)[:, None] - grid.col_centre).argmin(1)
    kv = np.abs(np.nan_to_num(tv, nan=-1e6)[:, None] - grid.row_centre).argmin(1)
    right = ident & (ku == cross.col) & (kv == cross.row)
    off = np.maximum(np.abs(ku - cross.col), np.abs(kv - cross.row))
    found = set(zip(cross.col[right].tolist(), cross.row[right].tolist()))
    return (len(visible), len(found & visible), int(ident.sum()), int((ident & ~right).sum()),
            int((ident & (off > 1)).sum()))


@pytest.fixture(scope="module")
def plane_scan():
    data = yaml.safe_load(RIG.read_text())
    data["scene"] = {"ambient": 0.03, "objects": [{"kind": "plane", "size_mm": [2000, 2000],
                                                   "albedo": 0.8,
                                                   "pose": {"translation_mm": [0, 0, 650]}}]}
    return _scan(parse_rig(data, RIG))


def test_plane_filling_the_view(plane_scan):
    codec, dec, corr, truth, world, cal = plane_scan
    visible, correct, ident, wrong, far = cross_point_figures(codec, dec, truth, (1280, 800))
    print(f"plane: {visible} visible cross-points, {correct} identified and correct, "
          f"{ident} identified, {wrong} wrong")
    assert visible > 550
    assert correct == visible and wrong == 0
    cloud = Triangulator(cal, "ray-plane", 1.5)(corr)
    dist = world.distance_to_surface(cloud.points)
    rms = float(np.sqrt(np.mean(dist ** 2)))
    print(f"plane: {len(cloud)} points, RMS distance to the plane {rms:.4f} mm")
    assert len(cloud) > 15_000 and rms <= 0.1


@pytest.mark.slow
def test_validation_scene():
    codec, dec, corr, truth, world, cal = _scan(load_rig(RIG))
    visible, correct, ident, wrong, far = cross_point_figures(codec, dec, truth, (1280, 800))
    share = correct / visible
    print(f"validation scene: {visible} visible cross-points, {correct} correct ({100 * share:.2f} %), "
          f"{ident} identified, {wrong} wrong, {far} by more than one slit")
    assert wrong == 0 and far == 0
    assert share >= 0.98
    m = corr.valid
    err = corr.u[m] - truth.u[m]
    err = err[np.isfinite(err)]
    print(f"columns on slit pixels: RMS {np.sqrt(np.mean(err ** 2)):.3f} px, "
          f"{(np.abs(err) > 1).sum()} of {len(err)} off by more than one")
    for method, min_points in (("ray-plane", 14_000), ("ray-ray", 400)):
        cloud = Triangulator(cal, method, 1.5)(corr)
        dist = world.distance_to_surface(cloud.points)
        rms = float(np.sqrt(np.mean(dist ** 2)))
        print(f"{method}: {len(cloud)} points, RMS distance to the true surface {rms:.4f} mm "
              f"({100 * rms / 600:.3f} % of 600 mm)")
        assert len(cloud) >= min_points
        assert rms <= 0.0005 * 600


def test_rig_with_a_grey_camera_is_refused(tmp_path):
    data = yaml.safe_load(RIG.read_text())
    data["camera"]["color"] = False
    with pytest.raises(Exception, match=r"the salvi1998 codec decodes colour frames; the camera is grey \(set camera.color: true\)"):
        parse_rig(data, RIG)


def test_the_projector_step_refuses_a_code_of_slits_in_one_line(tmp_path):
    """The grid codes slit pixels only: the wizard's projector step says to use a dense
    code (before it shows anything)."""
    from scanner.calibration import load_board
    from scanner.calibration.wizard import CalibrationWizard
    from scanner.errors import CalibrationError
    from sim.board_mover import SimStation

    rig = load_rig(CONFIGS / "sim-rig-salvi1998.yaml")
    board = load_board(CONFIGS / "boards" / "sim-checker-9x7-30mm.yaml")
    truth = SimWorld(rig).true_calibration()
    wiz = CalibrationWizard(rig, board, SimStation(rig, board), tmp_path, previous=truth,
                            say=lambda m: None)
    with pytest.raises(CalibrationError, match="salvi1998 codec codes only some pixels"):
        wiz.run(["projector"])


# ------------------------------------------------------------------ surface colour
def _white_minus_black(config) -> np.ndarray:
    """What the texture should be: white - black rendered without sensor noise."""
    quiet = config.model_copy(update={"cameras": {config.camera_name: config.camera.model_copy(
        update={"read_noise_dn": 0.0, "full_well_e": 1e12})}})
    world = SimWorld(quiet)
    w, h = config.projector.lens.size_wh
    levels = []
    for level in (255, 0):
        world.set_pattern(np.full((h, w, 3), level, np.uint8))
        levels.append(world.render(np.random.default_rng(0)).astype(np.float64))
    return levels[0] - levels[1]


def _colour_error(corr, truth, true_r, margin: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """On the slit pixels (the points' pixels) of whole lit bodies, ``margin`` px inside
    the frame, per channel: RMS of texture - (white - black) over the RMS of the latter,
    the mean difference over the mean (a bias), and the pixels' mask."""
    m = corr.valid & truth.pure & truth.lit
    m[:margin] = m[-margin:] = False
    m[:, :margin] = m[:, -margin:] = False
    diff = corr.texture.astype(np.float64)[m] - true_r[m]
    rms = np.sqrt(np.mean(diff ** 2, axis=0)) / np.sqrt(np.mean(true_r[m] ** 2, axis=0))
    return rms, diff.mean(axis=0) / true_r[m].mean(axis=0), m


def test_surface_colour_on_a_grey_plane(plane_scan):
    """The colour recovered from the one grid frame against white - black, and the unlit
    level against the black frame's."""
    codec, dec, corr, truth, world, cal = plane_scan
    data = yaml.safe_load(RIG.read_text())
    data["scene"] = {"ambient": 0.03, "objects": [{"kind": "plane", "size_mm": [2000, 2000],
                                                   "albedo": 0.8, "pose": {"translation_mm": [0, 0, 650]}}]}
    true_r = _white_minus_black(parse_rig(data, RIG))
    rms, bias, m = _colour_error(corr, truth, true_r)
    print(f"grey plane: texture RMS {rms.round(4)}, bias {bias.round(4)} of white - black "
          f"on {m.sum()} slit pixels")
    assert m.sum() > 15_000
    assert rms.max() <= 0.05 and np.abs(bias).max() <= 0.01
    assert corr.texture.dtype == np.uint8 and corr.ambient.shape == corr.texture.shape


@pytest.mark.slow
def test_surface_colour_on_a_coloured_plane_under_crosstalk():
    """Smoothly coloured albedo (blue to yellow), a warm ambient light and the projector's
    crosstalk (told to the codec): each slit measures two channels; the third comes from
    the slits beside it, so the error is larger than on grey."""
    data = yaml.safe_load(RIG.read_text())
    data["scene"] = {"ambient": 0.03, "ambient_color": [1.0, 0.9, 0.7], "objects": [{
        "kind": "plane", "size_mm": [2000, 2000],
        "pose": {"translation_mm": [0, 0, 650], "rotvec_deg": [0, 10, 0]},
        "texture": {"kind": "noise", "low": 0.4, "high": 0.9, "scale_mm": 300, "seed": 7,
                    "colors": [[0.3, 0.5, 0.9], [0.9, 0.8, 0.3]]}}]}
    config = parse_rig(data, RIG)
    codec, dec, corr, truth, world, cal = _scan(config)
    true_r = _white_minus_black(config)
    rms, bias, m = _colour_error(corr, truth, true_r)
    rb = corr.texture[..., 0][m].astype(float) / np.maximum(corr.texture[..., 2][m], 1)
    true_rb = true_r[..., 0][m] / true_r[..., 2][m]
    corr_rb = np.corrcoef(rb, true_rb)[0, 1]
    print(f"coloured plane: texture RMS {rms.round(4)}, bias {bias.round(4)} on {m.sum()} slit "
          f"pixels; R / B correlation {corr_rb:.4f} over {np.percentile(true_rb, [1, 99]).round(2)}")
    assert rms.max() <= 0.15 and np.abs(bias).max() <= 0.02
    assert np.percentile(true_rb, 1) < 0.7 and np.percentile(true_rb, 99) > 1.5 and corr_rb > 0.9
