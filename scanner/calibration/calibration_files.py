"""Calibration files in every format a user brings or takes away, chosen by the file:
ours (calibration.yaml, complete), OpenCV FileStorage (``.yml``/``.yaml`` beginning
``%YAML``, ``.xml``) and a plain JSON form (the same flat names as FileStorage, values
as numbers and nested lists). The foreign forms carry lenses and extrinsics only."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..files import write_file_atomic
from ..yamlio import load_model
from .calibration_names import Entries, calibration_from_entries, entries_of
from .model import Calibration
from .opencv_io import read_filestorage, write_filestorage

FORMATS = ("scanner", "opencv", "json")


def file_format(path: Path) -> str:
    """scanner, opencv or json, from the suffix (and for YAML, its first line)."""
    suffix = path.suffix.lower()
    if suffix == ".json":
        return "json"
    if suffix == ".xml":
        return "opencv"
    if suffix in (".yml", ".yaml"):
        if path.is_file():
            with open(path, "rb") as f:
                head = f.read(16)
            return "opencv" if head.lstrip().startswith(b"%YAML") else "scanner"
        return "opencv" if suffix == ".yml" else "scanner"
    raise ConfigError(f"{path}: unknown calibration format {suffix or '(no suffix)'}: expected .yaml "
                      "(ours or OpenCV's), .yml or .xml (OpenCV FileStorage) or .json")


def read_json(path: Path) -> Entries:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a JSON object of named entries")
    out: Entries = {}
    for name, value in data.items():
        if isinstance(value, str):
            out[name] = value
            continue
        try:
            out[name] = np.asarray(value, np.float64)
        except (TypeError, ValueError):
            raise ConfigError(f"{path}: {name}: expected a number, a list of numbers or a matrix "
                              "(list of rows)") from None
    return out


def import_calibration(paths: list[Path], camera_size_wh: tuple[int, int] | None = None,
                       projector_size_wh: tuple[int, int] | None = None,
                       ) -> tuple[Calibration, dict[str, str]]:
    """A calibration from one file of any format, or the entries of several foreign
    files together (OpenCV's stereo sample writes intrinsics.yml and extrinsics.yml);
    with which names gave what (what -> name; empty for ours)."""
    for p in paths:
        if not Path(p).is_file():
            raise ConfigError(f"{p}: file not found")
    paths = [Path(p) for p in paths]
    kinds = [file_format(p) for p in paths]
    if "scanner" in kinds:
        if len(paths) > 1:
            raise ConfigError(f"{paths[kinds.index('scanner')]}: our calibration file is complete "
                              "on its own; give it alone")
        return load_model(Calibration, paths[0], "calibration fields"), {}
    entries: Entries = {}
    for p, kind in zip(paths, kinds):
        more = read_json(p) if kind == "json" else read_filestorage(p)
        for name in more:
            if name in entries:
                raise ConfigError(f"{p}: {name} is in an earlier file too; give each entry once")
        entries.update(more)
    where = paths[0].name if len(paths) == 1 else " + ".join(p.name for p in paths)
    return calibration_from_entries(entries, where, camera_size_wh, projector_size_wh)


def load_any_calibration(path: str | Path, camera_size_wh: tuple[int, int] | None = None,
                         projector_size_wh: tuple[int, int] | None = None) -> Calibration:
    """One calibration file of any format."""
    return import_calibration([Path(path)], camera_size_wh, projector_size_wh)[0]


def export_calibration(cal: Calibration, path: str | Path) -> str:
    """Write ``cal`` in the format ``path`` names (.yaml ours, .yml/.xml FileStorage,
    .json JSON); returns the format's name."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".yaml":
        cal.save(path)
        return "scanner"
    if suffix == ".json":
        data = {k: (v if isinstance(v, str) else np.asarray(v).tolist()) for k, v in entries_of(cal).items()}
        write_file_atomic(path, (json.dumps(data, indent=2) + "\n").encode("utf-8"))
        return "json"
    if suffix in (".yml", ".xml"):
        write_filestorage(entries_of(cal), path)
        return "opencv"
    raise ConfigError(f"{path}: expected .yaml (ours), .yml or .xml (OpenCV FileStorage) or .json")
