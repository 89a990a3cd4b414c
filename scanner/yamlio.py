"""YAML files of the project (rig, scene, calibration, board, artefact files): safe
loading and one-line errors that name the file, the field path and what was expected.

Every file kind goes through ``load_model`` (or ``read_yaml_mapping`` then
``validate_model``), so they all report mistakes the same way."""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from .errors import ConfigError
from .plugins import PLUGIN_TAG

M = TypeVar("M", bound=BaseModel)


def _field_path(loc: tuple, data: object) -> str:
    """The dotted path as the user wrote it: pydantic adds the ``kind`` tag of a
    discriminated union (and union branch names) to the location; leave those out."""
    parts, node = [], data
    for item in loc:
        if isinstance(node, dict) and item not in node and item in (node.get("kind"), PLUGIN_TAG):
            continue  # a union tag, not a field
        if isinstance(node, dict) and item not in node and isinstance(item, str) and item[:1].isupper():
            continue  # a union branch (a model name)
        parts.append(str(item))
        if isinstance(node, dict):
            node = node.get(item)
        elif isinstance(node, list) and isinstance(item, int) and item < len(node):
            node = node[item]
        else:
            node = None
    return ".".join(parts) or "(top level)"


def format_validation_error(path: Path, err: ValidationError, data: object = None,
                            aliases: dict[tuple, tuple] | None = None) -> str:
    """One line for a pydantic error: ``FILE: field.path: what was expected (got X)``.
    ``aliases`` maps a location prefix of the model to what the file wrote instead."""
    errors = err.errors(include_url=False)
    # in unions pydantic reports every branch: the deepest location is the real mistake
    e = max(errors, key=lambda item: len(item["loc"]))
    raw = tuple(e["loc"])
    for prefix, written in (aliases or {}).items():
        if raw[: len(prefix)] == prefix:
            raw = written + raw[len(prefix):]
            break
    loc = _field_path(raw, data)
    msg = e["msg"]
    if e["type"] == "extra_forbidden":
        msg = "unknown field (misspelt?)"
    elif e["type"] == "value_error" and "error" in e.get("ctx", {}):
        msg = str(e["ctx"]["error"])  # our own check: its text says it all
    got = e.get("input")
    quiet = e["type"] in ("missing", "extra_forbidden") or isinstance(got, (dict, list))
    shown = "" if quiet else f" (got {got!r})"
    where = "" if loc == "(top level)" else f"{loc}: "
    return f"{path}: {where}{msg}{shown}"


def read_yaml_mapping(path: Path, what: str = "sections") -> dict:
    """The top-level mapping of a YAML file (safe loading), or ConfigError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: file not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark else ""
        raise ConfigError(f"{path}:{where}: not valid YAML ({getattr(exc, 'problem', exc)})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of {what} at the top level")
    return data


def validate_model(model: type[M], data: dict, source: Path,
                   aliases: dict[tuple, tuple] | None = None) -> M:
    """``model`` validated from ``data`` read from ``source``; ConfigError with one line."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(source, exc, data, aliases)) from None


def load_model(model: type[M], path: str | Path, what: str = "sections") -> M:
    """A YAML file validated as ``model``."""
    path = Path(path)
    return validate_model(model, read_yaml_mapping(path, what), path)
