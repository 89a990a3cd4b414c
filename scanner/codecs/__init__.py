"""Pattern families behind one Codec interface, chosen by ``kind`` in the scan plan
(entry point group ``scanner.codecs``; see scanner.plugins)."""

from __future__ import annotations

from .base import Codec, Decoder, make_codec
from .graycode import GrayCodeCodec, GrayCodeConfig, GrayCodeDecoder, gray_bits, gray_to_binary

__all__ = ["Codec", "Decoder", "GrayCodeCodec", "GrayCodeConfig", "GrayCodeDecoder", "gray_bits",
           "gray_to_binary", "make_codec"]
