"""The configs that ship with scanner: rig files, scenes, boards, artefacts and meshes.

They live in the repository's top-level ``configs/`` folder, and the wheel carries that
folder as ``scanner/configs`` (pyproject.toml maps the package ``scanner.configs`` onto
it). They are found relative to this package, never the working directory, so the
defaults work from any folder: installed from a wheel, editable (``pip install -e``) or
straight from a checkout.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from .errors import ConfigError

ConfigKind = Literal["rig", "board", "artefact", "scene"]
# the folder under configs/ that holds each kind, and the kind's default file there
KINDS: dict[ConfigKind, tuple[str, str]] = {
    "rig": ("", "sim-rig.yaml"),
    "board": ("boards", "sim-checker-9x7-30mm.yaml"),
    "artefact": ("artefacts", "vdi2634.yaml"),
    "scene": ("scenes", "vdi2634.yaml"),  # the validation scene of the sim board mover
}

_PACKAGE = Path(__file__).resolve().parent
# an installed wheel holds scanner/configs; a checkout or an editable install has the
# repository's configs/ beside the package
_CANDIDATES = (_PACKAGE / "configs", _PACKAGE.parent / "configs")


def configs_dir() -> Path:
    """The folder of the shipped configs (scanner/configs in a wheel, else configs/ beside
    the package)."""
    for folder in _CANDIDATES:
        if (folder / KINDS["rig"][1]).is_file():
            return folder
    raise ConfigError(f"the shipped configs are missing (looked in {', '.join(map(str, _CANDIDATES))}); "
                      "reinstall scanner")


def shipped(name: str) -> Path:
    """A shipped config file by its path under configs/, e.g. ``boards/sim-checker-9x7-30mm.yaml``."""
    folder = configs_dir()
    if not (folder / name).is_file():
        raise ConfigError(f"{name}: no such shipped config in {folder}")
    return folder / name


def shipped_names(kind: ConfigKind = "rig") -> list[str]:
    """The names (file names without .yaml) of the shipped configs of one kind; empty
    when the configs are missing."""
    try:
        base = configs_dir() / KINDS[kind][0]
    except ConfigError:
        return []
    return sorted(p.stem for p in base.glob("*.yaml"))


def default_name(kind: ConfigKind = "rig") -> str:
    """The name of the shipped config used when none is given (``sim-rig`` for rigs)."""
    return Path(KINDS[kind][1]).stem


def find_config(value: str | Path | None, kind: ConfigKind = "rig") -> Path:
    """The config file ``value`` names: None is the kind's shipped default; an existing
    file is taken as given; otherwise a bare name (``sim-turntable`` or
    ``sim-turntable.yaml``) is a shipped config of that kind. A value with a folder in
    it stays a path (a missing one is reported when it is read); a bare name that is
    neither a file nor shipped is an error that lists the shipped names."""
    folder, default = KINDS[kind]
    if value is None:
        return shipped(str(Path(folder, default)))
    if not str(value).strip():
        raise ConfigError(f"expected a {kind} file or the name of a shipped {kind} (got '')")
    path = Path(value)
    if path.is_file() or len(path.parts) != 1:
        return path
    stem = path.name[:-len(".yaml")] if path.name.endswith(".yaml") else path.name
    names = shipped_names(kind)
    if stem in names:
        return shipped(str(Path(folder, f"{stem}.yaml")))
    raise ConfigError(f"{value}: no such file, and no shipped {kind} of that name "
                      f"(shipped {kind}s: {', '.join(names) if names else 'none found'})")
