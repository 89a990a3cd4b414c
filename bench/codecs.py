"""The codec comparison table (issue 11): every registered built-in codec (and Gray
code's and phase shifting's variants, as bench/decode.py) scans the same sim scene, the
VDI/VDE 2634 validation scene, through its shipped rig file (the default sim rig's
devices and calibration, a colour camera for a colour code), triangulated as that rig
does, true calibration; and is timed decoding a 1280x1024 view (bench/decode.py's
``measure``: best of 15, with the floor of its own stack, one read pass, in the same run).

Prints per codec: frames, colour assumptions, moving-object tolerance (measured where a
scene with a moving body is there, ``configs/scenes/vdi2634-moving.yaml`` or
``--moving-scene PATH``: the RMS distance to the true surface, at the middle frame's
time, of the points on the moving body's pixels; else what the frame count and design
imply), 3D error (plane residual RMS after one 4-sigma trim, sphere radius errors of the
robust fit (scanner.fitting.fit_sphere_robust: a misidentified stripe's points do not
drag it), RMS distance of all points to the true surface, points) and decode speed (ms,
decode_ratio to its floor); then the table as Markdown, and one JSON line of all figures.

Run: .venv/bin/python bench/codecs.py [--quick] [--codec KIND] [--no-speed] [--moving-scene PATH]
(--quick: 5 timing repeats instead of 15; --codec: only that kind's variants; --no-speed:
the 3D figures only)
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import decode as decode_bench  # noqa: E402
from bench.common import cpu_name  # noqa: E402
from scanner.codecs.base import make_codec  # noqa: E402
from scanner.config import parse_rig  # noqa: E402
from scanner.fitting import fit_plane, fit_sphere_robust  # noqa: E402
from scanner.triangulation import Triangulator  # noqa: E402
from sim.capture import capture_view  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
MOVING_SCENE = CONFIGS / "scenes" / "vdi2634-moving.yaml"  # the validation scene, a sphere moving
# the shipped rig that scans each kind (others: the first configs/sim-rig-*.yaml of that kind)
RIGS = {"graycode": "sim-rig", "linesweep": "sim-rig-sweep", "phaseshift": "sim-rig-phase",
        "bcsl": "sim-rig-bcsl", "salvi1998": "sim-rig-salvi1998", "rainbow": "sim-rig-rainbow",
        "colorgray": "sim-rig-colorgray"}
MIN_SPHERE_POINTS = 50  # fewer on a sphere (a code of a few slits): no radius
FEW_POINTS = 1000  # a radius from fewer (a few slits or boundaries) says how many
# what each codec assumes of colour, and how it takes motion (design, not measured)
COLOUR = {
    "graycode": "none (grey or colour camera; decoded on the luminance)",
    "linesweep": "none",
    "phaseshift": "none",
    "bcsl": "colour camera; each channel must reflect its primary; crosstalk told for the texture",
    "salvi1998": "colour camera; slit hues must survive the surface colour (no reference frame)",
    "rainbow": "colour camera; every channel reflects some light; gamma and crosstalk told",
    "colorgray": "colour camera; every channel reflects some light; crosstalk told",
}
MOTION = {
    "graycode": "static: 44 frames (0.73 s at 60 Hz) must see one pose",
    "linesweep": "static: 28 frames",
    "phaseshift": "static: 50-51 frames; motion shifts the phase",
    "bcsl": "4 frames (67 ms): slow motion only",
    "salvi1998": "single shot: motion within one exposure",
    "rainbow": "3 frames (50 ms): slow motion only",
    "colorgray": "18 frames (0.3 s): slow motion at most",
}


def rig_for(params: dict, scene: dict | None = None):
    """The shipped rig that scans ``params``' kind, its codec section set to ``params`` over
    the rig's own settings (and its scene to ``scene`` where given)."""
    kind = params["kind"]
    name = RIGS.get(kind)
    if name is None:
        for path in sorted(CONFIGS.glob("sim-rig-*.yaml")):
            if yaml.safe_load(path.read_text())["scan"]["codec"].get("kind") == kind:
                name = path.stem
                break
    if name is None:
        return None
    data = yaml.safe_load((CONFIGS / f"{name}.yaml").read_text())
    data["scan"]["codec"].update(params)
    if scene is not None:
        data["scene"] = scene
    return name, parse_rig(data, CONFIGS / f"{name}.yaml")


def accuracy(cfg) -> dict:
    """One view of the validation scene with ``cfg``'s codec and triangulation, against
    the sim's truth: plane residual, sphere radii, distance to the true surface."""
    codec = make_codec(cfg.scan.codec)
    t0 = time.perf_counter()
    view = capture_view(cfg, codec)
    stack, world, calibration = view.stack, view.world, view.calibration
    truth = world.ground_truth()
    render_s = time.perf_counter() - t0
    size = tuple(cfg.projector.lens.size_wh)
    corr = codec.decode(stack, size)
    cloud = Triangulator(calibration, cfg.scan.triangulation.method,
                         cfg.scan.triangulation.max_gap_mm)(corr)
    ids = truth.object_id.ravel()[cloud.pixels]
    pure = truth.pure.ravel()[cloud.pixels]
    names = [b.name for b in world.bodies]

    def body(name: str) -> np.ndarray:
        return cloud.points[(ids == names.index(name)) & pure]

    sphere_points = [body(n) for n in ("sphere-left", "sphere-right")]
    spheres = [fit_sphere_robust(p) if len(p) >= MIN_SPHERE_POINTS else None
               for p in sphere_points]
    plane = fit_plane(body("plane"), trim_sigma=4.0)
    dist = world.distance_to_surface(cloud.points)
    body_rms = {}
    for name in names:
        d = dist[(ids == names.index(name)) & pure]
        body_rms[name] = float(np.sqrt(np.mean(d**2))) if len(d) else None
    return {"frames": len(stack.pattern_names), "method": cfg.scan.triangulation.method,
            "body_rms_mm": body_rms,
            "points": len(cloud), "plane_rms_mm": float(plane.rms),
            "sphere_points": [len(p) for p in sphere_points],
            "radius_error_mm": [None if s is None else float(s.radius - 25.0) for s in spheres],
            "sphere_form_mm": [None if s is None else float(s.rms) for s in spheres],
            "surface_rms_mm": float(np.sqrt(np.mean(dist**2))), "render_s": render_s}


def on_the_move(cfg) -> dict:
    """One view of a scene with moving bodies: the points on a moving body's pixels at the
    view's middle frame's time (its exposure's start), their RMS distance to the true
    surface then, and the frames' time span. A single frame sees the bodies where they
    are; a stack sees them move (the codec's still-scene test, where it has one, is not
    run: ``decode`` is called directly)."""
    codec = make_codec(cfg.scan.codec)
    view = capture_view(cfg, codec)
    stack, times, world, calibration = view.stack, view.times, view.world, view.calibration
    corr = codec.decode(stack, tuple(cfg.projector.lens.size_wh))
    cloud = Triangulator(calibration, cfg.scan.triangulation.method,
                         cfg.scan.triangulation.max_gap_mm)(corr)
    mid = float(times[len(times) // 2])
    truth = world.ground_truth(mid)  # the bodies at that time
    movers = [i for i, o in enumerate(cfg.scene.objects) if o.motion is not None]
    ids = truth.object_id.ravel()[cloud.pixels]
    on = np.isin(ids, movers) & truth.pure.ravel()[cloud.pixels]
    dist = world.distance_to_surface(cloud.points[on])
    return {"moving_points": int(on.sum()), "moving_rms_mm": float(np.sqrt(np.mean(dist**2)))
            if on.any() else None, "span_s": float(times[-1] - times[0]), "mid_s": mid,
            "movers": [cfg.scene.objects[i].name for i in movers]}


def moving(row: dict) -> str:
    """The moving-object column: measured where a moving scene was scanned, else design."""
    m = row.get("moving")
    if m is None:
        return row["motion"]
    if m["moving_rms_mm"] is None:
        return f"no points on the moving sphere ({m['span_s']:.2f} s of frames)"
    still = [row["body_rms_mm"].get(n) for n in m["movers"]]
    still_text = (f"; still {still[0]:.2f} mm" if len(still) == 1 and still[0] is not None else "")
    return (f"{m['moving_rms_mm']:.2f} mm RMS{still_text}, {m['moving_points']} points on the "
            f"moving sphere ({m['span_s']:.2f} s of frames)")


def radii(row: dict) -> str:
    """The two radius errors, or how many points the spheres had where too few to fit."""
    return " / ".join(f"{n} points" if e is None else
                      f"{e:+.3f} mm" + (f" ({n} points)" if n < FEW_POINTS else "")
                      for e, n in zip(row["radius_error_mm"], row["sphere_points"]))


def speed_text(row: dict, short: bool = False) -> str:
    if row["decode_ms"] is None:
        return "not timed"
    if short:
        return f"{row['decode_ms']:.1f} ms ({row['decode_ratio']:.1f})"
    return (f"{row['decode_ms']:.1f} ms (decode_ratio {row['decode_ratio']:.1f} to the "
            f"{row['floor_ms']:.1f} ms floor), with triangulation {row['decode_triangulate_ms']:.1f} ms")


def label(params: dict) -> str:
    extra = ",".join(f"{k}={v}" for k, v in params.items() if k != "kind")
    return params["kind"] + (f" ({extra})" if extra else "")


def main() -> None:
    quick = "--quick" in sys.argv[1:]
    if quick:
        decode_bench.REPEATS = 5
    only = sys.argv[sys.argv.index("--codec") + 1] if "--codec" in sys.argv[1:-1] else None
    speed_too = "--no-speed" not in sys.argv[1:]
    scene_path = (Path(sys.argv[sys.argv.index("--moving-scene") + 1])
                  if "--moving-scene" in sys.argv[1:-1] else MOVING_SCENE)
    moving_scene = yaml.safe_load(scene_path.read_text()) if scene_path.is_file() else None
    print(f"moving scene: {scene_path if moving_scene is not None else 'none (design text)'}")
    machine = {"machine": platform.machine(), "processor": cpu_name(), "python": platform.python_version(),
               "numpy": np.__version__}
    print("machine: " + ", ".join(f"{k} {v}" for k, v in machine.items()))
    rows = []
    for params, method in decode_bench.codec_variants():
        if only is not None and params["kind"] != only:
            continue
        found = rig_for(params)
        if found is None:
            print(f"{label(params)}: no shipped sim rig scans this kind; left out")
            continue
        rig_name, cfg = found
        acc = accuracy(cfg)
        row = {"codec": params, "rig": rig_name, **acc,
               "colour": COLOUR.get(params["kind"], "colour camera" if cfg.scan.codec.colour_only else "none"),
               "motion": MOTION.get(params["kind"], f"{acc['frames']} frames: static"),
               "moving": None if moving_scene is None else on_the_move(rig_for(params, moving_scene)[1]),
               "decode_ms": None, "floor_ms": None, "decode_ratio": None, "decode_triangulate_ms": None}
        if speed_too:
            speed = decode_bench.measure(1280, 1024, params, acc["method"])
            row.update(decode_ms=1e3 * speed["decode_s"], floor_ms=1e3 * speed["floor_s"],
                       decode_ratio=speed["decode_ratio"],
                       decode_triangulate_ms=1e3 * speed["decode_triangulate_s"])
        rows.append(row)
        print(f"{label(params)} [{rig_name}, {acc['method']}]: {acc['frames']} frames | plane "
              f"{acc['plane_rms_mm']:.3f} mm RMS | radius errors {radii(row)} | surface "
              f"{acc['surface_rms_mm']:.3f} mm, {acc['points']:,} points | moving: {moving(row)} | "
              f"decode {speed_text(row)}")
    print()
    print("| codec | frames | colour assumptions | moving objects | plane RMS | radius errors | "
          "surface RMS | decode 1280x1024 (decode_ratio) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for row in rows:
        print(f"| {label(row['codec'])} ({row['method']}) | {row['frames']} | {row['colour']} | "
              f"{moving(row)} | {row['plane_rms_mm']:.3f} mm | {radii(row)} | "
              f"{row['surface_rms_mm']:.3f} mm | {speed_text(row, short=True)} |")
    print(json.dumps({"bench": "codecs", **machine, "results": rows}))


if __name__ == "__main__":
    main()
