"""Codecs are an open registry: a package registers a codec class (with its parameters'
model) under the ``scanner.codecs`` entry point group, and a rig file's ``scan.codec.kind``
picks it; nothing in scanner names it. Here a toy codec (plain binary code with inverse
frames) lives only in this test and scans the sim rig end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from scanner import ScanController, build_rig, load_rig, process_session
from scanner.config import parse_rig
from scanner.errors import ConfigError
from scanner.plugins import codec_kinds
from sim.world import SimWorld

from .conftest import CONFIGS, install_plugin

TOY_CODEC = '''
"""A third-party codec: plain binary code (not Gray) for columns and rows in stripes of two
projector pixels, each bit with its inverse, decoded with whole-array numpy (a pixel with
any weak bit is dropped)."""
import math
from typing import Literal

import numpy as np
from pydantic import Field

from scanner.codec_config import CodecConfig
from scanner.codecs.base import Codec
from scanner.types import CorrespondenceMap, PatternSequence


class ToyBinaryConfig(CodecConfig):
    kind: Literal["toy-binary"] = "toy-binary"
    threshold: float = Field(12.0, ge=0, le=255)

    def check_triangulation(self, method):
        pass  # rows are always coded


def _bits(n):
    return max(1, math.ceil(math.log2(n)))


class ToyBinaryCodec(Codec):
    Config = ToyBinaryConfig

    def pattern_names(self, size):
        w, h = size
        names = ["white", "black"]
        for axis, n in (("col", _bits(w)), ("row", _bits(h))):
            for k in range(n - 1):  # stripes of two pixels: finer ones blur away
                names += [f"{axis}{k:02d}", f"{axis}{k:02d}-inv"]
        return tuple(names)

    def generate(self, size):
        w, h = size
        names = self.pattern_names(size)
        out = np.empty((len(names), h, w), np.uint8)
        out[0], out[1] = 255, 0
        i = 2
        for length, along in ((w, 1), (h, 0)):
            n = _bits(length)
            for k in range(n - 1):
                line = (((np.arange(length) >> (n - 1 - k)) & 1) * 255).astype(np.uint8)
                plane = np.broadcast_to(line[None, :] if along else line[:, None], (h, w))
                out[i], out[i + 1] = plane, 255 - plane
                i += 2
        return PatternSequence(out, names)

    def decoder(self, size, shape):
        return ToyDecoder(self, size, shape)


class ToyDecoder:
    def __init__(self, codec, size, shape):
        self.codec, self.size, self.shape = codec, size, shape
        self.n = len(codec.pattern_names(size))
        self.frames = {}

    def feed(self, index, image):
        self.frames[index] = image.astype(np.int16)

    def result(self):
        f, thr = self.frames, self.codec.config.threshold
        white, black = f[0], f[1]
        valid = (white - black) > thr
        codes, i = [], 2
        for length in self.size:
            code = np.zeros(self.shape, np.int32)
            for k in range(_bits(length) - 1):
                d = f[i] - f[i + 1]
                valid &= np.abs(d) > thr
                code = (code << 1) | (d > 0)
                i += 2
            valid &= 2 * code < length
            codes.append(2.0 * code + 0.5)  # the centre of the stripe's two pixels
        u = np.where(valid, codes[0], np.nan).astype(np.float32)
        v = np.where(valid, codes[1], np.nan).astype(np.float32)
        return CorrespondenceMap(u, v, valid, valid.astype(np.float32),
                                 f[0].astype(np.uint8), f[1].astype(np.uint8), subpixel=True)
'''


@pytest.fixture
def toy_codec(tmp_path, monkeypatch):
    """A package 'toy-codecs' installed on sys.path with its entry point (as pip would)."""
    return install_plugin(tmp_path / "site", monkeypatch, "toy-codecs", TOY_CODEC, "scanner.codecs",
                          "toy-binary = toy_codecs:ToyBinaryCodec")


def _rig_with_codec(tmp_path, codec: dict):
    data = yaml.safe_load((CONFIGS / "sim-rig.yaml").read_text())
    data["scan"] = {**data["scan"], "codec": codec}
    return parse_rig(data, CONFIGS / "sim-rig.yaml"), data  # its paths resolve against configs/


def test_builtin_codecs_register_through_the_entry_point_group():
    assert "graycode" in codec_kinds()


def test_unknown_codec_kind_lists_the_installed_ones(toy_codec, tmp_path):
    with pytest.raises(ConfigError) as err:
        _rig_with_codec(tmp_path, {"kind": "phaseshift-9"})
    msg = str(err.value)
    assert "scan.codec" in msg and "no codec kind 'phaseshift-9'" in msg
    assert "graycode" in msg and "toy-binary" in msg and "\n" not in msg


def test_plugin_codec_parameters_are_rig_file_fields(toy_codec, tmp_path):
    with pytest.raises(ConfigError, match=r"scan\.codec\.threshold: Input should be less than or equal to 255"):
        _rig_with_codec(tmp_path, {"kind": "toy-binary", "threshold": 300})
    with pytest.raises(ConfigError, match=r"scan\.codec\.rule: unknown field"):
        _rig_with_codec(tmp_path, {"kind": "toy-binary", "rule": "robust"})
    rig, _ = _rig_with_codec(tmp_path, {"kind": "toy-binary", "threshold": 20})
    assert rig.scan.codec.kind == "toy-binary" and rig.scan.codec.threshold == 20


@pytest.mark.slow
def test_plugin_codec_scans_the_sim_rig_end_to_end(toy_codec, tmp_path):
    """The toy codec, picked by a rig file, captures, decodes, triangulates and writes a
    session that ``process`` redoes with the same codec (found again by its kind)."""
    rig_yaml = tmp_path / "toy-rig.yaml"
    data = yaml.safe_load((CONFIGS / "sim-rig.yaml").read_text())
    data["scan"] = {**data["scan"], "codec": {"kind": "toy-binary"}}
    data["scene"] = str((CONFIGS / data["scene"]).resolve())
    rig_yaml.write_text(yaml.safe_dump(data))
    config = load_rig(rig_yaml)
    with build_rig(config) as rig:
        result = ScanController(rig, out_dir=tmp_path / "session").run()
        truth = rig.backend(SimWorld).ground_truth()
    assert result.status == "complete"
    cloud = result.view_clouds[0]
    lit = truth.lit & truth.pure
    kept = np.zeros(lit.shape, bool)
    kept.ravel()[cloud.pixels] = True
    coverage = kept[lit].mean()
    err = np.linalg.norm(cloud.points - truth.points.reshape(-1, 3)[cloud.pixels], axis=1)
    ok = np.isfinite(err)
    print(f"toy codec: {len(cloud)} points, {100 * coverage:.1f} % of lit pixels, 3D error median "
          f"{np.median(err[ok]):.3f} mm, p95 {np.percentile(err[ok], 95):.3f} mm")
    assert coverage > 0.6  # any weak bit drops a pixel (OpenCV's rule keeps ~79 % with Gray code)
    assert np.median(err[ok]) < 0.8 and np.percentile(err[ok], 95) < 2.0  # 2-pixel stripes
    manifest = json.loads((tmp_path / "session" / "session.json").read_text())
    assert manifest["codec"] == {"kind": "toy-binary", "threshold": 12.0}
    again = process_session(tmp_path / "session")
    assert len(again.cloud) == len(result.cloud)
    np.testing.assert_array_equal(again.cloud.points, result.cloud.points)


def test_pyproject_registers_the_builtin_codecs():
    """The package's own metadata registers the built-ins; the fallback table agrees."""
    import tomllib

    from scanner.plugins import BUILTIN_CODECS

    meta = tomllib.loads((CONFIGS.parent / "pyproject.toml").read_text())
    assert meta["project"]["entry-points"]["scanner.codecs"] == BUILTIN_CODECS
