"""Pattern families behind one Codec interface, chosen by name in the scan plan."""

from __future__ import annotations

from .graycode import GrayCodeCodec, GrayCodeDecoder, gray_bits, gray_to_binary

__all__ = ["GrayCodeCodec", "GrayCodeDecoder", "gray_bits", "gray_to_binary", "make_codec"]


def make_codec(params: dict) -> GrayCodeCodec:
    """A codec from its stored parameters (``kind`` names the family)."""
    params = dict(params)
    kind = params.pop("kind", "graycode")
    if kind == "graycode":
        return GrayCodeCodec(**params)
    raise ValueError(f"unknown codec kind {kind!r}; known: graycode")
