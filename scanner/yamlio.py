"""YAML files of the project (rig, scene, calibration, board, artefact files): safe
loading and one-line errors that name the file, the field path and what was expected.

Every file kind goes through ``load_model`` (or ``read_yaml_mapping`` then
``validate_model``), so they all report mistakes the same way."""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from .errors import ConfigError
from .plugins import PLUGIN_TAG

M = TypeVar("M", bound=BaseModel)
MAX_ECHO = 60  # characters of a wrong value repeated in an error line
MAX_NESTING = 64  # YAML nesting deeper than this is refused (no config is nearly this deep)


def shorten(text: str, limit: int = MAX_ECHO) -> str:
    """``text`` cut to ``limit`` characters, with an ellipsis when cut."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


VALIDATOR_BRANCHES = ("function-after[", "function-before[", "function-wrap[", "function-plain[")


def _node_at(loc: tuple, data: object) -> object:
    node = data
    for item in loc:
        if isinstance(node, dict):
            node = node.get(item)
        elif isinstance(node, list) and isinstance(item, int) and 0 <= item < len(node):
            node = node[item]
        else:
            return None
    return node


def _misspelt(loc: tuple, data: object) -> str | None:
    """For a missing field, the key beside it that looks like a misspelling of it."""
    parent, name = _node_at(loc[:-1], data), loc[-1]
    if not isinstance(parent, dict) or not isinstance(name, str):
        return None
    keys = [k for k in parent if isinstance(k, str) and k != name]
    close = difflib.get_close_matches(name, keys, n=1, cutoff=0.6)
    return close[0] if close else None


def _data_loc(loc: tuple, data: object) -> tuple:
    """The location as the user wrote it: pydantic adds the ``kind`` tag of a
    discriminated union (and union branch names) to the location; leave those out."""
    parts, node = [], data
    for item in loc:
        if isinstance(node, dict) and item not in node and item in (node.get("kind"), PLUGIN_TAG):
            continue  # a union tag, not a field
        if isinstance(node, dict) and item not in node and isinstance(item, str) and (
                item[:1].isupper() or item.startswith(VALIDATOR_BRANCHES)):
            continue  # a union branch (a model name, or a model with a validator)
        parts.append(item)
        if isinstance(node, dict):
            node = node.get(item)
        elif isinstance(node, list) and isinstance(item, int) and item < len(node):
            node = node[item]
        else:
            node = None
    return tuple(parts)


def _field_path(loc: tuple) -> str:
    return ".".join(str(p) for p in loc) or "(top level)"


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
    written = _data_loc(raw, data)
    loc = _field_path(written)
    msg = e["msg"]
    typo = _misspelt(written, data) if e["type"] == "missing" else None
    if typo is not None:  # 'kind_typo: sim': say so, not only that 'kind' is missing
        parent = loc.rpartition(".")[0]
        loc = f"{parent}.{typo}" if parent else typo
        msg = f"unknown field (did you mean {written[-1]!r}?)"
    elif e["type"] == "extra_forbidden":
        msg = "unknown field (misspelt?)"
    elif e["type"] == "value_error" and "error" in e.get("ctx", {}):
        error = e["ctx"]["error"]
        msg = str(error)  # our own check: its text says it all
        if isinstance(getattr(error, "field", None), str):
            loc = error.field if loc == "(top level)" else f"{loc}.{error.field}"
    got = e.get("input")
    quiet = e["type"] in ("missing", "extra_forbidden") or isinstance(got, (dict, list))
    shown = "" if quiet else f" (got {shorten(repr(got))})"
    where = "" if loc == "(top level)" else f"{loc}: "
    return f"{path}: {where}{msg}{shown}"


def read_yaml_mapping(path: Path, what: str = "sections") -> dict:
    """The top-level mapping of a YAML file (safe loading), or ConfigError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: file not found" if not path.is_dir() else f"{path}: is a folder, not a file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text file (byte {raw[exc.start]:#04x} at offset {exc.start} "
                          "is not UTF-8; is it the right file?)") from None
    if "\x00" in text:
        raise ConfigError(f"{path}: not a text file (it holds NUL bytes at offset {text.index(chr(0))}; "
                          "is it the right file?)")
    data = parse_yaml(text, path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of {what} at the top level")
    return data


def parse_yaml(text: str, path: Path) -> object:
    """``text`` parsed with safe loading, or ConfigError with one line naming ``path``."""
    depth = _nesting(text)
    if depth > MAX_NESTING:
        raise ConfigError(f"{path}: nested {depth} levels deep (at most {MAX_NESTING}); is it the right file?")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        where = f" line {mark.line + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or getattr(exc, "reason", None) or type(exc).__name__
        raise ConfigError(f"{path}:{where}: not valid YAML ({' '.join(str(problem).split())})") from None
    except RecursionError:
        raise ConfigError(f"{path}: nested too deeply to read; is it the right file?") from None


def _nesting(text: str) -> int:
    """An upper bound of a YAML text's flow nesting (brackets), found without parsing it."""
    import numpy as np

    codes = np.frombuffer(text.encode("utf-8", "surrogatepass"), np.uint8)
    step = (codes == ord("[")).astype(np.int32) + (codes == ord("{"))
    step -= (codes == ord("]")).astype(np.int32) + (codes == ord("}"))
    return int(np.cumsum(step).max(initial=0))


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
