"""Rig backends (what the devices of one rig share) passed to the drivers that declare
them; the sim devices on their world's sim clock (nothing sleeps, exposure and travel
take sim time)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from scanner import build_rig, load_rig
from scanner.clock import SimClock, device_clock
from scanner.config import parse_rig
from scanner.errors import ConfigError, DeviceTimeoutError
from scanner.rig import build_device
from scanner.types import PatternSequence
from sim.world import SimWorld

from .conftest import CONFIGS


def test_the_sim_devices_share_one_world_and_its_clock():
    cfg = load_rig(CONFIGS / "sim-turntable.yaml")
    rig = build_rig(cfg)
    world = rig.backend(SimWorld)
    assert rig.camera.world is rig.projector.world is rig.turntable.world is world
    assert device_clock(rig.camera) is device_clock(rig.projector) is world.clock
    assert rig.calibration().source == "sim-truth"  # asked of the world
    with pytest.raises(ConfigError, match="this rig has no SimClock .its devices share: SimWorld"):
        rig.backend(SimClock)


def test_sim_time_passes_without_sleeping():
    cfg = load_rig(CONFIGS / "sim-turntable.yaml")
    cfg = cfg.model_copy(update={"projector": cfg.projector.model_copy(
        update={"latency_s": 0.05, "frame_period_s": 0.02})})
    rig = build_rig(cfg)
    clock = rig.backend(SimWorld).clock
    w, h = rig.projector.size_wh
    seq = PatternSequence(np.stack([np.zeros((h, w), np.uint8), np.full((h, w), 255, np.uint8)]),
                          ("black", "white"))
    wall = time.monotonic()
    with rig:
        rig.projector.load(seq)
        t0 = clock.now()
        t = rig.turntable.move_to(np.radians(90), 10.0)  # 1 s at 90 deg/s
        assert t == pytest.approx(np.radians(90)) and clock.now() == pytest.approx(t0 + 1.0)
        with pytest.raises(DeviceTimeoutError):
            rig.turntable.move_to(0.0, 0.5)  # 1 s of travel
        rig.projector.show(0, 1.0)
        rig.camera.grab(clock.now() + 1.0, 2.0)  # dark settled
        t_swap = rig.projector.show(1, 1.0)
        assert t_swap == clock.now()
        early = rig.camera.grab(t_swap + 0.01, 1.0)  # the latency has not passed: still dark
        late = rig.camera.grab(t_swap + 100.0, 101.0)  # 100 s later, at once
        assert early.t_start == pytest.approx(t_swap + 0.01)
        assert late.t_end - late.t_start == pytest.approx(rig.camera.exposure_us * 1e-6)
        assert np.count_nonzero(late.image.astype(int) - early.image > 30) > 10_000
        with pytest.raises(DeviceTimeoutError, match="sim time is"):
            rig.camera.grab(clock.now() + 10.0, 5.0)
    assert time.monotonic() - wall < 60.0  # no 102 s of sleeping (rendering is what takes time)


def test_drivers_get_the_backend_they_declare_and_others_none(monkeypatch):
    """Third-party drivers are built as Driver(settings, rig_config, backend): a declared
    ``backend_class`` is built once per rig and shared; no declaration gives None."""
    seen = []

    class Bus:
        def __init__(self, rig_config) -> None:
            self.rig_config = rig_config

    class OnBus:
        backend_class = Bus

        def __init__(self, settings, rig_config, backend) -> None:
            seen.append(backend)

    class Alone:
        def __init__(self, settings, rig_config, backend) -> None:
            seen.append(backend)

    import scanner.rig

    classes = {"camera": OnBus, "projector": OnBus, "turntable": Alone}
    monkeypatch.setattr(scanner.rig, "driver_class", lambda role, kind: classes[role])
    cfg = load_rig(CONFIGS / "sim-turntable.yaml")
    rig = scanner.rig.build_rig(cfg)
    assert isinstance(seen[0], Bus) and seen[1] is seen[0] and seen[2] is None
    assert rig.backend(Bus) is seen[0] and seen[0].rig_config is cfg
    with pytest.raises(ConfigError, match="sim-truth"):  # a Bus knows no true calibration
        rig.calibration()


def test_a_sim_turntable_beside_real_devices_is_a_config_error(tmp_path):
    import yaml

    data = yaml.safe_load((CONFIGS / "rig.example.yaml").read_text())
    data["turntable"] = {"kind": "sim", "axis": {"point_mm": [0, 50, 650], "direction": [0, -1, 0]}}
    data["scene"] = str(CONFIGS / "scenes" / "vdi2634.yaml")
    cfg = parse_rig(data, tmp_path / "rig.yaml")
    with pytest.raises(ConfigError, match="turntable: SimWorld needs a sim camera and a sim projector"):
        build_device("turntable", cfg.turntable, cfg, {})
