"""What a scan will need in memory, estimated from the rig file before anything is
allocated, so that an absurd camera or projector size is refused with one line instead
of failing deep inside a capture (or being killed by the system)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .codecs.base import make_codec
from .config import RigConfig
from .errors import ConfigError

GIB = 1024**3
PER_PIXEL_WORK_BYTES = 160  # decode maps, rays, points and normals of one camera pixel
# The sim renderer, measured (tracemalloc's peak of a view's capture less its frames, the
# emission cache emptied first; default sim rig): 222 MB with a 160x129 camera, 257 at
# 480x385, 291 at 640x513, 544 at 1280x1024 and 1185 at 1920x1536 (supersampling 2;
# 53-98 bytes a camera supersample more: ray casts, lit-sample maps and their int64
# temporaries, unlit planes kept per view, the frame's float planes); a 2560x1600
# projector instead of 1280x800 adds 122 MB (40 bytes a projector pixel: the emission in
# the making); besides, whatever the camera, the emission cache (sim/emission_cache.py:
# a float32 plane a pattern, 180 MB for Gray code's 44 at 1280x800, capped at 256 MB).
SIM_BYTES_PER_SAMPLE = 100
SIM_BYTES_PER_PROJECTOR_PIXEL = 48
SIM_FIXED_BYTES = 256 << 20
STACKS_IN_FLIGHT = 2  # frame stacks of a scan (scanner.controller's pool holds as many)


def section_size_wh(section: Any) -> tuple[int, int] | None:
    """A device section's image size: its lens's (sim devices) or its own ``size_wh``."""
    lens = getattr(section, "lens", None)
    size = getattr(lens, "size_wh", None) or getattr(section, "size_wh", None)
    return tuple(size) if size is not None else None


def scan_memory_bytes(config: RigConfig) -> int:
    """Bytes a scan of ``config`` holds at its peak: the projector's patterns, two views'
    frame stacks (one being captured while the last is decoded and written; with HDR,
    each exposure's pass of the view being captured, and its fused stack, besides the
    fused stack being decoded), per-pixel work, and for a sim camera the renderer's
    work per supersample and its emission cache; each of them per camera on a stereo rig
    (same-sized cameras)."""
    cam = config.camera
    cam_wh = section_size_wh(cam) or (1920, 1200)
    proj_wh = section_size_wh(config.projector) or (1920, 1080)
    n = len(make_codec(config.scan.codec).pattern_names(proj_wh))
    channels = 3 if getattr(cam, "color", False) else 1
    depth = 2 if getattr(cam, "bit_depth", 8) > 8 else 1
    pixels = cam_wh[0] * cam_wh[1]
    total = n * proj_wh[0] * proj_wh[1]  # the pattern sequence, 8-bit
    stacks = STACKS_IN_FLIGHT + (len(config.scan.hdr.exposures_us) if config.scan.hdr else 0)
    cameras = len(config.cameras)  # a stereo rig holds each view's stacks per camera
    total += cameras * (stacks * n * pixels * channels * depth + 2 * pixels * PER_PIXEL_WORK_BYTES)
    if cam.kind == "sim":
        s = getattr(cam, "supersampling", 1)
        total += (cameras * SIM_BYTES_PER_SAMPLE * pixels * s * s
                  + SIM_BYTES_PER_PROJECTOR_PIXEL * proj_wh[0] * proj_wh[1] + SIM_FIXED_BYTES)
    return int(total)


def available_memory_bytes() -> int | None:
    """Memory the system can give without swapping (Linux MemAvailable); None elsewhere."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_memory(config: RigConfig, source: Path) -> None:
    """ConfigError when a scan of ``config`` cannot fit in this machine's free memory."""
    need, have = scan_memory_bytes(config), available_memory_bytes()
    if have is not None and need > have:
        cam = section_size_wh(config.camera)
        proj = section_size_wh(config.projector)
        raise ConfigError(f"{source}: a scan with a {cam[0]}x{cam[1]} camera and a {proj[0]}x{proj[1]} "
                          f"projector needs about {need / GIB:.1f} GiB of memory; {have / GIB:.1f} GiB "
                          "is free (check the size_wh of both)")
