"""What every codec is: a pattern family that generates its patterns for a projector and
decodes what the camera saw into projector coordinates (SLStudio's one interface).

A codec class carries its parameters' pydantic model as ``Config`` (the one source of
their names, types and defaults) and registers under the model's ``kind`` in the entry
point group ``scanner.codecs``; the scan plan's ``codec.kind`` picks it."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import replace
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np

from ..codec_config import CodecConfig, codec_config
from ..plugins import codec_class
from ..types import CaptureStack, CorrespondenceMap, DecodedCloud, PatternSequence

if TYPE_CHECKING:
    from ..triangulation import Triangulator
    from .motion import StillnessReport


class Decoder(Protocol):
    """Turns the frames of one view into a correspondence map, frame by frame."""

    def feed(self, index: int, image: np.ndarray) -> None:
        """Consume the frame captured under pattern ``index`` (any order)."""
        ...

    def result(self) -> CorrespondenceMap:
        """The map, once every frame was fed."""
        ...


class Codec(ABC):
    """Base of every codec. ``Codec(config)`` or ``Codec(**params)``; equal codecs have
    equal parameters."""

    Config: ClassVar[type[CodecConfig]]

    def __init__(self, config: CodecConfig | None = None, **params: Any) -> None:
        data = config.model_dump() if config is not None else {}
        kind = self.Config.model_fields["kind"].default
        self.config = self.Config.model_validate({**data, **params, "kind": kind})

    @property
    def name(self) -> str:
        return self.config.kind

    def params(self) -> dict:
        """Parameters that reproduce this codec (stored in session.json), ``kind`` included."""
        return self.config.model_dump(mode="json")

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other.config == self.config

    def __hash__(self) -> int:
        return hash((type(self), self.config))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config!r})"

    @abstractmethod
    def pattern_names(self, projector_size_wh: tuple[int, int]) -> tuple[str, ...]:
        """The names of the patterns ``generate`` makes, in order (session.json keeps them)."""

    @abstractmethod
    def generate(self, projector_size_wh: tuple[int, int]) -> PatternSequence:
        """Every pattern for a projector of this size, as one array."""

    def blank_sequence(self, projector_size_wh: tuple[int, int]) -> tuple[tuple[str, ...], np.ndarray]:
        """This codec's pattern names and a zeroed (N, H, W) uint8 stack for them with
        pattern 0 fully lit: the white-then-black start the built-in codecs share."""
        w, h = projector_size_wh
        names = self.pattern_names(projector_size_wh)
        images = np.zeros((len(names), h, w), np.uint8)
        images[0] = 255
        return names, images

    @abstractmethod
    def decoder(self, projector_size_wh: tuple[int, int], camera_shape: tuple[int, int]) -> Decoder:
        """A frame-by-frame decoder for one view."""

    def decode(self, stack: CaptureStack, projector_size_wh: tuple[int, int]) -> CorrespondenceMap:
        """Decode a whole stack (codecs may override with a faster batch pass). The map
        carries ``projector_size_wh`` (set here where the decoder left it unset)."""
        self.check_stack(stack, projector_size_wh)
        dec = self.decoder(projector_size_wh, stack.shape)
        for i in range(len(stack.pattern_names)):
            dec.feed(i, stack.frames[i])
        return with_projector_size(dec.result(), projector_size_wh)

    def decode_points(self, stack: CaptureStack, projector_size_wh: tuple[int, int],
                      triangulator: "Triangulator") -> DecodedCloud | None:
        """Decode a whole stack and triangulate it with ``triangulator`` in one pass, where
        this codec with these parameters and that method has such a pass; None where it has
        not (the caller then runs ``decode`` and triangulates the map). The cloud must be
        the one those two give: the same points, colours, pixels, gaps and confidences."""
        return None

    def stillness(self, stack: CaptureStack, projector_size_wh: tuple[int, int]
                  ) -> "StillnessReport | None":
        """Whether ``stack`` can be from a still scene (scanner.codecs.motion), for a
        codec whose frames allow the test; None where they do not (one frame) or the
        check is off. ``ScanPipeline.decode_view`` refuses a view that moved."""
        return None

    def check_stack(self, stack: CaptureStack, projector_size_wh: tuple[int, int]) -> None:
        if tuple(stack.pattern_names) != self.pattern_names(projector_size_wh):
            raise ValueError(f"capture stack does not hold the {self.name} codec's patterns in order")

    def reference_index(self, which: str, projector_size_wh: tuple[int, int]) -> int | None:
        """Index of the fully lit (``"white"``) or unlit (``"black"``) pattern, where the
        codec projects one (calibration steps use it instead of assuming frame 0)."""
        names = self.pattern_names(projector_size_wh)
        return names.index(which) if which in names else None


def with_projector_size(corr: CorrespondenceMap, projector_size_wh: tuple[int, int]) -> CorrespondenceMap:
    """``corr`` with the projector size it was decoded for (unchanged when it has one)."""
    if corr.projector_size_wh is not None:
        return corr
    return replace(corr, projector_size_wh=(int(projector_size_wh[0]), int(projector_size_wh[1])))


def make_codec(params: dict | CodecConfig) -> Codec:
    """A codec from its stored parameters (``kind`` names the family; default graycode).
    Raises ValueError (pydantic's ValidationError is one) for parameters it does not take."""
    config = codec_config(params)
    return codec_class(config.kind)(config)
