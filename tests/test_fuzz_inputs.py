"""Property-based fuzzing of what users hand the CLI: random mutations of the shipped rig
and board files and of a real session.json never end in anything but success or the
one-line error, and never hang. A bounded number of examples runs in CI (derandomized,
so a failure repeats); raise FUZZ_EXAMPLES locally to search longer."""

from __future__ import annotations

import copy
import json
import os
import shutil
from datetime import timedelta
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scanner import cli

from .conftest import CONFIGS
from .test_faults import small_rig

EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "150"))
FUZZ = settings(max_examples=EXAMPLES, deadline=timedelta(seconds=20), derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

NASTY = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1e300, -1e-300, 2**63, "", "sim", "nan", "1e999", [], {}, [0, 0], [1e9, 1e9]]),
    st.text(max_size=12),
    st.lists(st.one_of(st.integers(-5, 10**6), st.floats(), st.text(max_size=3)), max_size=4),
    st.dictionaries(st.text(max_size=6), st.integers(), max_size=2),
)


def _paths(node, prefix=()):
    """Every location in a parsed YAML/JSON tree."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


@st.composite
def mutated(draw, tree):
    """``tree`` with one to three locations replaced, deleted or renamed."""
    tree = copy.deepcopy(tree)
    for _ in range(draw(st.integers(1, 3))):
        locations = [p for p in _paths(tree) if p]
        if not locations:
            break
        loc = draw(st.sampled_from(locations))
        parent = tree
        for key in loc[:-1]:
            parent = parent[key]
        action = draw(st.sampled_from(["replace", "replace", "delete", "rename"]))
        if action == "replace":
            parent[loc[-1]] = draw(NASTY)
        elif action == "delete":
            del parent[loc[-1]]
        elif isinstance(parent, dict):
            parent[str(loc[-1]) + draw(st.sampled_from(["_", "s", "x"]))] = parent.pop(loc[-1])
    return tree


@st.composite
def damaged_text(draw, text: str):
    """``text`` with a few bytes changed, inserted or cut (YAML-level damage)."""
    data = bytearray(text.encode())
    for _ in range(draw(st.integers(1, 4))):
        at = draw(st.integers(0, len(data)))
        kind = draw(st.sampled_from(["set", "insert", "cut"]))
        byte = draw(st.sampled_from(list(b":-[]{}'\"#&*!|>%@`\t\n ") + [0, 0xFF, 0xC3]))
        if kind == "set" and at < len(data):
            data[at] = byte
        elif kind == "insert":
            data[at:at] = bytes([byte])
        else:
            del data[at:at + draw(st.integers(1, 40))]
    return bytes(data)


def run_main(capsys, argv) -> tuple[int, str]:
    """The CLI in this process: no exception may escape, stderr at most one line."""
    code = cli.main([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err
    assert len(lines) <= 1, err
    return code, (lines[0] if lines else "")


def _rig_tree(tmp_path) -> dict:
    return yaml.safe_load(small_rig(tmp_path, base="sim-rig.yaml").read_text())


@FUZZ
@given(data=st.data())
def test_mutated_rig_files_check_or_fail_in_one_line(tmp_path, capsys, data):
    tree = data.draw(mutated(_rig_tree(tmp_path)))
    path = tmp_path / "fuzz-rig.yaml"
    path.write_text(yaml.safe_dump(tree))
    code, line = run_main(capsys, ["check", "--rig", path])
    assert code in (0, 2, 3), line
    if code == 2:
        assert line.startswith(f"scanner: error: {path}")
    if code == 3:
        assert "device(s) failed" in line


@FUZZ
@given(data=st.data())
def test_damaged_rig_text_checks_or_fails_in_one_line(tmp_path, capsys, data):
    path = tmp_path / "fuzz-rig.yaml"
    text = small_rig(tmp_path, base="sim-rig.yaml").read_text()
    path.write_bytes(data.draw(damaged_text(text)))
    code, line = run_main(capsys, ["check", "--rig", path])
    assert code in (0, 2, 3), line
    if code == 2:  # the rig file, or a file it names (a damaged path to the scene)
        assert line.startswith("scanner: error: ")


BOARDS = sorted((CONFIGS / "boards").glob("*.yaml"))


@FUZZ
@given(data=st.data(), board=st.sampled_from(BOARDS))
def test_mutated_board_files_print_or_fail_in_one_line(tmp_path, capsys, data, board):
    tree = data.draw(mutated(yaml.safe_load(board.read_text())))
    path = tmp_path / "fuzz-board.yaml"
    path.write_text(yaml.safe_dump(tree))
    code, line = run_main(capsys, ["board", path, "--out", tmp_path / "b.png", "--dpi", "50"])
    assert code in (0, 2), line
    if code == 2:
        assert line.startswith("scanner: error: ")


@pytest.fixture(scope="module")
def tiny_session(tmp_path_factory) -> Path:
    """A finished one-view session of a very small sim camera (quick to reprocess)."""
    tmp = tmp_path_factory.mktemp("tiny")

    def tiny(d):
        lens = d["camera"]["lens"]
        lens["size_wh"] = [lens["size_wh"][0] // 4, lens["size_wh"][1] // 4]
        for k in ("fx", "fy", "cx", "cy"):
            lens[k] = lens[k] / 4
    rig = small_rig(tmp, base="sim-rig.yaml", edit=tiny)
    assert cli.main(["capture", "--rig", str(rig), "--out", str(tmp / "s"), "--quiet"]) == 0
    return tmp / "s"


@FUZZ
@given(data=st.data())
def test_mutated_session_json_processes_or_fails_in_one_line(tmp_path, capsys, tiny_session, data):
    manifest = json.loads((tiny_session / "session.json").read_text())
    tree = data.draw(mutated(manifest))
    session = tmp_path / "fuzz-session"
    if session.exists():
        shutil.rmtree(session)
    shutil.copytree(tiny_session, session)
    (session / "session.json").write_text(json.dumps(tree))
    capsys.readouterr()
    code, line = run_main(capsys, ["process", session])
    assert code in (0, 2), line  # 2: the manifest (a calibration left without its projector too)
    json.loads((session / "session.json").read_text())  # whatever happened, it still parses
