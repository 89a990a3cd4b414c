"""Camera images of any depth and channels: (H, W) grey or (H, W, 3) RGB, uint8 or uint16.

uint16 images use the whole 16-bit range (a 10- or 12-bit sensor's values shifted to the
top bits, as machine-vision SDKs deliver them and PNG stores them). Colour images are
RGB in memory (OpenCV's BGR only at file and driver boundaries). Grey 8-bit, the common
case, passes through every conversion here without a copy."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

FRAME_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16))
GREY, RGB = 1, 3


@dataclass(frozen=True)
class FrameFormat:
    """What a camera delivers: channels (1 grey, 3 RGB) and sample type."""

    channels: int = GREY
    dtype: str = "uint8"

    @classmethod
    def of(cls, image: np.ndarray) -> "FrameFormat":
        return cls(GREY if image.ndim == 2 else int(image.shape[2]), str(image.dtype))

    def shape(self, height: int, width: int) -> tuple[int, ...]:
        return (height, width) if self.channels == GREY else (height, width, self.channels)

    @property
    def full_scale(self) -> int:
        return int(np.iinfo(self.dtype).max)

    def as_dict(self) -> dict:
        return {"channels": self.channels, "dtype": self.dtype}


def check_image(image: np.ndarray, what: str = "frame") -> None:
    """ValueError unless ``image`` is (H, W) or (H, W, 3), uint8 or uint16."""
    ok_shape = image.ndim == 2 or (image.ndim == 3 and image.shape[2] == RGB)
    if not ok_shape or image.dtype not in FRAME_DTYPES:
        raise ValueError(f"{what}: expected an (H, W) or (H, W, 3) uint8 or uint16 image, got "
                         f"{image.shape} {image.dtype}")


def to_grey8(image: np.ndarray) -> np.ndarray:
    """Luminance in 8 bits, (H, W) uint8 (Rec. 601 weights for RGB): what decoders and
    board detection work on. A grey 8-bit image is returned as it is."""
    if image.ndim == 3:
        image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    if image.dtype == np.uint16:
        image = cv2.convertScaleAbs(image, alpha=255.0 / 65535.0)  # rounds, saturates
    return image


def to_8bit(image: np.ndarray) -> np.ndarray:
    """The same channels in 8 bits (point colours, previews)."""
    if image.dtype == np.uint16:
        return cv2.convertScaleAbs(image, alpha=255.0 / 65535.0)
    return image


def stack_to_grey8(frames: np.ndarray) -> np.ndarray:
    """(N, H, W[, 3]) uint8/uint16 frames as (N, H, W) uint8 luminance (no copy if already)."""
    if frames.ndim == 3 and frames.dtype == np.uint8:
        return frames
    out = np.empty(frames.shape[:3], np.uint8)
    for i in range(frames.shape[0]):  # whole images, one per pattern
        out[i] = to_grey8(frames[i])
    return out


def color_rows(image: np.ndarray) -> np.ndarray:
    """(H*W, 3) uint8 colour per pixel, for point colours; grey images as a view that
    repeats the grey level (no copy)."""
    image = to_8bit(image)
    if image.ndim == 2:
        flat = np.ascontiguousarray(image).reshape(-1)
        return np.broadcast_to(flat[:, None], (flat.shape[0], 3))
    return np.ascontiguousarray(image).reshape(-1, 3)


def encode_png(image: np.ndarray, png_compression: int = 1) -> bytes:
    """An image as PNG bytes at its own depth (RGB turned to the file's BGR order), so
    the caller writes the file itself and sees the system's error if that fails."""
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, data = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, png_compression])
    if not ok:
        raise ValueError(f"cannot encode a {image.shape} {image.dtype} image as PNG")
    return data.tobytes()


def read_image(path: str) -> np.ndarray | None:
    """An image file at its own depth, colour as RGB; None when unreadable."""
    image = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if image is not None and image.ndim == 3:
        if image.shape[2] == 4:
            image = image[:, :, :3]
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image
