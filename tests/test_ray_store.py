"""The ray tables' disk cache: a fresh process reads what an earlier one built, equal to
the last bit; damaged or foreign files are rebuilt; no cache folder, or an unwritable
one, only costs the build."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from scanner import ray_store, triangulation
from scanner.triangulation import RayTables, ray_key, ray_tables
from sim.world import SimWorld

from .conftest import ROOT


def scaled(lens, factor: float):
    w, h = lens.size_wh
    return lens.model_copy(update={"size_wh": (int(w * factor), int(h * factor)), "fx": lens.fx * factor,
                                   "fy": lens.fy * factor, "cx": lens.cx * factor, "cy": lens.cy * factor})


@pytest.fixture()
def calibration(default_rig):
    """The default rig's true calibration with both lenses at a quarter of their size
    (tables built in milliseconds)."""
    cal = SimWorld(default_rig).true_calibration()
    cam = cal.reference.model_copy(update={"lens": scaled(cal.camera, 0.25)})
    return cal.model_copy(update={"cameras": {cal.reference_name: cam},
                                  "projector": scaled(cal.projector, 0.25)})


@pytest.fixture()
def own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SCANNER_CACHE_DIR", str(tmp_path / "cache"))
    triangulation._ray_cache.clear()
    yield tmp_path / "cache" / "rays"
    triangulation._ray_cache.clear()


def same(a: RayTables, b: RayTables) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a.arrays().values(), b.arrays().values()))


def test_tables_are_stored_and_read_back_bit_for_bit(calibration, own_cache):
    built = ray_tables(calibration)
    files = list(own_cache.glob("*.npz"))
    assert len(files) == 1 and files[0] == ray_store.entry_path(ray_key(calibration))
    triangulation._ray_cache.clear()  # as a new process
    read = ray_tables(calibration)
    assert read is not built and same(read, built) and read.curved == built.curved
    assert not read.cam.flags.writeable and read.proj_rays.shape == built.proj_rays.shape
    assert same(read, RayTables.of(calibration))


def test_a_damaged_or_foreign_file_is_rebuilt(calibration, own_cache):
    ray_tables(calibration)
    path = ray_store.entry_path(ray_key(calibration))
    good = path.read_bytes()
    for bad in (good[: len(good) // 2], b"not a zip file", None):
        if bad is None:  # a valid file whose arrays do not fit the calibration
            np.savez(path, cam=np.zeros((3, 4), np.float32))
        else:
            path.write_bytes(bad)
        triangulation._ray_cache.clear()
        tables = ray_tables(calibration)
        assert same(tables, RayTables.of(calibration))
        assert path.read_bytes() == good  # and stored again whole


def test_cache_off_or_unwritable_builds_without_it(calibration, tmp_path, monkeypatch):
    monkeypatch.setenv("SCANNER_CACHE_DIR", "off")
    triangulation._ray_cache.clear()
    assert ray_store.entry_path(ray_key(calibration)) is None
    assert same(ray_tables(calibration), RayTables.of(calibration))
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder would go")
    monkeypatch.setenv("SCANNER_CACHE_DIR", str(blocker))
    triangulation._ray_cache.clear()
    assert same(ray_tables(calibration), RayTables.of(calibration))
    triangulation._ray_cache.clear()


def test_only_the_newest_calibrations_are_kept(calibration, own_cache):
    lenses = []
    for k in range(ray_store.KEEP + 2):
        cam = calibration.reference.model_copy(update={"lens": calibration.camera.model_copy(
            update={"fx": calibration.camera.fx + k})})
        cal = calibration.model_copy(update={"cameras": {calibration.reference_name: cam}})
        ray_tables(cal)
        lenses.append(ray_store.entry_path(ray_key(cal)))
        os.utime(lenses[-1], (1e9 + k, 1e9 + k))  # distinct ages, oldest first
    kept = sorted(own_cache.glob("*.npz"))
    assert sorted(lenses[-ray_store.KEEP:]) == kept


def test_a_fresh_process_reads_the_tables_another_built(calibration, own_cache, tmp_path):
    ray_tables(calibration)
    saved = tmp_path / "calibration.json"
    saved.write_text(calibration.model_dump_json())
    code = ("import sys; sys.path.insert(0, {root!r}); import scanner.triangulation as T; "
            "from scanner.calibration.model import Calibration; "
            "cal = Calibration.model_validate_json(open({saved!r}).read()); "
            "T.RayTables.of = None; "  # building them would fail: they must come from the disk
            "print(T.ray_tables(cal).cam.shape)")
    out = subprocess.run([sys.executable, "-c", code.format(root=str(ROOT), saved=str(saved))],
                         capture_output=True, text=True, env={**os.environ})
    assert out.returncode == 0, out.stderr
    w, h = calibration.camera.size_wh
    assert out.stdout.strip() == str((3, w * h))
