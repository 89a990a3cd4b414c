"""The shipped configs: found with the package from any working directory, from a checkout,
an editable install or an installed wheel, and carried whole by the wheel."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from importlib.metadata import version
from pathlib import Path

import pytest

from scanner import ConfigError, load_rig, read_ply
from scanner.calibration.boards import load_board
from scanner.resources import configs_dir, find_config, shipped_names
from scanner.validation import load_artefact

from .conftest import CONFIGS, ROOT

# the checkout's parts that a wheel is built from
SOURCES = ("pyproject.toml", "README.md", "scanner", "sim", "drivers", "configs")


def python(args: list[str], cwd: Path, first: Path = ROOT, inherit: bool = True, timeout: float = 300):
    """Run this interpreter in ``cwd`` with ``first`` at the head of PYTHONPATH (this
    checkout by default), then the inherited PYTHONPATH unless ``inherit`` is False."""
    inherited = os.environ.get("PYTHONPATH", "").split(os.pathsep) if inherit else []
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(first), *filter(None, inherited)])}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def require_build_backend() -> None:
    """The wheel is built offline, without build isolation, so the backend that
    pyproject.toml names must be installed (the [test] extra has it). Missing fails in CI
    (CI=true) and skips elsewhere."""
    have = version("setuptools")
    if int(have.split(".")[0]) < 77:
        msg = f"setuptools {have} cannot build this pyproject.toml (>= 77: pip install -e '.[test]')"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg)
        pytest.skip(msg)


@pytest.fixture(scope="module")
def source_copy(tmp_path_factory) -> Path:
    """The checkout's sources in a temporary folder, so building leaves the checkout
    clean and no stale build/ folder can add files."""
    src = tmp_path_factory.mktemp("src")
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(ROOT / name, src / name)
    return src


@pytest.fixture(scope="module")
def wheel(source_copy, tmp_path_factory) -> Path:
    require_build_backend()
    dist = tmp_path_factory.mktemp("dist")
    res = python(["-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
                  "-w", str(dist), str(source_copy)], cwd=dist)
    assert res.returncode == 0, res.stdout + res.stderr
    (whl,) = dist.glob("scanner-*.whl")
    return whl


CHECK_INSTALLED = """
import sys
from pathlib import Path
import scanner
from scanner import load_rig
from scanner.resources import configs_dir, find_config
root = Path(sys.argv[1]).resolve()
assert Path(scanner.__file__).resolve().is_relative_to(root), scanner.__file__
assert configs_dir().resolve().is_relative_to(root), configs_dir()
rig = load_rig(find_config(None))
assert rig.name == "sim-desk" and rig.scene is not None
table = load_rig(find_config("sim-turntable"))
(mesh,) = [o.path for o in table.scene.objects if o.kind == "mesh"]
assert mesh.is_file() and mesh.resolve().is_relative_to(root), mesh
print("ok", configs_dir())
"""


def test_shipped_names_and_lookup_in_another_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert configs_dir() == CONFIGS
    assert shipped_names() == ["rig.example", "sim-rig", "sim-rig-phase", "sim-turntable"]
    assert "sim-two-plane-6x7-25mm" in shipped_names("board")
    assert find_config(None) == CONFIGS / "sim-rig.yaml"
    assert find_config("sim-turntable") == find_config("sim-turntable.yaml") == CONFIGS / "sim-turntable.yaml"
    assert find_config("sim-two-plane-6x7-25mm", "board") == CONFIGS / "boards" / "sim-two-plane-6x7-25mm.yaml"
    # a file in the working directory comes first; a path with a folder stays a path
    (tmp_path / "sim-turntable.yaml").write_text("name: mine\n")
    assert find_config("sim-turntable.yaml") == Path("sim-turntable.yaml")
    assert find_config("sub/sim-rig.yaml") == Path("sub/sim-rig.yaml")
    with pytest.raises(ConfigError, match=r"^nope: no such file, and no shipped rig of that name "
                                          r"\(shipped rigs: rig.example, sim-rig, sim-rig-phase, sim-turntable\)$"):
        find_config("nope")
    with pytest.raises(ConfigError, match="expected a board file or the name of a shipped board"):
        find_config("", "board")


def test_calibrate_defaults_resolve_from_another_folder(tmp_path, monkeypatch):
    res = python(["-m", "scanner", "calibrate", "--help"], cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    text = " ".join(res.stdout.split())
    assert "(default: sim-rig)" in text
    assert "(default: sim-checker-9x7-30mm)" in text and "(default: vdi2634)" in text
    monkeypatch.chdir(tmp_path)
    board = load_board(find_config(None, "board"))
    assert board.inner_corners == (9, 7) and board.square_mm == 30
    artefact = load_artefact(find_config(None, "artefact"))
    assert artefact is not None
    from sim.board_mover import SimStation  # the validate step's scene, found the same way

    station = SimStation(load_rig(find_config(None)), board, artefact=artefact)
    assert len(station.config_for("validate").scene.objects) == 3  # the rig's own, holding it


def test_unknown_rig_name_is_one_line_listing_the_shipped_ones(tmp_path):
    res = python(["-m", "scanner", "capture", "--rig", "sim-rigg", "--out", str(tmp_path / "s")],
                 cwd=tmp_path)
    assert res.returncode == 2
    assert res.stderr.strip() == ("scanner: error: sim-rigg: no such file, and no shipped rig of that "
                                  "name (shipped rigs: rig.example, sim-rig, sim-rig-phase, sim-turntable)")
    assert not (tmp_path / "s").exists()


def test_wheel_carries_every_package_and_config(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    configs = {f"scanner/configs/{p.relative_to(CONFIGS).as_posix()}" for p in CONFIGS.rglob("*")
               if p.is_file()}
    assert {"scanner/configs/sim-rig.yaml", "scanner/configs/objects/blob.ply"} <= configs
    assert configs <= names, sorted(configs - names)
    packages = {p.parent.relative_to(ROOT).as_posix() for top in ("scanner", "sim", "drivers")
                for p in (ROOT / top).rglob("__init__.py")}
    missing = sorted(p for p in packages if f"{p}/__init__.py" not in names)
    assert not missing, f"packages not in the wheel (list them in pyproject.toml): {missing}"
    assert not any(n.startswith(("configs/", "tests/")) for n in names)


def test_installed_wheel_finds_the_default_rig_from_another_folder(wheel, tmp_path):
    target = tmp_path / "site"
    res = python(["-m", "pip", "install", "--no-deps", "--no-index", "-q", "--target", str(target),
                  str(wheel)], cwd=tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    res = python(["-c", CHECK_INSTALLED, str(target)], cwd=elsewhere, first=target)
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.startswith("ok")


def test_editable_install_finds_the_configs(source_copy, tmp_path):
    require_build_backend()
    prefix = tmp_path / "prefix"
    # --ignore-installed: without it pip uninstalls this environment's own scanner first
    res = python(["-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-index", "-q",
                  "--ignore-installed", "--prefix", str(prefix), "-e", str(source_copy)], cwd=tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    site = sysconfig.get_path("purelib", vars={"base": str(prefix), "platbase": str(prefix)})
    # -S and no inherited PYTHONPATH: the new install's .pth first, then this environment's
    # packages (numpy, ...), so the environment's own scanner install cannot answer first
    boot = f"import site\nsite.addsitedir({site!r})\nsite.addsitedir({sysconfig.get_path('purelib')!r})\n"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    res = python(["-S", "-c", boot + CHECK_INSTALLED, str(source_copy)], cwd=elsewhere,
                 first=elsewhere, inherit=False)
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.startswith("ok")


@pytest.mark.slow
def test_capture_without_rig_scans_the_shipped_sim_rig_from_an_empty_folder(tmp_path):
    cwd = tmp_path / "empty"
    cwd.mkdir()
    out = tmp_path / "session"
    res = python(["-m", "scanner", "capture", "--out", str(out), "--quiet", "--no-frames"], cwd=cwd)
    assert res.returncode == 0, res.stderr
    cloud = read_ply(out / "scan.ply")
    assert 900_000 < len(cloud) <= 1280 * 1024  # as tests/test_session_cli.py: most pixels give a point
    assert list(cwd.iterdir()) == []  # nothing written to the working directory
