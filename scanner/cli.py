"""Command line: ``scanner capture``, ``scanner process``, ``scanner register``, ``scanner mesh``,
``scanner brdf``, ``scanner view``, ``scanner export-frames``,
``scanner check`` and the calibration commands.

User errors print one line and exit non-zero (2 for bad input, 3 for devices); there
is never a traceback for them.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import NoReturn

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from .version import __version__
from .errors import ConfigError, ScannerError, SessionError, Terminated, notes_of, storage_error

console = Console(stderr=True)
out = Console()


class RichProgress:
    """Scan progress as two bars: views, and patterns of the current view."""

    def __init__(self, progress: Progress) -> None:
        self.p = progress
        self.views = None
        self.patterns = None

    def view_started(self, view: int, n_views: int, n_patterns: int) -> None:
        if self.views is None:
            self.views = self.p.add_task("views", total=n_views)
            self.patterns = self.p.add_task("patterns", total=n_patterns)
        self.p.update(self.views, total=n_views)  # planning adds views
        self.p.reset(self.patterns, total=n_patterns, description=f"view {view:03d} patterns")

    def pattern_done(self, view: int, index: int) -> None:
        self.p.advance(self.patterns)

    def view_done(self, record: dict) -> None:
        self.p.advance(self.views)

    def set_started(self, name: str, prompt: str) -> None:
        """A scan set whose object nobody else places: the user does (Enter when ready,
        where there is a terminal)."""
        self.p.console.print(f"scan set {name}: {prompt or 'place the object'}", markup=False,
                             highlight=False)
        if sys.stdin is not None and sys.stdin.isatty():
            self.p.stop()
            input("press Enter when the object is in place ")
            self.p.start()


def _summary_table(title: str, views: list[dict], total_s: float | None = None) -> Table:
    table = Table(title=title)
    for col in ("view", "angle°", "points", "coverage", "capture", "decode", "3D", "write"):
        table.add_column(col, justify="right", no_wrap=True)
    one_pass = False
    for r in views:
        t = r.get("timings", {})
        cells = [f"{t.get(k, 0.0):.2f}" for k in ("capture_s", "decode_s", "triangulate_s", "write_s")]
        if "fused_s" in t:  # decoded and triangulated in one pass: its time is under decode
            cells[2], one_pass = "-", True
        table.add_row(f"{r['index']:03d}", f"{r['angle_deg']:.1f}", f"{r['points']:,}",
                      f"{100 * r['coverage']:.1f} %", *cells)
    total_points = sum(r["points"] for r in views)
    table.caption = f"{total_points:,} points in {len(views)} view(s)" + (
        f", {total_s:.1f} s in all" if total_s is not None else "") + "; stage times in s" + (
        "; 3D '-': decoded and triangulated in one pass, timed under decode" if one_pass else "")
    return table


def _shipped_help(what: str, kind: str = "rig", default: bool = True) -> str:
    """Help for an option that takes a file or the name of a shipped config."""
    from .resources import default_name, shipped_names

    text = (f"{what}, or the name of a shipped {kind} when no such file exists here: "
            f"{', '.join(shipped_names(kind))}")
    return text + (f" (default: {default_name(kind)})" if default else "")


def cmd_capture(args: argparse.Namespace) -> int:
    from .config import load_rig
    from .resources import find_config

    if args.resume:
        if args.out:
            raise ConfigError("--resume continues the session in its own folder; leave out --out")
        if args.plan != "none":
            raise ConfigError("--plan auto starts a new session; it cannot --resume one")
        return _resume(args)
    rig_path = find_config(args.rig)
    config = load_rig(rig_path)
    out_dir = Path(args.out) if args.out else Path("scans") / time.strftime("%Y%m%d-%H%M%S")
    _check_out_dir(out_dir, "--out" if args.out else "the default session folder")
    if (out_dir / "session.json").exists():
        raise ConfigError(f"{out_dir}: already holds a session (choose another --out, or "
                          f"--resume {out_dir} to carry it on)")
    from .memory_budget import check_memory  # the codecs (and numba): after the rig file's checks

    check_memory(config, rig_path)
    if args.plan == "auto":
        if config.turntable is None:
            raise ConfigError(f"--plan auto: {rig_path} has no turntable (planning proposes table "
                              "angles and turning the object over)")
        return _scan_planned(args, config, out_dir, rig_path)
    return _scan(args, config, out_dir, rig_path=rig_path)


def _scan_planned(args: argparse.Namespace, config, out_dir: Path, rig_path: Path) -> int:
    """``capture --plan auto``: the planned views, then planning rounds (scanner.acquisition);
    on a sim rig each round's true coverage is printed too."""
    from .acquisition import scan_planned
    from .rig import build_rig

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with build_rig(config) as rig:
        truth = _sim_truth(rig)
        with Progress(*columns, console=console, transient=False, disable=args.quiet) as bar:
            done = scan_planned(rig, config, out_dir, progress=RichProgress(bar), rig_file=rig_path,
                                save_frames=not args.no_frames, truth=truth,
                                say=lambda line: bar.console.print(line, markup=False, highlight=False))
    result = done.result
    out.print(_summary_table(f"scan {result.session_dir}", result.views, result.timings.get("total_s")))
    out.print(f"wrote {result.session_dir / 'scan.ply'}")
    if done.mesh is not None:
        _report_mesh(done.mesh)
    if done.true_coverage is not None:
        out.print(f"true coverage of the final mesh (sim): {100 * done.true_coverage:.2f} % of the "
                  "object's area within 0.5 mm (after the planned views: "
                  f"{100 * done.rounds[0]['true_coverage']:.2f} %)")
    return 0


def _sim_truth(rig):
    """On a sim rig whose scene has one mesh object: the true coverage of a mesh (the
    fraction of the object's area within 0.5 mm of it), else None."""
    if "sim" not in {type(b).__module__.split(".")[0] for b in rig.backends.values()}:
        return None
    from sim.scene import Mesh
    from sim.surface_truth import true_coverage
    from sim.world import SimWorld

    world = rig.backend(SimWorld)
    meshes = [b.name for b in world.bodies if isinstance(b.shape, Mesh)]
    if len(meshes) != 1:
        return None
    return lambda mesh, poses: true_coverage(world, mesh, poses, meshes[0])


def _check_out_dir(out_dir: Path, option: str) -> None:
    """A session folder must be a folder, or creatable: not a file, nor under one."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"{option} {out_dir}: is a file, not a folder (choose another)")
    for parent in out_dir.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{option} {out_dir}: {parent} is a file, not a folder")
            break


def _scan(args: argparse.Namespace, config, out_dir: Path, rig_path: Path | None = None,
          resume=None, calibration=None) -> int:
    """Build the rig, scan (or carry on ``resume``) and report; a device that fails to
    close after a complete scan is a warning, not a failure."""
    from .controller import ScanController
    from .rig import build_rig

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    result = None
    try:
        with build_rig(config) as rig:
            with Progress(*columns, console=console, transient=False, disable=args.quiet) as bar:
                save = resume.manifest.get("save_frames", True) if resume else not args.no_frames
                controller = ScanController(rig, calibration=calibration, out_dir=out_dir,
                                            save_frames=save, progress=RichProgress(bar),
                                            rig_file=rig_path)
                result = controller.run(resume=resume)
    except ScannerError as exc:
        if result is None:
            raise
        console.print(f"scanner: warning: the scan completed, then {exc}", markup=False,
                      highlight=False, soft_wrap=True)
    out.print(_summary_table(f"scan {result.session_dir}", result.views, result.timings.get("total_s")))
    _say_written(_view_files(result.session_dir, result.views) + [result.session_dir / "scan.ply"])
    if result.mesh is not None:  # the plan's mesh stage, run by the controller
        _report_mesh(result.mesh)
    if result.appearance is not None:  # and its brdf stage
        _report_brdf(result.appearance, result.session_dir)
    return 0


def _resume(args: argparse.Namespace) -> int:
    """``capture --resume DIR``: the session's own rig and calibration, from its first
    unfinished view; refused when its rig file has since changed in a way that matters."""
    from pydantic import ValidationError

    from .config import RigConfig, load_rig
    from .memory_budget import check_memory
    from .resources import find_config
    from .session import SavedSession
    from .yamlio import format_validation_error

    session = SavedSession.open(args.resume)
    m = session.manifest
    where = session.root / "session.json"
    if m.get("status") == "complete":
        raise ConfigError(f"--resume {session.root}: the session is complete; nothing to carry on")
    try:
        stored = RigConfig.model_validate(m["rig"])
    except ValidationError as exc:
        raise SessionError(format_validation_error(where, exc, m)) from None
    calibration = session.calibration()
    rig_file = args.rig or m.get("rig_file")
    if rig_file is not None and (args.rig or Path(rig_file).is_file()):
        path = find_config(rig_file)
        change = rig_change(stored, load_rig(path))
        if change:
            raise ConfigError(f"--resume {session.root}: the rig file {path} changed since the capture "
                              f"({change}); resume needs the rig the session was captured with")
    check_memory(stored, where)
    return _scan(args, stored, session.root, resume=session, calibration=calibration,
                 rig_path=Path(rig_file) if rig_file else None)


# these do not change a scan's data (the stages after the views run on the session as it is)
IGNORED_RIG_CHANGES = (("name",), ("scan", "timeouts"), ("scan", "stages"), ("scan", "mesh"),
                       ("scan", "brdf"), ("scan", "planning"))


def rig_change(before, after) -> str | None:
    """The first difference between two rigs that changes what a scan measures, as
    ``field.path: was X, now Y``; None when they scan alike."""
    def walk(a, b, path: tuple) -> str | None:
        if path in IGNORED_RIG_CHANGES:
            return None
        if isinstance(a, dict) and isinstance(b, dict):
            for key in list(a) + [k for k in b if k not in a]:
                found = walk(a.get(key), b.get(key), path + (key,))
                if found:
                    return found
            return None
        if a != b:
            from .yamlio import shorten

            return f"{'.'.join(map(str, path))}: was {shorten(repr(a))}, now {shorten(repr(b))}"
        return None

    return walk(before.model_dump(mode="json"), after.model_dump(mode="json"), ())


def cmd_process(args: argparse.Namespace) -> int:
    from .processing import process_session

    codec = {k: v for k, v in {"shadow_threshold": args.shadow_threshold,
                               "bit_threshold": args.bit_threshold, "rule": args.rule}.items()
             if v is not None}
    codec.update(_codec_settings(args.set or []))
    tri = {k: v for k, v in {"method": args.method, "max_gap_mm": args.max_gap_mm}.items()
           if v is not None}
    if args.captures is not None:
        if args.session is not None:
            raise ConfigError("give a session folder or --captures DIR, not both")
        return _process_captures(args, codec, tri)
    if args.session is None:
        raise ConfigError("give a session folder to process, or --captures DIR --calibration CAL")
    for option in ("calibration", "rig", "out", "order", "projector_size"):
        if getattr(args, option) is not None:
            raise ConfigError(f"--{option.replace('_', '-')} is for --captures; a session keeps its own")
    t0 = time.perf_counter()
    result = process_session(args.session, codec, tri, allow_empty=args.allow_empty)
    out.print(_summary_table(f"processed {args.session}", result.views, time.perf_counter() - t0))
    _say_written(result.files)
    return 0


def _view_files(root: Path, views: list[dict]) -> list[Path]:
    """Each recorded view's files on disk: its cloud and its images (scanner.view_maps)."""
    from .session import view_dir
    from .view_maps import MAP_FILES

    paths = [view_dir(root, r["index"]) / name for r in views for name in ("cloud.ply", *MAP_FILES)]
    return [p for p in paths if p.is_file()]


def _say_written(paths: list[Path]) -> None:
    """``wrote FOLDER/: a, b, c`` for each folder of ``paths`` in turn (one line a view)."""
    groups: dict[Path, list[str]] = {}
    for p in paths:
        groups.setdefault(Path(p).parent, []).append(Path(p).name)
    for folder, names in groups.items():
        out.print(f"wrote {folder / names[0]}" if len(names) == 1 else
                  f"wrote {folder}/: {', '.join(names)}", soft_wrap=True, markup=False, highlight=False)


def parse_size_wh(text: str, option: str) -> tuple[int, int]:
    """``WxH`` in pixels (e.g. 1024x768); ConfigError naming ``option`` otherwise."""
    import re

    from .calibration.model import MAX_SIZE_PX

    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", text or "")
    if not m or not all(0 < int(g) <= MAX_SIZE_PX for g in m.groups()):
        raise ConfigError(f"{option} {text}: expected WIDTHxHEIGHT in pixels, each 1 to {MAX_SIZE_PX}, "
                          "e.g. 1024x768")
    return int(m.group(1)), int(m.group(2))


def _say_names(used: dict[str, str]) -> None:
    """Which names of a foreign calibration file gave what."""
    if not used:
        return
    layout = used.get("layout")
    pairs = [f"{what} <- {name}" for what, name in used.items() if what != "layout"]
    out.print(f"read as {layout}: " + "; ".join(pairs), soft_wrap=True, markup=False, highlight=False)


def _process_captures(args: argparse.Namespace, codec_overrides: dict, tri_overrides: dict) -> int:
    from pydantic import ValidationError

    from .calibration.calibration_files import import_calibration
    from .capture_processing import first_frame_size, process_captures
    from .codecs.base import make_codec
    from .config import TriangulationConfig, default_codec_config, load_rig
    from .resources import find_config
    from .yamlio import format_validation_error

    if args.calibration is None:
        raise ConfigError("--captures needs --calibration CAL (ours, OpenCV FileStorage or JSON)")
    psize = parse_size_wh(args.projector_size, "--projector-size") if args.projector_size else None
    size = first_frame_size(args.captures)
    cal, used = import_calibration([Path(args.calibration)], size, psize)
    _say_names(used)
    if args.rig is not None:
        rig = load_rig(find_config(args.rig))
        codec_saved, tri_saved = rig.scan.codec.model_dump(), rig.scan.triangulation.model_dump()
    else:
        codec_saved, tri_saved = default_codec_config().model_dump(), {}
    try:
        codec = make_codec({**codec_saved, **codec_overrides})
        tri = TriangulationConfig.model_validate({**tri_saved, **tri_overrides})
    except ValidationError as exc:
        raise ConfigError(format_validation_error(Path("decode setting"), exc,
                                                  {**codec_overrides, **tri_overrides})) from None
    except ValueError as exc:
        raise ConfigError(f"decode setting: {exc}") from None
    t0 = time.perf_counter()
    result, written = process_captures(args.captures, cal, codec, tri, args.out, args.order or "scanner",
                                       allow_empty=args.allow_empty)
    out.print(_summary_table(f"processed {args.captures}", result.views, time.perf_counter() - t0))
    _say_written(result.files)
    return 0


def cmd_import_calibration(args: argparse.Namespace) -> int:
    from .calibration.calibration_files import export_calibration, import_calibration

    csize = parse_size_wh(args.camera_size, "--camera-size") if args.camera_size else None
    psize = parse_size_wh(args.projector_size, "--projector-size") if args.projector_size else None
    cal, used = import_calibration([Path(f) for f in args.files], csize, psize)
    _say_names(used)
    target = Path(args.out)
    if target.suffix.lower() != ".yaml":
        raise ConfigError(f"--out {target}: expected a .yaml file (our calibration file; "
                          "export-calibration writes the other formats)")
    target.parent.mkdir(parents=True, exist_ok=True)
    export_calibration(cal, target)
    cams = ", ".join(f"{n} {c.lens.size_wh[0]}x{c.lens.size_wh[1]}" for n, c in cal.cameras.items())
    proj = (f", projector {cal.projector.size_wh[0]}x{cal.projector.size_wh[1]}" if cal.projector
            else ", no projector")
    out.print(f"wrote {target}: cameras {cams}{proj}", soft_wrap=True)
    return 0


def cmd_export_calibration(args: argparse.Namespace) -> int:
    from .calibration.calibration_files import export_calibration, import_calibration

    cal, used = import_calibration([Path(args.calibration)])
    _say_names(used)
    target = Path(args.out)
    if target.parent != Path("") and not target.parent.exists():
        target.parent.mkdir(parents=True)
    kind = export_calibration(cal, target)
    out.print(f"wrote {target} ({kind} format)", soft_wrap=True)

def _mesh_overrides(args: argparse.Namespace) -> dict:
    """The mesh settings given on the command line (the rest: the session's scan plan)."""
    overrides = {k: v for k, v in {"depth": args.depth, "trim": args.trim, "method": args.method,
                                   "voxel_mm": args.voxel_mm, "support_voxels": args.support_voxels,
                                   "outlier_neighbours": args.outlier_neighbours}.items()
                 if v is not None}
    if args.format is not None:
        from .mesh_config import MESH_FORMATS

        names = [f.strip().lower() for f in args.format.split(",") if f.strip()]
        bad = [f for f in names if f not in MESH_FORMATS]
        if bad or not names:
            raise ConfigError(f"--format {args.format}: expected a comma-separated list of "
                              f"{', '.join(MESH_FORMATS)} (got {bad[0] if bad else 'nothing'!r})")
        overrides["formats"] = list(dict.fromkeys(names))
    if args.no_preview:
        overrides["preview"] = False
    return overrides


def _report_mesh(result) -> None:
    """What the mesh stage did and wrote, a few lines."""
    mg, sf = result.merge, result.surface
    say = lambda text: out.print(text, soft_wrap=True, markup=False, highlight=False)  # noqa: E731
    say(f"merged {mg.input_points:,} points into {mg.points:,} ({mg.cropped_points:,} inside the "
        f"crop, {mg.voxels:,} voxels, {mg.outliers:,} outliers removed)")
    say(f"mesh ({sf.method}): {sf.vertices:,} vertices, {sf.triangles:,} triangles, "
        f"{sf.trimmed_vertices:,} unsupported vertices trimmed, {sf.boundary_edges:,} boundary "
        f"edges ({'closed' if sf.closed else 'open'}); "
        + ", ".join(f"{k[:-2]} {v:.1f} s" for k, v in result.record["timings"].items()))
    for fmt, paths in result.files.items():
        say(f"wrote {fmt}: {', '.join(str(p) for p in paths)}")
    if result.preview is not None:
        say(f"wrote preview: {result.preview}")
    elif result.warning is not None:
        console.print(f"scanner: warning: no preview image ({result.warning})", markup=False,
                      highlight=False, soft_wrap=True)


def _open_session_first(root: str) -> None:
    """A session command's first check (the folder holds a readable session.json) before
    it loads Open3D and the pipeline, so that a mistyped path is reported at once."""
    from .session import SavedSession

    SavedSession.open(root)


def cmd_mesh(args: argparse.Namespace) -> int:
    _open_session_first(args.session)
    from .mesh_session import mesh_session

    _report_mesh(mesh_session(args.session, _mesh_overrides(args), args.out))


def _report_brdf(result, root) -> None:
    """The fitted materials and the photometric check, a few lines."""
    say = lambda text: out.print(text, soft_wrap=True, markup=False, highlight=False)  # noqa: E731
    for r, reg in enumerate(result.record["regions"]):
        lobe = (f"specular {reg['specular']:.4f}, shininess {reg['shininess']:.1f}"
                if reg["shininess"] is not None else "no specular lobe")
        say(f"region {r}: albedo {reg['albedo']:.4f}, {lobe} ({reg['observations']:,} "
            f"observations, {reg['highlight_observations']:,} in highlights, fit RMS "
            + (f"{reg['rms_dn']:.2f} grey levels)" if reg["rms_dn"] is not None else "-)"))
    ph = result.record["photometric"]
    kind = "held-out" if ph["held_out"] else "fitted (the only one)"
    say(f"photometric check, {kind} view {ph['view']}: RMS {ph['rms_dn']:.2f} grey levels over "
        f"{ph['pixels']:,} pixels (mean {ph['mean_dn']:+.2f}, 95 % within {ph['p95_abs_dn']:.2f})")
    for name in result.record["files"]:
        say(f"wrote {Path(root) / name}")


def cmd_brdf(args: argparse.Namespace) -> int:
    _open_session_first(args.session)
    from .brdf_session import brdf_session

    overrides = {k: v for k, v in {"holdout_view": args.holdout_view,
                                   "max_regions": args.max_regions,
                                   "normal_smoothing_mm": args.normal_smoothing_mm,
                                   "crease_deg": args.crease_deg}.items()
                 if v is not None}
    if (args.reference_dn is None) != (args.reference_mm is None):
        raise ConfigError("--reference-dn and --reference-mm: give both (the grey level of "
                          "albedo-1 paper, white minus black, at that distance from the projector)")
    if args.reference_dn is not None:
        overrides["reference"] = {"white_minus_black_dn": args.reference_dn,
                                  "distance_mm": args.reference_mm}
    _report_brdf(brdf_session(args.session, overrides), args.session)
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    """A window where a display is (and no --png); else, or when none opens, the four
    off-screen views as a PNG (--png, or beside what is shown)."""
    from .display import has_display
    from .errors import DeviceError
    from .viewer import load_target, png_path, render_png

    say = lambda text: out.print(text, soft_wrap=True, markup=False, highlight=False)  # noqa: E731
    if not 64 <= args.size <= 4096:
        raise ConfigError(f"--size {args.size}: expected 64 to 4096 pixels a view")
    png = png_path(args.png) if args.png is not None else None
    target = load_target(args.target, args.up)
    say(f"showing {target.describe()}")
    if png is None:
        if has_display():
            from drivers.model_window import show

            try:
                show(target.model, f"scanner view: {target.path.name}", target.up, target.front,
                     opened=lambda: say("in a window: drag to turn, scroll to zoom; Q or close "
                                        "it to quit"))
                return 0
            except Terminated as exc:  # the window is closed; nothing else to say
                report_error(f"stopped by {exc.signal_name}")
                return exc.exit_code
            except DeviceError as exc:
                console.print(f"scanner: warning: {exc}; rendering off screen instead",
                              markup=False, highlight=False, soft_wrap=True)
        else:
            say("no display (DISPLAY and WAYLAND_DISPLAY are unset): rendering off screen instead")
        png = target.default_png
    render_png(target, png, args.size)
    say(f"wrote {png} (4 views, azimuth 0, 90, 180, 270 deg, 20 deg above)")
    return 0


def _float_or_none(text: str) -> float | str:
    """A number, or ``none`` (kept as that word: the setting is set to none)."""
    if text.strip().lower() == "none":
        return "none"
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or none, got {text!r}") from None


def cmd_register(args: argparse.Namespace) -> int:
    _open_session_first(args.session)
    from .register_session import register_session

    overrides = {k: v for k, v in {"method": args.method, "prior": args.prior,
                                   "min_overlap": args.min_overlap, "seed": args.seed,
                                   "table_clearance_mm": args.table_clearance_mm,
                                   "turntable_model": args.turntable_model,
                                   "max_incidence_deg": args.max_incidence_deg}.items()
                 if v is not None}
    if overrides.get("max_incidence_deg") == "none":
        overrides["max_incidence_deg"] = None
    result = register_session(args.session, overrides)
    r = result.report
    table = Table(title=f"registered {args.session} ({r['method']}, prior: {r['prior']}, "
                        f"anchor view {r['anchor']:03d})")
    for col in ("pair", "overlap", "ICP RMS mm", "residual before mm", "after mm"):
        table.add_column(col, justify="right", no_wrap=True)
    for p in r["pairs"]:
        res = p["residual_mm"]
        table.add_row(f"{p['target']:03d}-{p['source']:03d}", f"{100 * p['overlap']:.0f} %",
                      f"{p['rmse_mm']:.3f}", f"{res['prior']:.3f}", f"{res['registered']:.3f}")
    out.print(table)
    loop = r["loop_closure"]
    out.print(f"loop closure ({loop['edges']} closing pair(s)): chained pairwise "
              f"{loop['chained']['deg']:.3f} deg / {loop['chained']['mm']:.3f} mm, registered "
              f"{loop['registered']['deg']:.3f} deg / {loop['registered']['mm']:.3f} mm", soft_wrap=True)
    changes = ", ".join(f"{v['index']:03d} {v['change_deg']:.3f} deg {v['change_mm']:.2f} mm" for v in r["views"])
    out.print(f"pose change from the prior: {changes}", soft_wrap=True)
    model = r.get("turntable_model", {})
    if "skipped" in model:
        console.print(f"scanner: warning: --turntable-model axis not used: {model['skipped']}",
                      markup=False, highlight=False, soft_wrap=True)
    if "vs_calibrated_deg" in model:  # the turntable check: the fitted axis and angles
        worst = max((abs(v["error_deg"]) for v in model["views"]), default=0.0)
        out.print(f"turntable axis fitted: {model['vs_calibrated_deg']:.3f} deg and {model['offset_mm']:.2f} mm "
                  f"(at the object) from the calibrated one; view angles vs commanded: worst "
                  f"{worst:.3f} deg", soft_wrap=True)
    out.print(f"wrote {Path(args.session) / 'session.json'} (transforms, registration report) "
              f"and {Path(args.session) / 'scan.ply'} ({len(result.cloud):,} points)", soft_wrap=True)
    return 0


def cmd_export_frames(args: argparse.Namespace) -> int:
    from .frame_export import export_frames

    out_dir = Path(args.out) if args.out else Path(args.session) / "png"
    _check_out_dir(out_dir, "--out")
    try:
        paths = export_frames(args.session, out_dir)
    except OSError as exc:  # a folder that cannot be made
        raise storage_error(exc) from None
    views = len({p.parent for p in paths})
    out.print(f"wrote {len(paths)} frames of {views} view(s) as PNG in {out_dir}", soft_wrap=True)
    return 0


def _codec_settings(items: list[str]) -> dict:
    """``--set NAME=VALUE`` pairs (values read as YAML scalars: 12, 0.5, true, robust)."""
    import yaml

    settings = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ConfigError(f"--set {item}: expected NAME=VALUE, a parameter of the session's codec")
        try:
            settings[name.strip()] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise ConfigError(f"--set {item}: the value is not a number, word or true/false") from None
    return settings


def cmd_check(args: argparse.Namespace) -> int:
    from .config import load_rig
    from .resources import find_config

    rig_path = find_config(args.rig)
    config = load_rig(rig_path)
    from .memory_budget import check_memory
    from .rig import build_device, device_sections

    check_memory(config, rig_path)  # before a device allocates for an absurd size
    out.print(f"{rig_path}: valid rig file '{config.name}'")
    backends: dict = {}  # shared by the devices, as in a rig
    failed = 0
    for role, kind, section in device_sections(config):
        label = f"kind {section.kind}"
        try:
            dev = build_device(kind, section, config, backends)
            label = dev.describe() if hasattr(dev, "describe") else label
            dev.open()
        except ScannerError as exc:
            out.print(f"  {role:<10} {label}: FAILED to open: {exc}", soft_wrap=True)
            failed += 1
            continue
        try:
            label = dev.describe() if hasattr(dev, "describe") else label  # open ones say more
            dev.close()
            out.print(f"  {role:<10} {label}: opened and closed", soft_wrap=True)
        except ScannerError as exc:
            out.print(f"  {role:<10} {label}: FAILED to close: {exc}", soft_wrap=True)
            failed += 1
    if failed:
        console.print(f"scanner: error: {failed} device(s) failed")
        return 3
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from .calibration.boards import load_board
    from .calibration.station import STEPS, station_for
    from .calibration.wizard import CalibrationWizard
    from .config import load_calibration, load_rig
    from .resources import find_config

    if args.images is not None or args.captures is not None:
        return _calibrate_offline(args)
    for option in ("projector_size", "order", "set"):
        if getattr(args, option):
            raise ConfigError(f"--{option.replace('_', '-')} is for --captures (calibration from "
                              "captured folders)")
    config = load_rig(find_config(args.rig))
    board_path = find_config(args.board, "board")
    board = load_board(board_path)
    out_dir = Path(args.out)
    steps = args.step or list(STEPS)
    previous = None
    earlier = Path(args.from_file) if args.from_file else out_dir / "calibration.yaml"
    if args.step and earlier.is_file():
        previous = load_calibration(earlier)
        out.print(f"keeping the other steps from {earlier}")
    from .validation import load_artefact

    # no --artefact: the shipped default; --artefact '': the validate step measures nothing
    artefact = load_artefact(find_config(args.artefact, "artefact")) if args.artefact != "" else None
    station = station_for(config, board, args.auto, artefact)

    def say(message: str) -> None:
        out.print(message, soft_wrap=True, markup=False, highlight=False)

    preview = PosePreview(say) if _want_preview_window(args) else None
    wizard = CalibrationWizard(config, board, station, out_dir, previous, say=say,
                               artefact=artefact, preview=preview)
    try:
        return _run_wizard(args, wizard, out_dir, board_path, board, steps)
    finally:
        if preview is not None:
            preview.close()


def _want_preview_window(args: argparse.Namespace) -> bool:
    """--preview-window, --no-preview-window, or by default: interactive with a display."""
    if args.preview_window is not None:
        return args.preview_window
    from .display import has_display

    return not args.auto and has_display()


class PosePreview:
    """Shows the wizard's pose previews in a window; if none can open, says so once and
    leaves the previews to the files in poses/."""

    def __init__(self, say) -> None:
        self.say = say
        self.window = None
        self.failed = False

    def __call__(self, image) -> None:
        if self.failed:
            return
        from .plugins import driver_class

        try:
            if self.window is None:
                self.window = driver_class("preview", "window")()
            self.window.show(image)
        except ScannerError as exc:
            self.failed = True
            self.say(f"no preview window ({exc}); the previews are in poses/*-preview.png")

    def close(self) -> None:
        if self.window is not None:
            self.window.close()


def _run_wizard(args: argparse.Namespace, wizard, out_dir: Path, board_path: Path, board,
                steps: list[str]) -> int:
    if args.model == "salvi1998":
        from .calibration.boards import TwoPlaneObjectConfig

        if not isinstance(board, TwoPlaneObjectConfig):
            raise ConfigError(f"{board_path}: --model salvi1998 needs a two-plane object board file "
                              "(kind: two-plane), e.g. --board sim-two-plane-6x7-25mm")
        (out_dir / "poses").mkdir(parents=True, exist_ok=True)
        wizard.step_salvi1998(board)
        out.print(f"wrote {out_dir / 'salvi1998.json'}")
        return 0
    cal = wizard.run(steps)
    table = Table(title=f"calibration {out_dir}")
    table.add_column("step")
    table.add_column("images", justify="right")
    table.add_column("errors")
    for name, rec in cal.steps.items():
        table.add_row(name, str(rec.images), ", ".join(f"{k} {v:.3f}" for k, v in rec.errors.items()))
    out.print(table)
    written = [p.name for p in sorted(out_dir.iterdir()) if p.is_file()]
    out.print(f"wrote {', '.join(written)} in {out_dir}; use it with "
              f"'calibration: {out_dir / 'calibration.yaml'}' in the rig file", soft_wrap=True)
    return 0


def _calibrate_offline(args: argparse.Namespace) -> int:
    """``calibrate --images DIR`` (camera) or ``--captures DIR`` (camera and projector)."""
    from .calibration.boards import load_board
    from .calibration.offline import calibrate_captures, calibrate_images
    from .codecs.base import make_codec
    from .config import default_codec_config
    from .resources import find_config

    which = "--images" if args.images is not None else "--captures"
    if args.images is not None and args.captures is not None:
        raise ConfigError("give --images DIR (camera) or --captures DIR (camera and projector), not both")
    for option, given in (("--rig", args.rig), ("--step", args.step), ("--from", args.from_file),
                          ("--auto", args.auto), ("--artefact", args.artefact)):
        if given:
            raise ConfigError(f"{option} drives the live wizard; {which} calibrates from the images alone")
    if args.model != "opencv":
        raise ConfigError(f"--model {args.model} needs the live wizard; {which} uses OpenCV's model")
    if args.board is None:
        raise ConfigError(f"{which} needs --board BOARD.yaml: the board in the images")
    board = load_board(find_config(args.board, "board"))
    out_dir = Path(args.out)
    _check_out_dir(out_dir, "--out")

    def say(message: str) -> None:
        out.print(message, soft_wrap=True, markup=False, highlight=False)

    if args.images is not None:
        for option in ("projector_size", "order", "set"):
            if getattr(args, option):
                raise ConfigError(f"--{option.replace('_', '-')} is for --captures; --images holds "
                                  "board images only")
        result = calibrate_images(args.images, board, out_dir, say)
    else:
        if args.projector_size is None:
            raise ConfigError("--captures needs --projector-size WxH: the projector's resolution")
        psize = parse_size_wh(args.projector_size, "--projector-size")
        try:
            codec = make_codec({**default_codec_config().model_dump(), **_codec_settings(args.set or [])})
        except ValueError as exc:
            raise ConfigError(f"--set: {' '.join(str(exc).split())}") from None
        result = calibrate_captures(args.captures, board, psize, codec, out_dir, args.order or "scanner", say)
    table = Table(title=f"{which} {args.images or args.captures}")
    for col, just in (("image" if args.images else "pose", "left"), ("corners", "right"),
                      ("view error", "right"), ("corners left out", "right"), ("status", "left")):
        table.add_column(col, justify=just)
    for r in result.images:
        table.add_row(r.name, str(r.corners) if r.corners else "-",
                      f"{r.view_error_px:.3f} px" if r.view_error_px is not None else "-",
                      str(r.dropped_corners) if r.view_error_px is not None else "-", r.status)
    out.print(table)
    cal = result.calibration
    steps = Table(title=f"calibration {out_dir}")
    steps.add_column("step")
    steps.add_column("images", justify="right")
    steps.add_column("errors")
    for name, rec in cal.steps.items():
        steps.add_row(name, str(rec.images), ", ".join(f"{k} {v:.3f}" for k, v in rec.errors.items()))
    out.print(steps)
    written = [p.name for p in sorted(out_dir.iterdir()) if p.is_file()]
    use = ("the camera only (no projector): scanner export-calibration takes it to other tools"
           if not cal.has_projector else
           f"use it with 'calibration: {out_dir / 'calibration.yaml'}' in a rig file, or "
           f"scanner process --captures DIR --calibration {out_dir / 'calibration.yaml'}")
    out.print(f"wrote {', '.join(written)} in {out_dir}; {use}", soft_wrap=True)
    return 0


MAX_PRINT_PX = 30000  # a side of a printed board image (an A0 sheet at 600 dpi is 28000)


def cmd_board(args: argparse.Namespace) -> int:
    from .calibration.boards import load_board
    from .resources import find_config

    board = load_board(find_config(args.board, "board"))
    if not hasattr(board, "image"):
        raise ConfigError(f"{args.board}: a {board.kind} object is built, not printed as one sheet")
    if not 50 <= args.dpi <= 2400:
        raise ConfigError(f"--dpi: expected 50 to 2400 (got {args.dpi})")
    if not 0 <= args.margin_mm <= 500:
        raise ConfigError(f"--margin-mm: expected 0 to 500 (got {args.margin_mm})")
    w_mm, h_mm = (side + 2 * args.margin_mm for side in board.size_mm)
    w_px, h_px = (int(round(side * args.dpi / 25.4)) for side in (w_mm, h_mm))
    if max(w_px, h_px) > MAX_PRINT_PX:
        raise ConfigError(f"{args.board}: the sheet is {w_mm:.0f} x {h_mm:.0f} mm, {w_px} x {h_px} px "
                          f"at {args.dpi:g} dpi (at most {MAX_PRINT_PX} a side): lower --dpi, or "
                          "check square_mm and the square count")
    marker_mm = getattr(board, "marker_mm", None)
    if marker_mm is not None:  # a marker needs a pixel per bit, and its border
        bits = int(board.dictionary[5]) if board.dictionary[5].isdigit() else 5
        if marker_mm * args.dpi / 25.4 < bits + 2:
            raise ConfigError(f"{args.board}: the {marker_mm:g} mm markers would be "
                              f"{marker_mm * args.dpi / 25.4:.1f} px at {args.dpi:g} dpi; they need "
                              f"{bits + 2} px: raise --dpi or marker_mm")
    image = board.image(args.dpi / 25.4, args.margin_mm)
    target = Path(args.out)
    if target.suffix.lower() != ".png":
        raise ConfigError(f"--out: expected a .png file (got {target.name})")
    target.parent.mkdir(parents=True, exist_ok=True)
    # the resolution goes into the PNG, so a print dialog's "actual size" is exact
    import cv2

    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise ConfigError(f"--out: could not encode {target}")
    from .files import write_file_atomic

    write_file_atomic(target, _png_with_dpi(data.tobytes(), args.dpi))
    h, w = image.shape
    out.print(f"wrote {target}: {w} x {h} px = {w / args.dpi * 25.4:.1f} x {h / args.dpi * 25.4:.1f} mm "
              f"at {args.dpi:g} dpi; print at 100 % scale and measure a square")
    return 0


def _png_with_dpi(png: bytes, dpi: float) -> bytes:
    """The PNG with a pHYs chunk (pixels per metre) after its header chunk."""
    import struct
    import zlib

    ppm = int(round(dpi / 0.0254))
    body = b"pHYs" + struct.pack(">IIB", ppm, ppm, 1)
    chunk = struct.pack(">I", 9) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    end_of_ihdr = 8 + 4 + 4 + 13 + 4  # signature, then length, type, data and CRC of IHDR
    return png[:end_of_ihdr] + chunk + png[end_of_ihdr:]


def cmd_devices(args: argparse.Namespace) -> int:
    import importlib

    discovery = importlib.import_module("drivers.discovery")  # drivers stay out of 'import scanner'
    for line in discovery.report():
        out.print(line, markup=False, highlight=False, soft_wrap=True)
    return 0


class _HelpFormatter(argparse.HelpFormatter):
    """argparse's help, with lines broken at spaces only (names such as sim-rig-phase stay whole)."""

    def _split_lines(self, text: str, width: int) -> list[str]:
        import textwrap

        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)


class _Parser(argparse.ArgumentParser):
    """argparse, with a mistyped flag or value reported as one line (argparse prints the
    whole usage first) that points to the command's --help: an unknown flag to the
    command's own (argparse reports it from the top parser), a missing command with the
    list of commands."""

    def parse_args(self, args=None, namespace=None):  # type: ignore[override]
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            parser = getattr(self, "commands", {}).get(getattr(parsed, "command", None), self)
            parser.error(f"unrecognized arguments: {' '.join(extras)}")
        return parsed

    def error(self, message: str) -> NoReturn:
        commands = getattr(self, "commands", None)  # the top parser's: name -> command's parser
        if commands and "required: command" in message:
            message = f"no command given (one of: {', '.join(commands)})"
        self.exit(2, f"{self.prog}: error: {message} (see: {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="scanner", description="Structured-light 3D scanner.",
                formatter_class=_HelpFormatter)
    p.add_argument("--version", action="version", version=f"scanner {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    c = sub.add_parser("capture", help="scan with a rig and write a session folder")
    c.add_argument("--rig", help=_shipped_help("rig file"))
    c.add_argument("--out", help="session folder to create (default: scans/DATE-TIME)")
    c.add_argument("--no-frames", action="store_true", help="do not save the raw frames")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.add_argument("--resume", metavar="DIR", help="carry on an interrupted or failed session from "
                   "its first unfinished view, with its own rig and calibration")
    c.add_argument("--plan", choices=("none", "auto"), default="none",
                   help="auto (turntable rigs): after the planned views, propose and take further "
                   "views (table angles, or turning the object over) until the estimated coverage "
                   "of the object stops improving (the scan plan's planning section)")
    c.set_defaults(func=cmd_capture)

    r = sub.add_parser("process", help="recompute every cloud of a session from its frames, or "
                       "decode and triangulate a folder of frames captured by any tool (--captures)")
    r.add_argument("session", nargs="?", help="session folder written by 'scanner capture'")
    r.add_argument("--captures", metavar="DIR", help="a folder of captured frames instead of a "
                   "session: one sub-folder per view, frames in --order (see README)")
    r.add_argument("--calibration", metavar="CAL", help="with --captures: calibration file (ours, "
                   "OpenCV FileStorage .yml/.xml, or JSON)")
    r.add_argument("--order", metavar="NAME", help="with --captures: the frames' order, scanner "
                   "(default: the codec's pattern order) or procam-calibration")
    r.add_argument("--rig", help="with --captures: rig file whose scan.codec and scan.triangulation "
                   "to use (default: Gray code, ray-ray)")
    r.add_argument("--projector-size", metavar="WxH", help="with --captures: the projector's "
                   "resolution, for a calibration file that does not hold it")
    r.add_argument("--out", help="with --captures: a .ply file for the cloud, or a folder for it "
                   "and each view's (default: DIR/scan.ply)")
    r.add_argument("--shadow-threshold", type=float, help="min white - black, grey levels")
    r.add_argument("--bit-threshold", type=float, help="min |pattern - inverse|, grey levels")
    r.add_argument("--rule", choices=["robust", "opencv"], help="bit reliability rule")
    r.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="any decode parameter of the session's codec (repeatable), e.g. "
                        "--set bit_threshold_rel=0.1; the three above are shorthands for Gray code")
    r.add_argument("--method", choices=["ray-ray", "ray-plane"], help="triangulation")
    r.add_argument("--max-gap-mm", type=float, help="drop points whose rays pass farther apart")
    r.add_argument("--allow-empty", action="store_true",
                   help="write the result even when it has no point (refused by default: it "
                        "would replace good clouds by empty ones)")
    r.set_defaults(func=cmd_process)

    me = sub.add_parser("mesh", help="merge a session's views into one mesh and write it as "
                        "PLY, OBJ (textured), STL and glTF, with a preview image")
    me.add_argument("session", help="session folder written by 'scanner capture'")
    me.add_argument("--method", choices=["poisson", "ball-pivoting"],
                    help="surface reconstruction (default: the scan plan's, else poisson)")
    me.add_argument("--depth", type=int, help="Poisson octree depth, 5-12 (default 8)")
    me.add_argument("--trim", type=float, help="Poisson: drop vertices of this lowest quantile "
                    "of density, 0 to <1 (default 0)")
    me.add_argument("--support-voxels", type=float, help="Poisson: drop vertices farther than "
                    "this many voxels from every point (default 2; 0: off)")
    me.add_argument("--voxel-mm", type=float, help="merge grid size in mm (default 0.5)")
    me.add_argument("--outlier-neighbours", type=int, help="statistical outlier removal's "
                    "neighbours (default 0: off)")
    me.add_argument("--format", help="comma-separated: ply,obj,stl,glb (default: all four)")
    me.add_argument("--out", help="folder for the files (default: the session folder)")
    me.add_argument("--no-preview", action="store_true", help="no preview.png")
    me.set_defaults(func=cmd_mesh)

    br = sub.add_parser("brdf", help="fit a meshed session's reflectance (Lambert + Blinn-Phong "
                        "per material region) and check it photometrically on a held-out view")
    br.add_argument("session", help="session folder written by 'scanner capture', meshed")
    br.add_argument("--holdout-view", type=int, help="the view left out of the fit and "
                    "rendered for the check (default: the last)")
    br.add_argument("--max-regions", type=int, help="material regions at most (default 4)")
    br.add_argument("--normal-smoothing-mm", type=float, help="smooth the mesh's normals over "
                    "this radius (default 3; 0: off)")
    br.add_argument("--crease-deg", type=float, help="regions are cut where the surface "
                    "folds by this much (default 40; 0: regions by albedo alone)")
    br.add_argument("--reference-dn", type=float, help="radiometric scale: white minus black "
                    "grey level of albedo-1 paper facing the projector at --reference-mm")
    br.add_argument("--reference-mm", type=float, help="the distance of that reading (mm)")
    br.set_defaults(func=cmd_brdf)

    g = sub.add_parser("register", help="register a session's views into one frame (ICP, then "
                       "Pulli's global registration or a pose graph); writes session.json and scan.ply")
    g.add_argument("session", help="session folder written by 'scanner capture'")
    g.add_argument("--method", choices=["pulli", "posegraph"], help="global step (default: the "
                   "session's scan.registration.method, else pulli)")
    g.add_argument("--prior", choices=["auto", "none"], help="auto: start from the turntable; "
                   "none: free-hand, coarse alignment by features")
    g.add_argument("--min-overlap", type=float, help="least overlap of a pair that is registered (0-1)")
    g.add_argument("--table-clearance-mm", type=float, help="points lower than this above the "
                   "turntable's axis point are the table (left out)")
    g.add_argument("--turntable-model", choices=["free", "axis"], help="free: every view 6 dof; "
                   "axis: each turntable set's views turn about one fitted axis, one angle each")
    g.add_argument("--max-incidence-deg", type=_float_or_none, help="leave points seen more "
                   "obliquely than this out of registration; none: every point (over the rig's value)")
    g.add_argument("--seed", type=int, help="seed of the sampling and the coarse alignment")
    g.set_defaults(func=cmd_register)

    v = sub.add_parser("view", help="show a point cloud, mesh or session in a window, or render "
                       "it off screen from four sides to a PNG (--png, or without a display)")
    v.add_argument("target", metavar="FILE_OR_SESSION", help="a .ply cloud or mesh, .obj, .stl, "
                   ".glb, or a session folder (its mesh if it has one, else scan.ply)")
    v.add_argument("--png", metavar="OUT", help="render to this PNG instead of a window (without "
                   "a display, the default is SESSION/render.png or FILE-render.png)")
    v.add_argument("--up", choices=["x", "y", "z", "-x", "-y", "-z"], help="the vertical (default: "
                   "the session's; a view's cloud -y; else y for glTF, z for the rest)")
    v.add_argument("--size", type=int, default=512, help="pixels of each view in the PNG (default 512)")
    v.set_defaults(func=cmd_view)

    e = sub.add_parser("export-frames", help="write a session's frames as PNG files, one a frame")
    e.add_argument("session", help="session folder written by 'scanner capture'")
    e.add_argument("--out", help="folder for view-NNN/NNN-NAME.png (default: SESSION/png)")
    e.set_defaults(func=cmd_export_frames)

    b = sub.add_parser("calibrate", help="calibrate the rig step by step (wizard), or from images "
                       "already captured (--images, --captures)")
    b.add_argument("--images", metavar="DIR", help="calibrate the camera from the board images in "
                   "DIR (PNG, JPEG, TIFF, BMP; grey or colour, 8 or 16 bit); no devices")
    b.add_argument("--captures", metavar="DIR", help="calibrate camera and projector from Gray-code "
                   "captures of the board, one sub-folder of DIR per pose; no devices")
    b.add_argument("--projector-size", metavar="WxH", help="with --captures: the projector's "
                   "resolution, e.g. 1024x768")
    b.add_argument("--order", metavar="NAME", help="with --captures: the frames' order, scanner "
                   "(default) or procam-calibration")
    b.add_argument("--set", action="append", metavar="NAME=VALUE", help="with --captures: a Gray "
                   "code decode setting (repeatable), e.g. --set shadow_threshold=40")
    b.add_argument("--rig", help=_shipped_help("rig file"))
    b.add_argument("--board", help=_shipped_help("board file", "board"))
    b.add_argument("--out", default="calibration", help="calibration folder (default: calibration)")
    b.add_argument("--artefact", help=_shipped_help(
        "file of the known object the validate step scans and measures", "artefact") + "; '' to skip")
    b.add_argument("--step", action="append",
                   choices=["exposure", "latency", "response", "camera", "projector", "turntable",
                            "validate"],
                   help="run only this step (repeatable); the rest is kept from the earlier result")
    b.add_argument("--from", dest="from_file", help="earlier calibration.yaml to start from")
    b.add_argument("--auto", action="store_true", help="no prompts (sim rig: scripted board mover)")
    b.add_argument("--preview-window", action=argparse.BooleanOptionalAction, default=None,
                   help="show each pose's preview in a window (default: when interactive and a "
                        "display exists); the previews are always written to poses/")
    b.add_argument("--model", choices=["opencv", "salvi1998"], default="opencv",
                   help="salvi1998: the paper's model on the two-plane object, compared with OpenCV's")
    b.set_defaults(func=cmd_calibrate)

    pb = sub.add_parser("board", help="write a calibration board file as an image to print at scale")
    pb.add_argument("board", help=_shipped_help("board file", "board", default=False))
    pb.add_argument("--out", required=True, help="image file to write (PNG)")
    pb.add_argument("--dpi", type=float, default=300.0, help="printer resolution (default 300)")
    pb.add_argument("--margin-mm", type=float, default=10.0, help="white margin around the squares")
    pb.set_defaults(func=cmd_board)

    ic = sub.add_parser("import-calibration", help="read a calibration of another tool (OpenCV "
                        "FileStorage .yml/.xml, JSON) into our calibration file, saying which names it used")
    ic.add_argument("files", nargs="+", metavar="FILE", help="the file, or several whose entries "
                    "go together (e.g. OpenCV's intrinsics.yml extrinsics.yml)")
    ic.add_argument("--out", required=True, help="our calibration file to write (.yaml)")
    ic.add_argument("--camera-size", metavar="WxH", help="the camera's resolution, where the file lacks it")
    ic.add_argument("--projector-size", metavar="WxH", help="the projector's resolution, where the "
                    "file lacks it")
    ic.set_defaults(func=cmd_import_calibration)

    ec = sub.add_parser("export-calibration", help="write a calibration for other tools: OpenCV "
                        "FileStorage (.yml, .xml) or JSON (.json)")
    ec.add_argument("calibration", help="calibration file (ours, or any format import-calibration reads)")
    ec.add_argument("--out", required=True, help="file to write; its suffix picks the format")
    ec.set_defaults(func=cmd_export_calibration)

    d = sub.add_parser("devices", help="list cameras, serial ports and monitors, with rig-file lines")
    d.set_defaults(func=cmd_devices)

    k = sub.add_parser("check", help="validate a rig file and open and close each device")
    k.add_argument("--rig", required=True, help=_shipped_help("rig file", default=False))
    k.set_defaults(func=cmd_check)
    p.commands = dict(sub.choices)
    for command in sub.choices.values():
        command.formatter_class = _HelpFormatter
    return p


MAX_ERROR_LINE = 400  # characters; longer messages are cut (a value pasted by mistake)


def report_error(message: str, exc: BaseException | None = None) -> None:
    """The one error line: the message, then what else failed on the way out."""
    notes = notes_of(exc) if exc is not None else []
    line = " ".join((message + "".join(f"; {n}" for n in notes)).split())
    if len(line) > MAX_ERROR_LINE:
        line = line[: MAX_ERROR_LINE - 1] + "…"
    console.print(f"scanner: error: {line}", markup=False, highlight=False, soft_wrap=True)


def _stop_on(signum: int, frame: object) -> None:
    """SIGTERM / SIGHUP: stop like Ctrl-C (devices closed, views kept), once; a repeat
    while cleaning up is ignored, since the clean-up itself is bounded by timeouts."""
    import signal

    signal.signal(signum, signal.SIG_IGN)
    raise Terminated(signal.Signals(signum).name, signum)


def main(argv: list[str] | None = None) -> int:
    import faulthandler
    import signal

    if not faulthandler.is_enabled():
        try:  # a crash in compiled code (a bug, never a user's mistake) says where it happened
            faulthandler.enable()
        except (AttributeError, OSError, ValueError):  # no stderr with a file descriptor
            pass
    args = build_parser().parse_args(argv)
    before = {}
    if threading_is_main():
        before = {sig: signal.signal(sig, _stop_on) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        return _run(args)
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


def _run(args: argparse.Namespace) -> int:
    try:
        return args.func(args)
    except ScannerError as exc:
        report_error(str(exc), exc)
        return exc.exit_code
    except OSError as exc:  # a file operation nobody expected to fail: still one line
        error = storage_error(exc)
        report_error(str(error), exc)
        return error.exit_code
    except Terminated as exc:
        report_error(f"stopped by {exc.signal_name}; what was captured is in the session folder", exc)
        return exc.exit_code
    except KeyboardInterrupt as exc:
        report_error("interrupted; what was captured is in the session folder", exc)
        return 130


def threading_is_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    sys.exit(main())
