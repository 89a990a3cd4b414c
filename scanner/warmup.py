"""Compile every compiled kernel ahead of the first scan: a tiny sim scan with each
built-in codec, live (frame by frame) and offline (batch decode), triangulated both
ways. numba caches what it compiles beside the modules, so the first real scan after
set-up does not pay for it. ``scripts/setup.sh`` runs ``python -m scanner.warmup``."""

from __future__ import annotations

import sys
import time

TINY_CAMERA_WH = (320, 256)  # big enough for the stale-frame check (it counts changed pixels)


def codec_variants() -> list[dict]:
    """Parameters of every built-in codec and of their variants with kernels of their own."""
    from .plugins import BUILTIN_CODECS

    return [{"kind": kind} for kind in BUILTIN_CODECS] + [
        {"kind": "graycode", "edges": True}, {"kind": "phaseshift", "unwrap": "multifrequency", "steps": 8}]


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
    if codec_config(codec).needs_color():  # a colour code: a colour camera
        data["cameras"]["camera"]["color"] = True
    return RigConfig.model_validate(data)


def warm_up(say=print) -> float:
    """Run the tiny scans; the seconds they took (mostly compiling, on a fresh checkout)."""
    from .codecs.base import make_codec
    from .config import TriangulationConfig
    from .controller import capture_frames
    from .pipeline import ScanPipeline
    from .rig import build_rig
    from .sync import capture_sequence

    t0 = time.perf_counter()
    for params in codec_variants():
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
        for method in ("ray-ray", "ray-plane"):
            try:
                codec.config.check_triangulation(method)
            except ValueError:
                continue  # a code of columns only
            pipeline = ScanPipeline.for_scan(calibration, TriangulationConfig(method=method))
            points = [len(pipeline.view(0, 0.0, corr).cloud) for corr in maps]
            say(f"warm-up: {params} {method}: {points[0]} points")
    return time.perf_counter() - t0


def main() -> int:
    seconds = warm_up()
    print(f"warm-up: compiled kernels ready ({seconds:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
