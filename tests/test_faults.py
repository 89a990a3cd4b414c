"""The fault matrix, through the CLI as a user meets each fault: the exit status, one
error line without a traceback, a bounded time, and the state left on disk (session.json
parses and says why it stopped; finished views intact; nothing half-written under a
final name).

Full and read-only disks are real: a small tmpfs mounted in a private mount namespace
(``unshare -Urm``), so nothing on the machine is touched."""

from __future__ import annotations

import hashlib
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from scanner import cli
from scanner.frames import encode_png, read_image
from scanner.ply import read_ply

from .conftest import CONFIGS, ROOT

PY = sys.executable
SMALL = 4  # the test rigs' camera is the shipped one scaled down by this


def run_cli(*args: str, cwd: Path = ROOT, timeout: float = 120) -> subprocess.CompletedProcess:
    t0 = time.monotonic()
    proc = subprocess.run([PY, "-m", "scanner", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)
    proc.elapsed = time.monotonic() - t0
    return proc


def one_line_error(proc: subprocess.CompletedProcess, code: int, *words: str) -> str:
    """The single stderr line of a failed command, checked for its words."""
    assert proc.returncode == code, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("scanner: error: ")
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def small_rig(tmp_path: Path, angles=(0.0,), base: str = "sim-turntable.yaml", name: str = "rig.yaml",
              edit=None) -> Path:
    """The shipped rig with its camera scaled down (quick scans); ``angles`` the views."""
    data = yaml.safe_load((CONFIGS / base).read_text())
    lens = data["camera"]["lens"]
    lens["size_wh"] = [lens["size_wh"][0] // SMALL, lens["size_wh"][1] // SMALL]
    for k in ("fx", "fy", "cx", "cy"):
        lens[k] = lens[k] / SMALL
    data["camera"]["supersampling"] = 1
    if isinstance(data.get("scene"), str):
        data["scene"] = str(CONFIGS / data["scene"])
    for obj in (data.get("scene") or {}).get("objects", []) if isinstance(data.get("scene"), dict) else []:
        if obj.get("kind") == "mesh":
            obj["path"] = str((CONFIGS / obj["path"]).resolve())
    data["scan"]["angles_deg"] = list(angles)
    data["scan"].pop("stages", None)  # the faults of the scan itself (tests/test_mesh.py: the mesh stage)
    if edit is not None:
        edit(data)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def digest(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` by relative path, with its content's hash."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def no_partial_files(folder: Path) -> None:
    left = [p.name for p in folder.rglob("*") if ".part" in p.name or ".processing." in p.name]
    assert not left, left


def frames_on_disk(view_folder: Path) -> int:
    """The frames a view's frames.npy holds, read as NumPy reads it (0 when there is none);
    its size must be exactly its header's."""
    path = view_folder / "frames.npy"
    if not path.is_file():
        return 0
    frames = np.load(path, mmap_mode="r")
    assert path.stat().st_size == 128 + frames.nbytes
    return int(frames.shape[0])


@pytest.fixture(scope="module")
def captured(tmp_path_factory) -> Path:
    """A finished 2-view session of the small turntable rig (kept pristine: copy it)."""
    tmp = tmp_path_factory.mktemp("captured")
    rig = small_rig(tmp, angles=(0.0, 180.0))
    proc = run_cli("capture", "--rig", rig, "--out", tmp / "session", "--quiet")
    assert proc.returncode == 0, proc.stderr
    return tmp / "session"


def copy_session(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# ------------------------------------------------------------------ small disks
def _can_unshare() -> str | None:
    if shutil.which("unshare") is None:
        return "no unshare(1) on this machine"
    probe = subprocess.run(["unshare", "-Urm", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"],
                           capture_output=True, text=True)
    return None if probe.returncode == 0 else f"cannot mount a tmpfs in a user namespace ({probe.stderr.strip()})"


needs_small_disk = pytest.mark.skipif(_can_unshare() is not None, reason=str(_can_unshare()))


def on_small_disk(tmp_path: Path, args: list[str], size_kb: int, seed: Path | None = None,
                  readonly: bool = False, timeout: float = 120) -> tuple[subprocess.CompletedProcess, Path]:
    """Run ``scanner ARGS`` with ``tmp_path/disk`` a fresh tmpfs of ``size_kb`` (holding a
    copy of ``seed`` as disk/session, read-only if asked); afterwards the disk's files are
    copied to ``tmp_path/after``. ``DISK`` in ``args`` stands for the mount point."""
    disk, after = tmp_path / "disk", tmp_path / "after"
    disk.mkdir()
    after.mkdir()
    cmd = " ".join(f"'{a}'" for a in [PY, "-m", "scanner", *[str(a).replace("DISK", str(disk)) for a in args]])
    script = f"mount -t tmpfs -o size={size_kb}k tmpfs '{disk}' || exit 99\n"
    if seed is not None:
        script += f"cp -a '{seed}' '{disk}/session' || exit 98\n"
    if readonly:
        script += f"mount -o remount,ro '{disk}' || exit 97\n"
    script += f"cd '{ROOT}'; {cmd}; rc=$?; cp -a '{disk}/.' '{after}/'; exit $rc\n"
    t0 = time.monotonic()
    proc = subprocess.run(["unshare", "-Urm", "sh", "-c", script], capture_output=True, text=True,
                          timeout=timeout)
    proc.elapsed = time.monotonic() - t0
    assert proc.returncode not in (97, 98, 99), proc.stderr
    return proc, after


# ------------------------------------------------------------------ --out and the file system
def test_out_that_is_a_file_or_under_a_file_is_refused(tmp_path):
    rig = small_rig(tmp_path)
    (tmp_path / "taken").write_text("not a folder")
    one_line_error(run_cli("capture", "--rig", rig, "--out", tmp_path / "taken"), 2, "is a file, not a folder")
    one_line_error(run_cli("capture", "--rig", rig, "--out", tmp_path / "taken" / "s"), 2,
                   str(tmp_path / "taken"), "is a file, not a folder")
    assert (tmp_path / "taken").read_text() == "not a folder"


def test_out_with_missing_parents_is_created(tmp_path):
    rig = small_rig(tmp_path)
    proc = run_cli("capture", "--rig", rig, "--out", tmp_path / "a" / "b" / "s", "--quiet")
    assert proc.returncode == 0, proc.stderr
    m = json.loads((tmp_path / "a" / "b" / "s" / "session.json").read_text())
    assert m["status"] == "complete" and len(m["views"]) == 1


@needs_small_disk
def test_out_on_a_read_only_disk_is_one_line_exit_3(tmp_path):
    rig = small_rig(tmp_path)
    proc, after = on_small_disk(tmp_path, ["capture", "--rig", rig, "--out", "DISK/s", "--quiet"],
                                size_kb=1024, readonly=True)
    one_line_error(proc, 3, "DISK".replace("DISK", str(tmp_path / "disk")), "Read-only file system")
    assert list(after.iterdir()) == []


@needs_small_disk
def test_process_on_a_read_only_session_changes_nothing(tmp_path, captured):
    proc, after = on_small_disk(tmp_path, ["process", "DISK/session"], size_kb=64 * 1024,
                                seed=captured, readonly=True)
    one_line_error(proc, 3, "Read-only file system")
    assert digest(after / "session") == digest(captured)


@needs_small_disk
@pytest.mark.parametrize("size_kb, flags, first", [
    (2000, [], "/view-000/frames.npy"),     # view 0's frames (44 x 80 KB) do not fit
    (6800, [], "/view-001/frames.npy"),     # view 0 fits, view 1's frames do not
    (300, ["--no-frames"], "/cloud.ply"),   # no frames: view 0's cloud (137 KB) does not fit
])
def test_disk_full_stops_at_the_first_failed_write_and_the_session_says_why(tmp_path, size_kb, flags, first):
    rig = small_rig(tmp_path, angles=(0.0, 180.0))
    proc, after = on_small_disk(tmp_path, ["capture", "--rig", rig, "--out", "DISK/s", "--quiet", *flags],
                                size_kb=size_kb)
    line = one_line_error(proc, 3, "No space left on device")
    reported = line.removeprefix("scanner: error: ").split("; then ")[0]
    assert first in reported and reported.endswith("No space left on device")  # the first failure first
    m = json.loads((after / "s" / "session.json").read_text())
    assert m["status"] == f"failed: {reported}"
    no_partial_files(after)
    written = m.get("frame_store", {}).get("written", {})
    if first == "/view-000/frames.npy":  # stopped at the first failed frame, those before kept
        assert m["views"] == [] and 0 < frames_on_disk(after / "s" / "view-000") == written["0"] < 44
    if first == "/view-001/frames.npy":
        assert [v["index"] for v in m["views"]] == [0] and frames_on_disk(after / "s" / "view-000") == 44
        assert 0 < frames_on_disk(after / "s" / "view-001") == written["1"] < 44
    for rec in m["views"]:  # a view the manifest lists is whole
        assert (after / "s" / f"view-{rec['index']:03d}" / "cloud.ply").is_file()
    assert not (after / "s" / ".space-reserve").exists()
    assert proc.elapsed < 60


@needs_small_disk
def test_disk_full_only_for_scan_ply_keeps_a_complete_session(tmp_path):
    """Both views' clouds fit (137 KB each, and 11 KB of depth, coverage and confidence
    images each, beside the 256 KB space reserve and an 11 KB session.json), the merged
    scan.ply (274 KB) does not."""
    rig = small_rig(tmp_path, angles=(0.0, 180.0))
    proc, after = on_small_disk(tmp_path, ["capture", "--rig", rig, "--out", "DISK/s", "--quiet",
                                           "--no-frames"], size_kb=580)
    line = one_line_error(proc, 3, "scan.ply: No space left on device")
    m = json.loads((after / "s" / "session.json").read_text())
    assert m["status"] == "complete" and [v["index"] for v in m["views"]] == [0, 1]
    assert m["scan_ply"] == f"not written: {line.removeprefix('scanner: error: ')}"
    assert not (after / "s" / "scan.ply").exists()
    no_partial_files(after)


@needs_small_disk
def test_disk_full_on_process_keeps_the_old_clouds(tmp_path, captured):
    used = sum(p.stat().st_size for p in captured.rglob("*") if p.is_file())
    proc, after = on_small_disk(tmp_path, ["process", "DISK/session"], size_kb=used // 1024 + 200,
                                seed=captured)
    one_line_error(proc, 3, "No space left on device")
    assert digest(after / "session") == digest(captured)


# ------------------------------------------------------------------ signals and resume
def _scan_until_view_1_is_being_captured(rig: Path, out: Path, sig: int) -> subprocess.Popen:
    proc = subprocess.Popen([PY, "-m", "scanner", "capture", "--rig", str(rig), "--out", str(out),
                             "--quiet"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 120
    while not list((out / "view-001").glob("frames.npy*")):  # view 1 is being captured
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(sig)
    return proc


def test_sigterm_stops_like_ctrl_c_and_resume_finishes_the_scan(tmp_path):
    angles = (0.0, 72.0, 144.0, 216.0, 288.0)
    rig = small_rig(tmp_path, angles=angles)
    out = tmp_path / "s"
    proc = _scan_until_view_1_is_being_captured(rig, out, signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr and "stopped by SIGTERM" in stderr
    m = json.loads((out / "session.json").read_text())
    assert m["status"] == "aborted: SIGTERM"
    done = [v["index"] for v in m["views"]]
    # views are recorded behind the capture (decoded while the next one is captured), so
    # a later view than 1 may have been under way
    assert done == list(range(len(done))) and 1 <= len(done) < len(angles)
    assert (out / "scan.ply").is_file()  # the views captured are kept
    kept = {i: (out / f"view-{i:03d}" / "cloud.ply").read_bytes() for i in done}

    res = run_cli("capture", "--resume", out, "--quiet")
    assert res.returncode == 0, res.stderr
    m = json.loads((out / "session.json").read_text())
    assert m["status"] == "complete" and [v["index"] for v in m["views"]] == list(range(len(angles)))
    for i in range(len(angles)):
        assert frames_on_disk(out / f"view-{i:03d}") == len(m["pattern_names"])
    for i, data in kept.items():  # the views finished before are kept as they were
        assert (out / f"view-{i:03d}" / "cloud.ply").read_bytes() == data
    no_partial_files(out)
    whole = tmp_path / "whole"
    assert run_cli("capture", "--rig", rig, "--out", whole, "--quiet").returncode == 0
    w = json.loads((whole / "session.json").read_text())
    for a, b in zip(m["views"], w["views"]):  # the same views as a scan never stopped
        assert a["points"] == pytest.approx(b["points"], rel=0.01)
    assert m["summary"]["points"] == pytest.approx(w["summary"]["points"], rel=0.01)


def test_resume_refuses_a_changed_rig_file_and_a_complete_session(tmp_path, captured):
    session = copy_session(captured, tmp_path / "s")
    m = json.loads((session / "session.json").read_text())
    rig_file = Path(m["rig_file"])
    one_line_error(run_cli("capture", "--resume", session), 2, "the session is complete")
    m["status"] = "aborted by user"
    m["views"] = m["views"][:1]
    (session / "session.json").write_text(json.dumps(m))
    changed = tmp_path / "changed.yaml"
    data = yaml.safe_load(rig_file.read_text())
    data["camera"]["lens"]["fx"] += 10
    changed.write_text(yaml.safe_dump(data))
    one_line_error(run_cli("capture", "--resume", session, "--rig", changed), 2,
                   "changed since the capture", "lens.fx: was")
    before = digest(session)
    data["camera"]["lens"]["fx"] -= 10
    data["name"] = "renamed"  # a change that does not matter
    data["scan"]["timeouts"] = {"frame_s": 9.0}
    changed.write_text(yaml.safe_dump(data))
    res = run_cli("capture", "--resume", session, "--rig", changed, "--quiet")
    assert res.returncode == 0, res.stderr
    after = digest(session)
    assert after["view-000/cloud.ply"] == before["view-000/cloud.ply"]
    assert json.loads((session / "session.json").read_text())["status"] == "complete"


# ------------------------------------------------------------------ frames on disk
def run_here(capsys, *args) -> tuple[int, str]:
    """The CLI in this process (no interpreter to start): its exit status and its one
    stderr line, if any; never a traceback."""
    code = cli.main([str(a) for a in args])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err and len(lines) <= 1, err
    assert not lines or lines[0].startswith("scanner: error: ")
    return code, (lines[0] if lines else "")


def _cut_frames(session: Path, view: int, frame: int, extra: int = 1000) -> None:
    """Cut a view's frames.npy short ``extra`` bytes into frame ``frame`` (a torn copy)."""
    path = session / f"view-{view:03d}" / "frames.npy"
    frame_bytes = int(np.prod(np.load(path, mmap_mode="r").shape[1:]))
    with open(path, "r+b") as f:
        f.truncate(128 + frame * frame_bytes + extra)


def test_process_of_the_saved_frames_gives_the_captured_cloud(tmp_path, captured, capsys):
    session = copy_session(captured, tmp_path / "s")
    assert run_here(capsys, "process", session) == (0, "")
    a, b = read_ply(captured / "scan.ply"), read_ply(session / "scan.ply")
    assert len(a) == len(b) > 8000
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.colors, b.colors)


def test_a_torn_frames_file_is_one_line_from_process_and_resume(tmp_path, captured, capsys):
    session = copy_session(captured, tmp_path / "s")
    names = json.loads((session / "session.json").read_text())["pattern_names"]
    _cut_frames(session, 1, 30)
    before = digest(session)
    one_line_error(run_cli("process", session), 2, "view 001, frame 030", f"({names[30]}): truncated",
                   "30 whole frames of 44")
    assert digest(session) == before
    _edit_json(session / "session.json", status="aborted by user")  # view 1 finished, its frames torn
    before = digest(session)
    code, line = run_here(capsys, "capture", "--resume", session)
    assert code == 2 and "view 001, frame 030" in line and "truncated" in line
    assert digest(session) == before


def test_old_png_sessions_still_process_and_resume(tmp_path, captured, capsys):
    """A session of one PNG a frame (view-NNN/frames/NNN-NAME.png, no frame_store), as
    scans wrote them before frames.npy: processed to the same cloud, resumed in its layout."""
    session = copy_session(captured, tmp_path / "s")
    m = json.loads((session / "session.json").read_text())
    for view in (0, 1):
        stack = np.load(session / f"view-{view:03d}" / "frames.npy")
        (session / f"view-{view:03d}" / "frames").mkdir()
        for i, name in enumerate(m["pattern_names"]):
            (session / f"view-{view:03d}" / "frames" / f"{i:03d}-{name}.png").write_bytes(encode_png(stack[i]))
        (session / f"view-{view:03d}" / "frames.npy").unlink()
    del m["frame_store"]
    (session / "session.json").write_text(json.dumps(m))
    (session / "scan.ply").unlink()
    assert run_here(capsys, "process", session) == (0, "")
    np.testing.assert_array_equal(read_ply(session / "scan.ply").points, read_ply(captured / "scan.ply").points)
    # resumed, the missing view is captured in the session's own layout
    shutil.rmtree(session / "view-001")
    _edit_json(session / "session.json", status="aborted by user", views=m["views"][:1])
    assert run_here(capsys, "capture", "--resume", session, "--quiet") == (0, "")
    assert len(list((session / "view-001" / "frames").glob("*.png"))) == 44
    assert not (session / "view-001" / "frames.npy").exists()
    assert "frame_store" not in json.loads((session / "session.json").read_text())
    code, line = run_here(capsys, "export-frames", session)
    assert code == 2 and "PNG files already" in line


def test_export_frames_writes_each_frame_as_png(tmp_path, captured, capsys):
    session = copy_session(captured, tmp_path / "s")
    res = run_cli("export-frames", session)
    assert res.returncode == 0, res.stderr
    assert "wrote 88 frames of 2 view(s)" in res.stdout
    names = json.loads((session / "session.json").read_text())["pattern_names"]
    pngs = sorted((session / "png" / "view-001").iterdir())
    assert [p.name for p in pngs] == [f"{i:03d}-{n}.png" for i, n in enumerate(names)]
    stack = np.load(session / "view-001" / "frames.npy")
    np.testing.assert_array_equal(read_image(str(pngs[17])), stack[17])
    (tmp_path / "file").write_text("x")
    code, line = run_here(capsys, "export-frames", session, "--out", tmp_path / "file")
    assert code == 2 and "is a file, not a folder" in line
    _cut_frames(session, 0, 5)
    code, line = run_here(capsys, "export-frames", session, "--out", tmp_path / "e")
    assert code == 2 and "view 000, frame 005" in line and "truncated" in line
    assert not (tmp_path / "e").exists()  # every view is checked before a file is written


# ------------------------------------------------------------------ process: no silent loss
def test_process_with_nan_threshold_or_nothing_left_overwrites_nothing(tmp_path, captured):
    session = copy_session(captured, tmp_path / "s")
    before = digest(session)
    one_line_error(run_cli("process", session, "--shadow-threshold", "nan"), 2, "shadow_threshold",
                   "finite number")
    assert digest(session) == before
    one_line_error(run_cli("process", session, "--shadow-threshold", "250"), 2, "no point",
                   "nothing was overwritten", "--allow-empty")
    assert digest(session) == before
    res = run_cli("process", session, "--shadow-threshold", "250", "--allow-empty")
    assert res.returncode == 0, res.stderr
    assert json.loads((session / "session.json").read_text())["views"][0]["points"] == 0
    no_partial_files(session)


def test_process_of_a_session_without_views_keeps_scan_ply(tmp_path, captured):
    session = copy_session(captured, tmp_path / "s")
    m = json.loads((session / "session.json").read_text())
    m["views"] = []
    (session / "session.json").write_text(json.dumps(m))
    before = digest(session)
    one_line_error(run_cli("process", session), 2, "no finished view")
    assert digest(session) == before


def test_process_marks_a_stopped_session_complete_when_it_holds_every_view(tmp_path, captured):
    session = copy_session(captured, tmp_path / "s")
    m = json.loads((session / "session.json").read_text())
    m["status"] = "failed: camera disconnected"
    (session / "session.json").write_text(json.dumps(m))
    assert run_cli("process", session).returncode == 0
    assert json.loads((session / "session.json").read_text())["status"] == "complete"


@pytest.mark.parametrize("damage, words", [
    (lambda p: p.write_bytes(b"\xff\xfe{}"), "not a text file"),
    (lambda p: p.write_text("null"), "expected a JSON object"),
    (lambda p: _edit_json(p, codec="graycode"), "codec"),
    (lambda p: _edit_json(p, camera_size_wh=None), "camera_size_wh"),
    (lambda p: _edit_json(p, views=[{"index": 0}]), "views.0.angle_deg"),
    (lambda p: _edit_json(p, views=[{"index": 0, "angle_deg": "left"}]), "views.0.angle_deg"),
    (lambda p: _edit_json(p, pattern_names=[]), "pattern_names"),
    (lambda p: _edit_json(p, frame_format=True), "frame_format"),  # found by the fuzz test
    (lambda p: _edit_json(p, frame_format={"channels": 2}), "frame_format.channels"),
    (lambda p: p.write_text("[" * 100000), "nested too deeply"),
    (lambda p: _drop_projector(p), "calibration: holds no projector"),  # found by the fuzz test
])
def test_damaged_session_json_is_one_line_exit_2(tmp_path, captured, damage, words):
    session = copy_session(captured, tmp_path / "s")
    damage(session / "session.json")
    one_line_error(run_cli("process", session), 2, str(session / "session.json"), words)
    one_line_error(run_cli("capture", "--resume", session), 2, words)


def _drop_projector(path: Path) -> None:
    m = json.loads(path.read_text())
    m["calibration"].pop("projector")
    m["status"] = "aborted by user"  # so that --resume reads the calibration too
    path.write_text(json.dumps(m))


def _edit_json(path: Path, **fields) -> None:
    m = json.loads(path.read_text())
    for k, v in fields.items():
        if v is None:
            m.pop(k)
        else:
            m[k] = v
    path.write_text(json.dumps(m))


# ------------------------------------------------------------------ rig files that must not validate
def _set(path: str, value):
    def edit(d):
        node = d
        *parents, last = path.split(".")
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node.setdefault(p, {})
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return edit


@pytest.mark.parametrize("field, value, words", [
    ("camera.lens.cx", float("nan"), "finite number"),
    ("camera.lens.dist.1", float("inf"), "finite number"),
    ("projector.world_from_projector.rotvec_deg.1", float("nan"), "finite number"),
    ("projector.world_from_projector.translation_mm.0", float("-inf"), "finite number"),
    ("camera.white_level_dn", float("nan"), "finite number"),
    ("camera.lens.fy", True, "not true/false"),
    ("camera.lens.size_wh", [100000, 100000], "less than or equal to 32768"),
    ("camera.lens.size_wh", [2**63, 10], "less than or equal to 32768"),
    ("camera.exposure_us", 500000, "above the sensor's max_exposure_us"),
    ("camera.seed", -1, "greater than or equal to 0"),
    ("scan.angles_deg.0", float("nan"), "finite number"),
    ("scan.timeouts.frame_s", True, "not true/false"),
])
def test_rig_values_that_validated_before_are_refused_by_check(tmp_path, field, value, words):
    rig = small_rig(tmp_path, base="sim-rig.yaml", edit=_set(field, value))
    line = one_line_error(run_cli("check", "--rig", rig), 2, words)
    shown = field.rsplit(".", 1)[0] if field.split(".")[-1].isdigit() else field
    assert shown in line
    assert len(line) < 300


def test_texture_high_below_low_is_refused(tmp_path):
    scene = yaml.safe_load((CONFIGS / "scenes" / "vdi2634.yaml").read_text())
    plane = next(o for o in scene["objects"] if o["kind"] == "plane")
    plane["texture"] = {"kind": "noise", "low": 0.8, "high": 0.3}
    (tmp_path / "scene.yaml").write_text(yaml.safe_dump(scene))
    rig = small_rig(tmp_path, base="sim-rig.yaml", edit=_set("scene", str(tmp_path / "scene.yaml")))
    one_line_error(run_cli("check", "--rig", rig), 2, "texture.high", "must be at least low")


def test_a_scan_that_cannot_fit_in_memory_is_refused_before_allocating(tmp_path):
    def huge(d):
        d["camera"]["lens"].update(size_wh=[32768, 32768], fx=40000.0, fy=40000.0, cx=16384.0, cy=16384.0)
    rig = small_rig(tmp_path, base="sim-rig.yaml", edit=huge)
    proc = run_cli("capture", "--rig", rig, "--out", tmp_path / "s")
    one_line_error(proc, 2, "32768x32768 camera", "GiB of memory", "free")
    assert not (tmp_path / "s").exists() and proc.elapsed < 30
    one_line_error(run_cli("check", "--rig", rig), 2, "GiB of memory")


# ------------------------------------------------------------------ files that are not what they claim
@pytest.mark.parametrize("content, words", [
    (b"\xff\xd8\xff\xe0\x00\x10JFIF\x00\x01", "not a text file"),
    (b"name: x\x00y\n", "NUL bytes"),
    (b"a: " + b"[" * 5000 + b"]" * 5000, "nested 5000 levels deep"),
    (b"".join(b" " * i + b"a:\n" for i in range(2000)), "nested too deeply"),
    (b"a: [1, 2\nb: 3\n", "line 2: not valid YAML"),
])
@pytest.mark.parametrize("option", ["--rig", "--board"])
def test_unreadable_files_are_one_line_exit_2(tmp_path, content, words, option):
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(content)
    args = ["check", "--rig", bad] if option == "--rig" else ["board", bad, "--out", tmp_path / "b.png"]
    one_line_error(run_cli(*args), 2, str(bad), words)


def test_unknown_key_hiding_a_required_one_suggests_it(tmp_path):
    def typo(d):
        d["camera"]["kind_typo"] = d["camera"].pop("kind")
    line = one_line_error(run_cli("check", "--rig", small_rig(tmp_path, base="sim-rig.yaml", edit=typo)), 2)
    assert line.endswith("camera.kind_typo: unknown field (did you mean 'kind'?)")


def test_error_lines_are_capped(tmp_path):
    rig = small_rig(tmp_path, base="sim-rig.yaml", edit=_set("camera.lens.fx", "9" * 400 + "x"))
    line = one_line_error(run_cli("check", "--rig", rig), 2, "camera.lens.fx")
    assert len(line) < 250


# ------------------------------------------------------------------ what fails on the way out
def test_close_failure_after_a_complete_scan_is_a_warning(tmp_path, monkeypatch, capsys):
    from scanner import cli
    from scanner.errors import DeviceError
    from scanner.rig import Rig

    def failing_close(self):
        Rig._real_close(self)
        raise DeviceError("could not close turntable: it did not answer (check its power and cable)")

    monkeypatch.setattr(Rig, "_real_close", Rig.close, raising=False)
    monkeypatch.setattr(Rig, "close", failing_close)
    rig = small_rig(tmp_path)
    code = cli.main(["capture", "--rig", str(rig), "--out", str(tmp_path / "s"), "--quiet"])
    assert code == 0
    assert "scanner: warning: the scan completed, then could not close turntable" in capsys.readouterr().err
    m = json.loads((tmp_path / "s" / "session.json").read_text())
    assert m["status"] == "complete"


def test_the_scans_own_error_is_reported_first_and_close_failures_after_it(tmp_path, monkeypatch, capsys):
    from scanner import cli
    from scanner.errors import DeviceError
    from scanner.rig import Rig
    from scanner.session import SessionWriter
    from sim.devices import SimCamera

    grabs = {"n": 0}
    real_grab = SimCamera.grab

    def grab(self, *a, **k):
        grabs["n"] += 1
        if grabs["n"] > 60:
            raise DeviceError("camera disconnected")
        return real_grab(self, *a, **k)

    def failing_close(self):
        Rig._real_close(self)
        raise DeviceError("could not close turntable: no reply to M18")

    def failing_finish(self, *a, **k):
        raise OSError(28, "No space left on device", str(self.root / "scan.ply"))

    monkeypatch.setattr(SimCamera, "grab", grab)
    monkeypatch.setattr(Rig, "_real_close", Rig.close, raising=False)
    monkeypatch.setattr(Rig, "close", failing_close)
    monkeypatch.setattr(SessionWriter, "finish", failing_finish)
    code = cli.main(["capture", "--rig", str(small_rig(tmp_path, angles=(0.0, 90.0))),
                     "--out", str(tmp_path / "s"), "--quiet"])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 3 and len(lines) == 1, err
    first, *rest = lines[0].removeprefix("scanner: error: ").split("; ")
    assert first == "camera disconnected"
    assert "No space left on device" in rest[0] and "no reply to M18" in rest[1]


def test_no_outputs_are_mapped_ahead_for_a_view_that_none_follows(tmp_path, captured, capsys, monkeypatch):
    """After each one-pass view the next view's outputs are mapped ahead, except after the
    last view to be decoded: of ``scanner process``, of a scan, and of a resumed scan
    whose last unfinished view is not the plan's last."""
    from scanner.pipeline import ScanPipeline

    flags = []
    real = ScanPipeline.decode_view

    def recording(self, *args, **kwargs):
        flags.append(kwargs.get("more_views", True))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(ScanPipeline, "decode_view", recording)
    session = copy_session(captured, tmp_path / "s")
    assert run_here(capsys, "process", session) == (0, "")
    assert flags == [True, False]
    m = json.loads((session / "session.json").read_text())
    shutil.rmtree(session / "view-000")  # view 0 to scan again, view 1 finished
    _edit_json(session / "session.json", status="aborted by user", views=m["views"][1:])
    flags.clear()
    assert run_here(capsys, "capture", "--resume", session, "--quiet") == (0, "")
    assert flags == [False]
    assert [v["index"] for v in json.loads((session / "session.json").read_text())["views"]] == [0, 1]
