"""The parameters every codec's config model shares, and how a scan plan's ``codec``
section finds its model: ``kind`` names a codec in the registry (entry point group
``scanner.codecs``, the built-ins included), whose class carries its ``Config``."""

from __future__ import annotations

from typing import Any

from .calibration.model import StrictModel
from .errors import ConfigError
from .plugins import codec_class, codec_kinds

DEFAULT_CODEC = "graycode"


class CodecConfig(StrictModel):
    """Base of a codec's parameters: the one source of their names, types and defaults
    (the codec class reads them from here; session.json stores them)."""

    kind: str

    def check_triangulation(self, method: str) -> None:
        """Raise ValueError when ``method`` cannot triangulate what this codec decodes."""

    def needs_color(self) -> bool:
        """True for a codec that decodes colour frames only (the rig's camera must deliver RGB)."""
        return False


def codec_config(data: Any) -> CodecConfig:
    """The config model of the codec ``data['kind']`` names, validated from ``data``."""
    if isinstance(data, CodecConfig):
        return data
    if not isinstance(data, dict):
        raise ValueError(f"expected a mapping with a codec kind (got {type(data).__name__})")
    kind = data.get("kind", DEFAULT_CODEC)
    if not isinstance(kind, str) or kind not in codec_kinds():
        raise ValueError(f"no codec kind {kind!r} (installed: {', '.join(codec_kinds())})")
    try:
        model = codec_class(kind).Config
    except ConfigError as exc:
        raise ValueError(str(exc).removeprefix("codec.kind: ")) from None
    # a ValidationError here is nested by pydantic under the field that asked, path and all
    return model.model_validate({**data, "kind": kind})


def default_codec_config() -> CodecConfig:
    return codec_config({"kind": DEFAULT_CODEC})
