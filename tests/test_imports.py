"""The import structure: layers that import downward only, no import cycle, and every
module importable on its own whatever its package ``__init__`` files re-export.

The static graph has an edge for every module-level import (TYPE_CHECKING blocks aside)
to the module it names, and also to each package ``__init__`` that importing it runs
first (``import a.b.c`` runs ``a.b``'s ``__init__``), except the importer's own ancestors
(initialised before it). A cycle in that graph is what makes "partially initialized
module" errors depend on import order."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("scanner", "drivers", "sim")

# DESIGN.md's layers: 1 models, 2 algorithms, 3 devices, 4 workflows, 5 the CLI. A module
# may import its own layer or lower ones. drivers/ and sim/ are devices (layer 3).
LAYERS = {
    1: ["scanner.errors", "scanner.version", "scanner.lazy_exports", "scanner.types", "scanner.clock", "scanner.geometry",
        "scanner.optics", "scanner.optics_kernels", "scanner.ply", "scanner.files", "scanner.frames", "scanner.point_buffers", "scanner.resources", "scanner.yamlio",
        "scanner.plugins", "scanner.calibration.model",
        "scanner.calibration.boards", "scanner.calibration.opencv_io", "scanner.config",
        "scanner.calibration.calibration_names", "scanner.calibration.calibration_files",
        "scanner.capture_folder",
        "scanner.device_config", "scanner.scene_config", "scanner.codec_config", "scanner.stage_config",
        "scanner.session",
        "scanner.framefile", "scanner.frame_writer", "scanner.mesh_config", "scanner.brdf_config",
        "scanner.planning_config", "scanner.view_maps",
        "scanner.appearance_config", "scanner.appearance", "scanner.appearance.albedo_png"],
    2: ["scanner.kernels", "scanner.codecs", "scanner.codecs.linesweep", "scanner.codecs.sweep_kernels",
        "scanner.triangulation", "scanner.ray_store", "scanner.fitting", "scanner.stereo",
        "scanner.stereo_kernels", "scanner.calibration.stereo_pair",
        "scanner.sampling", "scanner.sync", "scanner.hdr", "scanner.validation", "scanner.pipeline", "scanner.memory_budget", "scanner.calibration",
        "scanner.calibration.detection", "scanner.calibration.solve",
        "scanner.codecs.phaseshift", "scanner.codecs.phase_kernels", "scanner.codecs.sequences",
        "scanner.codecs.salvi1998", "scanner.codecs.grid_pattern", "scanner.codecs.grid_decode",
        "scanner.codecs.grid_kernels", "scanner.codecs.grid_colour",
        "scanner.codecs.bcsl", "scanner.codecs.bcsl_kernels", "scanner.codecs.stripe_layout",
        "scanner.codecs.motion", "scanner.codecs.motion_kernels",
        "scanner.codecs.stripe_boundary", "scanner.codecs.stripe_kernels",
        "scanner.codecs.colour_mix", "scanner.codecs.rainbow", "scanner.codecs.rainbow_kernels",
        "scanner.codecs.colorgray", "scanner.codecs.colorgray_kernels",
        "scanner.calibration.response", "scanner.calibration.salvi1998",
        "scanner.calibration.turntable_axis", "scanner.calibration.exposure",
        "scanner.calibration.report", "scanner.calibration.pose_solver", "scanner.meshing",
        "scanner.export", "scanner.registration", "scanner.registration.clouds",
        "scanner.registration.pairwise", "scanner.registration.coarse", "scanner.registration.verify",
        "scanner.registration.pulli", "scanner.registration.axis_model",
        "scanner.registration.posegraph", "scanner.registration.graph", "scanner.registration.register",
        "scanner.registration.stage", "scanner.scan_stages",
        "scanner.appearance.brdf", "scanner.appearance.material_regions", "scanner.appearance.photometric", "scanner.appearance.view_cast",
        "scanner.planning", "scanner.planning.visibility", "scanner.planning.coverage",
        "scanner.planning.propose", "scanner.model_files",
        "scanner.appearance.albedo", "scanner.appearance.irradiance",
        "scanner.appearance.surface_normals", "scanner.appearance.view_albedo",
        "scanner.appearance.texture_blend"],
    3: ["scanner.protocols", "scanner.device", "scanner.rig", "scanner.controller", "scanner.display",
        "scanner.calibration.latency", "scanner.calibration.station", "drivers", "sim",
        "scanner.preview", "scanner.mesh_session", "scanner.brdf_session"],
    4: ["scanner.calibration.wizard", "scanner.calibration.offline", "scanner.capture_processing",
        "scanner.processing", "scanner.register_session", "scanner.warmup", "scanner.frame_export",
        "scanner.acquisition", "scanner.viewer"],
    5: ["scanner.cli", "scanner.__main__", "scanner"],
}


def _modules(root: Path) -> dict[str, Path]:
    out = {}
    for top in PACKAGES:
        for p in sorted((root / top).rglob("*.py")):
            parts = list(p.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


def _imports(name: str, path: Path, mods: dict[str, Path]) -> list[tuple[str, str | None]]:
    """(module imported, name taken from it or None) for each module-level import."""
    is_pkg = path.name == "__init__.py"
    found = []
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.dump(node.test):
            continue
        if isinstance(node, ast.Import):
            found += [(a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                base_name = ".".join(base + ([node.module] if node.module else []))
            else:
                base_name = node.module or ""
            for a in node.names:
                sub = f"{base_name}.{a.name}"
                found.append((sub, None) if sub in mods else (base_name, a.name))
    return found


def _owner(target: str, mods: dict[str, Path]) -> str | None:
    while target and target not in mods and "." in target:
        target = target.rsplit(".", 1)[0]
    return target if target in mods else None


def _graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Explicit edges plus the package ``__init__`` files each import runs first."""
    g: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        for target, _ in _imports(m, p, mods):
            t = _owner(target, mods)
            while t:
                if t != m and not m.startswith(t + "."):
                    g[m].add(t)
                t = t.rsplit(".", 1)[0] if "." in t else None
                t = t if t in mods else None
    return g


def _explicit(mods: dict[str, Path]) -> dict[str, set[str]]:
    g: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        for target, _ in _imports(m, p, mods):
            t = _owner(target, mods)
            if t and t != m and not m.startswith(t + "."):
                g[m].add(t)
    return g


def _cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (iterative Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on, stack, out, counter = set(), [], [], [0]
    for root in g:
        if root in index:
            continue
        work = [(root, iter(sorted(g[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(g[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def _layer(module: str) -> int:
    best, depth = None, -1
    for layer, names in LAYERS.items():
        for n in names:
            if (module == n or module.startswith(n + ".")) and n.count(".") > depth:
                best, depth = layer, n.count(".")
    assert best is not None, f"{module} has no layer: add it to LAYERS in {__file__}"
    return best


def test_no_import_cycle_in_any_order():
    mods = _modules(ROOT)
    found = _cycles(_graph(mods))
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_graph_finds_a_cycle_through_a_package_init(tmp_path):
    """The check itself: a package whose __init__ re-exports a module that imports back a
    module importing from that package is the cycle that broke scanner.config before."""
    pkg = tmp_path / "scanner"
    (pkg / "calibration").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "config.py").write_text("from .calibration.model import Calibration\n")
    (pkg / "calibration" / "__init__.py").write_text("from .wizard import Wizard\n")
    (pkg / "calibration" / "model.py").write_text("Calibration = 1\n")
    (pkg / "calibration" / "wizard.py").write_text("from ..config import Calibration\n")
    mods = {k: v for k, v in _modules(tmp_path).items() if k.startswith("scanner")}
    assert _cycles(_graph(mods)) == [["scanner.calibration", "scanner.calibration.wizard", "scanner.config"]]
    assert _cycles(_explicit(mods)) == []  # the plain graph misses it


def test_layers_import_downward_only():
    mods = _modules(ROOT)
    bad = [f"{m} (layer {_layer(m)}) imports {t} (layer {_layer(t)})"
           for m, targets in _explicit(mods).items() for t in sorted(targets)
           if _layer(t) > _layer(m)]
    assert not bad, "; ".join(bad)


def test_no_names_taken_from_an_ancestor_package():
    """``from . import name`` of a partly initialised ancestor depends on its __init__'s
    order; modules take names from the module that defines them instead."""
    mods = _modules(ROOT)
    bad = [f"{m}: from {base} import {name}" for m, p in mods.items()
           for base, name in _imports(m, p, mods)
           if name is not None and base in mods and m.startswith(base + ".")]
    assert not bad, "; ".join(bad)


_IMPORT_EACH = """
import importlib, sys, traceback
names = sys.argv[1:]
failed = []
for name in names:
    for key in [k for k in sys.modules if k.split('.')[0] in ('scanner', 'drivers', 'sim')]:
        del sys.modules[key]
    try:
        importlib.import_module(name)
    except BaseException as exc:
        failed.append(f"{name}: {type(exc).__name__}: {exc}")
print("\\n".join(failed))
sys.exit(1 if failed else 0)
"""


def _strip_package_inits(root: Path) -> None:
    """Every package __init__ reduced to its docstring: nothing re-exported."""
    for top in PACKAGES:
        for init in (root / top).rglob("__init__.py"):
            tree = ast.parse(init.read_text(encoding="utf-8"))
            doc = ast.get_docstring(tree)
            init.write_text(f'"""{doc}"""\n' if doc else "")


@pytest.mark.parametrize("inits", ["as shipped", "without re-exports"])
def test_every_module_imports_alone(tmp_path, inits):
    """Each module imported as the first module of ours in the process (the rest of
    our packages purged from sys.modules before each), with the package __init__ files
    as shipped and with every re-export removed."""
    root = ROOT
    if inits != "as shipped":
        root = tmp_path / "tree"
        for top in PACKAGES:
            shutil.copytree(ROOT / top, root / top, ignore=shutil.ignore_patterns("__pycache__"))
        _strip_package_inits(root)
    names = [m for m in _modules(root) if m != "scanner.__main__"]  # runs the CLI on import
    proc = subprocess.run([sys.executable, "-c", _IMPORT_EACH, *names], cwd=root,
                          capture_output=True, text=True, timeout=600,
                          env={**__import__("os").environ, "PYTHONPATH": str(root)})
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]


def test_the_package_reexports_load_on_first_use():
    """``import scanner`` loads none of its modules but the version and the lazy loader (the CLI and every
    ``import scanner.x`` pay only for what x needs); each name in ``__all__`` resolves to
    the object of the module it lives in."""
    code = ("import sys, scanner; loaded = sorted(m for m in sys.modules if m.startswith('scanner.'));"
            "print(loaded); assert loaded == ['scanner.lazy_exports', 'scanner.version'], loaded;"
            "import importlib; [getattr(scanner, n) for n in scanner.__all__];"
            "assert scanner.ScanController is importlib.import_module('scanner.controller').ScanController;"
            "assert set(scanner.__all__) == set(scanner._EXPORTS) | {'__version__'};"
            "import scanner.calibration as cal; [getattr(cal, n) for n in cal.__all__];"
            "assert set(cal.__all__) == set(cal._EXPORTS);"
            "assert cal.load_board is importlib.import_module('scanner.calibration.boards').load_board")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]
