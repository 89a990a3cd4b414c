"""Compile every compiled kernel ahead of the first scan: a tiny sim scan with each
built-in codec, live (frame by frame) and offline (batch decode, of 8-bit frames and
of the same frames as 16-bit: some batch kernels compile a variant per sample type),
triangulated both ways, and decoded and triangulated in one pass where the codec has one
(grey and colour frames). numba caches what it compiles beside the modules, so the first
real scan after set-up does not pay for it. ``decode_view`` runs Gray code's still-scene
test first (scanner.codecs.motion_kernels), so that kernel compiles here too, and so does
two-camera stereo's matching (scanner.stereo_kernels, on a sub-pixel map) and the albedo
step's kernels (scanner.appearance) on the Gray code view. ``scripts/setup.sh`` runs
``python -m scanner.warmup``: the variants are shared between one process per core
(numba compiles on one thread; its cache files are written atomically, so two
processes compiling a shared kernel both leave a good entry)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
import time

TINY_CAMERA_WH = (320, 256)  # big enough for the stale-frame check (it counts changed pixels)


def codec_variants() -> list[dict]:
    """Parameters of every built-in codec and of their variants with kernels of their own."""
    from .plugins import BUILTIN_CODECS

    return [{"kind": kind} for kind in BUILTIN_CODECS] + [
        {"kind": "graycode", "edges": True}, {"kind": "phaseshift", "unwrap": "multifrequency", "steps": 8},
        {"kind": "colorgray", "edges": True}]


def tiny_rig(codec: dict):
    """The shipped sim rig with a tiny camera and the given codec (ray-plane: every codec
    takes it; the warm-up triangulates both ways itself), a colour camera for a code in
    colours."""
    from .codec_config import codec_config
    from .config import RigConfig, load_rig
    from .resources import find_config

    data = load_rig(find_config("sim-rig")).model_dump(mode="json")
    lens = data["cameras"]["camera"]["lens"]
    scale = TINY_CAMERA_WH[0] / lens["size_wh"][0]
    lens.update(size_wh=list(TINY_CAMERA_WH), fx=lens["fx"] * scale, fy=lens["fy"] * scale,
                cx=lens["cx"] * scale, cy=lens["cy"] * scale)
    data["scan"]["codec"] = codec
    data["scan"]["triangulation"]["method"] = "ray-plane"
    if codec_config(codec).colour_only:  # a colour code: a colour camera
        data["cameras"]["camera"]["color"] = True
    return RigConfig.model_validate(data)


def colour_stack(stack):
    """The same frames as 8-bit RGB (colour cameras' kernels take other array layouts)."""
    import numpy as np

    from .types import CaptureStack

    grey = stack.grey8().frames
    return CaptureStack(np.repeat(grey[..., None], 3, axis=3), stack.pattern_names)


def warm_up(say=print, part: int = 0, parts: int = 1) -> float:
    """Run the tiny scans (the variants ``part``, ``part + parts``, ... of
    ``codec_variants``; the ray tables in part 0); the seconds they took (mostly
    compiling, on a fresh checkout)."""
    import numpy as np

    from .codecs.base import make_codec
    from .config import TriangulationConfig
    from .controller import capture_frames
    from .pipeline import ScanPipeline
    from .rig import build_rig
    from .sync import capture_sequence
    from .types import CaptureStack

    t0 = time.perf_counter()
    for params in codec_variants()[part::parts]:
        t_variant = time.perf_counter()
        config = tiny_rig(params)
        codec = make_codec(params)
        with build_rig(config) as rig:
            size = rig.projector.size_wh
            seq = codec.generate(size)
            rig.projector.load(capture_sequence(seq))
            stack = capture_frames(rig, seq, config.scan.timeouts)  # renders, as a sim scan
            calibration = rig.calibration()
        live = codec.decoder(size, stack.shape)  # frame by frame, as a live scan
        for i in range(len(seq.names)):
            live.feed(i, stack.frames[i])
        maps = [live.result(), codec.decode(stack, size)]  # and batch, as 'scanner process'
        codec.decode(CaptureStack(stack.frames.astype(np.uint16) * 257, stack.pattern_names), size)
        for method in ("ray-ray", "ray-plane"):
            try:
                codec.config.check_triangulation(method)
            except ValueError:
                continue  # a code of columns only
            pipeline = ScanPipeline.for_scan(calibration, TriangulationConfig(method=method))
            points = [len(pipeline.view(0, 0.0, corr).cloud) for corr in maps]
            # decode and triangulate in one pass where the codec has one, grey and colour
            points += [len(pipeline.decode_view(0, 0.0, codec, frames, size, more_views=False).cloud)
                       for frames in (stack, colour_stack(stack))
                       if codec.decode_points(frames, size, pipeline.fused_triangulator())]
            say(f"warm-up: {params} {method}: {points[0]} points")
        if maps[1].subpixel and maps[1].v is not None:  # two-camera stereo's matching kernel
            say(f"warm-up: {params} stereo: {stereo_points(maps[1], calibration)} points")
        if params == {"kind": "graycode"}:
            say(f"warm-up: albedo: {warm_albedo(config, calibration, codec, stack, size)} pixels")
        say(f"warm-up: {params} took {time.perf_counter() - t_variant:.1f} s")
    if part == 0:
        from sim.lit_samples import warm as warm_sim_render

        warm_sim_render()  # the sim's fused render kernels, every variant
        stored = store_default_ray_tables()
        if stored is not None:
            say(f"warm-up: the shipped sim rig's ray tables stored in {stored}")
    return time.perf_counter() - t0


def stereo_points(corr, calibration) -> int:
    """Match a sub-pixel map against itself as seen from a camera 100 mm aside (compiles
    scanner.stereo_kernels; the points themselves mean nothing)."""
    import numpy as np

    from .stereo import StereoPair, triangulate_stereo

    b_from_a = np.eye(4)
    b_from_a[0, 3] = -100.0
    pair = StereoPair("a", "b", calibration.camera, calibration.camera, b_from_a)
    return len(triangulate_stereo(corr, corr, pair, 1e9))


def warm_albedo(config, calibration, codec, stack, size) -> int:
    """The albedo step (scanner.appearance: its least squares pass, per sample type and
    channels, and the normals' fit) on a tiny view, grey 8- and 16-bit and colour."""
    import numpy as np

    from .appearance.view_albedo import AlbedoStep, albedo_settings
    from .appearance_config import AlbedoConfig
    from .config import TriangulationConfig
    from .pipeline import ScanPipeline
    from .types import CaptureStack

    settings = albedo_settings(AlbedoConfig(), config.model_dump(mode="json"), calibration,
                               codec.params())
    pipeline = ScanPipeline.for_scan(calibration, TriangulationConfig(method="ray-plane"),
                                     albedo=AlbedoStep(calibration, settings))
    wide = CaptureStack(stack.frames.astype(np.uint16) * 257, stack.pattern_names)
    views = [pipeline.decode_view(0, 0.0, codec, frames, size, more_views=False)
             for frames in (stack, wide, colour_stack(stack))]
    return int(views[0].albedo.stats["albedo_pixels"])


def store_default_ray_tables() -> Path | None:
    """Build the shipped default sim rig's ray tables into the disk cache (so the first
    'scanner capture' reads them); the cache file, or None when the cache is off."""
    from . import ray_store
    from .config import load_rig
    from .resources import find_config
    from .rig import build_rig
    from .triangulation import ray_key, ray_tables

    with build_rig(load_rig(find_config(None))) as rig:
        calibration = rig.calibration()
    ray_tables(calibration)
    path = ray_store.entry_path(ray_key(calibration))
    return path if path is not None and path.is_file() else None


def warm_up_in_parallel(parts: int) -> tuple[float, list[str]]:
    """``warm_up`` split between ``parts`` child processes; the seconds it took and
    each part's output. A part that fails raises RuntimeError with its last lines."""
    t0 = time.perf_counter()
    children = [subprocess.Popen([sys.executable, "-m", "scanner.warmup", "--part", f"{k}/{parts}"],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                for k in range(parts)]
    outputs = []
    try:
        for child in children:
            outputs.append(child.communicate()[0])
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
                child.wait()
    for k, (child, text) in enumerate(zip(children, outputs)):
        if child.returncode != 0:
            tail = "\n".join(text.strip().splitlines()[-15:])
            raise RuntimeError(f"warm-up part {k}/{parts} failed (exit {child.returncode}):\n{tail}")
    return time.perf_counter() - t0, outputs


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) == 2 and args[0] == "--part":  # one child of warm_up_in_parallel
        part, parts = (int(v) for v in args[1].split("/"))
        seconds = warm_up(part=part, parts=parts)
        print(f"warm-up: part {part}/{parts} done ({seconds:.1f} s)")
        return 0
    parts = max(1, min(len(codec_variants()), len(os.sched_getaffinity(0))))
    if parts == 1:
        seconds = warm_up()
    else:
        try:
            seconds, outputs = warm_up_in_parallel(parts)
        except RuntimeError as e:
            print(f"warm-up: {e}", file=sys.stderr)
            return 1
        for text in outputs:
            print(text, end="")
    print(f"warm-up: compiled kernels ready ({seconds:.1f} s, {parts} processes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
