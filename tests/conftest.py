"""Shared fixtures: the default sim rig scanned once per test session, its ground truth,
and the real captures in ../shared/data."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

# One compute thread per core between the xdist workers (CI: 2 workers on 2 cores, one
# thread each; two workers of 2 threads each oversubscribe the cores). Set before numba,
# OpenCV, OpenBLAS or Open3D's OpenMP read them (at import or first use), and inherited
# by the CLI's subprocesses; a value already set wins. tests/test_threads.py runs the
# parallel kernels on 2 threads against 1, since the rest of the suite no longer does.
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0") or 0)
if _WORKERS > 0:
    _THREADS = str(max(1, (os.cpu_count() or 1) // _WORKERS))
    for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OPENCV_FOR_THREADS_NUM"):
        os.environ.setdefault(_var, _THREADS)

import pytest  # noqa: E402

from scanner import load_rig  # noqa: E402
from scanner.codecs import GrayCodeCodec  # noqa: E402
from scanner.types import CaptureStack  # noqa: E402
from sim.capture import capture_view  # noqa: E402

# the ray tables' disk cache of this test run: its own folder, removed at the end (the
# CLI's subprocesses inherit it), so tests neither read nor fill the user's cache
_CACHE = tempfile.mkdtemp(prefix="scanner-test-cache-")
os.environ["SCANNER_CACHE_DIR"] = _CACHE
atexit.register(shutil.rmtree, _CACHE, True)

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
SHARED_DATA = ROOT.parent / "shared" / "data"


# The slowest files, slowest first (a full run's per-file times, one thread a worker,
# under load: 342 s test_registration down to 28 s test_stereo, of 1874 s in all). pytest-xdist
# (``--dist loadfile``) hands each worker the next file in collection order as it frees
# up, so the long files go first and the last ones to run are short: the two workers end
# close together instead of one waiting on the other's long file. The rest keep their order.
SLOW_FILES_FIRST = ("test_registration.py", "test_merge_accuracy.py", "test_faults.py",
                    "test_calibration_sim.py", "test_mesh.py", "test_planning.py",
                    "test_calibration_faults.py", "test_brdf.py", "test_concave.py",
                    "test_calibration_steps.py", "test_motion.py", "test_viewer.py",
                    "test_salvi1998.py", "test_colorgray.py", "test_offline_real.py",
                    "test_texture_blend.py", "test_fuzz_inputs.py", "test_stereo.py")


def pytest_collection_modifyitems(items: list) -> None:
    """The tests of SLOW_FILES_FIRST first, in that order (a stable sort: each file's own
    order kept)."""
    rank = {name: k for k, name in enumerate(SLOW_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


def require_shared(name: str) -> Path:
    """A data set in ../shared/data: missing fails in CI (CI=true), skips elsewhere."""
    path = SHARED_DATA / name
    if not path.is_dir():
        msg = f"real data {path} not found (it lives in ../shared/data beside the checkout)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    return path


@dataclass
class SimCapture:
    """One view of the default sim rig: frames, codec, ground truth and calibration."""

    config: object
    stack: CaptureStack
    codec: GrayCodeCodec
    projector_size: tuple[int, int]
    truth: object
    world: object
    calibration: object


@pytest.fixture(scope="session")
def default_rig():
    return load_rig(CONFIGS / "sim-rig.yaml")


def half_size_rig_data(name: str) -> dict:
    """A shipped sim rig file's mapping (``configs/NAME``) with its camera at half size (same
    field of view), one ray a pixel and its mesh objects' paths made absolute, so the copy
    can be written anywhere: the quick turntable scans of the end-to-end tests."""
    import yaml

    data = yaml.safe_load((CONFIGS / name).read_text())
    lens = data["camera"]["lens"]
    lens["size_wh"] = [v // 2 for v in lens["size_wh"]]
    for k in ("fx", "fy", "cx", "cy"):
        lens[k] *= 0.5
    data["camera"]["supersampling"] = 1
    for obj in data["scene"]["objects"]:
        if obj.get("kind") == "mesh":
            obj["path"] = str((CONFIGS / obj["path"]).resolve())
    return data


def capture_sim(cfg, codec) -> SimCapture:
    """One view of ``codec``'s patterns through the sim devices of ``cfg`` (as a scan
    captures it, sync flashes included), with the view's truth."""
    view = capture_view(cfg, codec)
    return SimCapture(cfg, view.stack, codec, tuple(cfg.projector.lens.size_wh),
                      view.world.ground_truth(), view.world, view.calibration)


@pytest.fixture(scope="session")
def sim_capture(default_rig) -> SimCapture:
    """Capture the default rig's 44 frames through the sim devices (as a scan does)."""
    return capture_sim(default_rig, GrayCodeCodec(default_rig.scan.codec))


def install_plugin(site: Path, monkeypatch, package: str, source: str, group: str,
                   entry: str) -> Path:
    """A package ``package`` (one module, ``source``) installed under ``site`` with one
    entry point ``entry`` ("name = module:Class") in ``group``, as pip would, and put on
    sys.path for the test."""
    import importlib

    module = package.replace("-", "_")
    (site / module).mkdir(parents=True)
    (site / module / "__init__.py").write_text(source)
    dist = site / f"{module}-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {package}\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(f"[{group}]\n{entry}\n")
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    return site


def _need(what: str) -> None:
    """A tool the window tests need: missing fails in CI (setup installs it), skips elsewhere."""
    msg = f"{what} not available (scripts/setup.sh installs it)"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(msg)
    pytest.skip(msg)


@pytest.fixture(scope="session")
def xvfb():
    """A virtual X display (Xvfb, 1280x800, 24 bit) for the window projector; DISPLAY is
    set to it for the rest of the session. Yields the display name."""
    import shutil
    import subprocess

    exe = shutil.which("Xvfb")
    if exe is None:
        _need("Xvfb")
    read_fd, write_fd = os.pipe()
    proc = subprocess.Popen([exe, "-displayfd", str(write_fd), "-screen", "0", "1280x800x24",
                             "-nolisten", "tcp", "-noreset"], pass_fds=(write_fd,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    os.close(write_fd)
    with os.fdopen(read_fd) as f:  # Xvfb writes its display number once it accepts clients
        number = f.readline().strip()
    if not number:
        proc.kill()
        pytest.fail(f"Xvfb did not start: {proc.stderr.read().decode(errors='replace')[-500:]}")
    old = os.environ.get("DISPLAY")
    os.environ["DISPLAY"] = f":{number}"
    try:
        yield f":{number}"
    finally:
        if old is None:
            os.environ.pop("DISPLAY", None)
        else:
            os.environ["DISPLAY"] = old
        proc.terminate()
        proc.wait(timeout=10)
