"""Image sizes from headers, read before decoding so a small file cannot take gigabytes.

Pillow's ``Image.open`` is lazy: it parses the header of PNG, JPEG, WebP, TIFF, BMP and
the PNM family and decodes nothing. OpenCV, which decodes the pixels afterwards, picks
the format from the bytes, not the file name, so a file whose header Pillow cannot read
is refused rather than handed to OpenCV unchecked.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np
import numpy.typing as npt
from PIL import Image, UnidentifiedImageError

from vpcli.errors import DecodeError
from vpcli.limits import DEFAULT_LIMITS, LimitsParams

Buffer = bytes | bytearray | memoryview | npt.NDArray[np.uint8]

_SAMPLE_BYTES = {"I;16": 2, "I;16B": 2, "I;16L": 2, "I;16N": 2, "I": 4, "F": 4}


class UnreadableHeader(DecodeError):
    """The bytes hold no image header Pillow can read."""


@dataclass(frozen=True)
class ImageHeader:
    """What an image header declares: size, format, and bytes per decoded pixel."""

    width: int
    height: int
    format: str
    pixel_bytes: int

    @property
    def decoded_bytes(self) -> int:
        """Bytes of the full-depth decoded image (what a decoder allocates at least)."""
        return self.width * self.height * self.pixel_bytes


def webp_header(head: bytes) -> ImageHeader | None:
    """Return the canvas size of a WebP from its first 30 bytes; None when not a WebP.

    Read here rather than by Pillow, whose WebP reader allocates the canvas when it opens.
    """
    if len(head) < 30 or head[:4] != b"RIFF" or head[8:12] != b"WEBP":
        return None
    kind = head[12:16]
    if kind == b"VP8X":
        width = 1 + int.from_bytes(head[24:27], "little")
        height = 1 + int.from_bytes(head[27:30], "little")
    elif kind == b"VP8L" and head[20] == 0x2F:
        bits = int.from_bytes(head[21:25], "little")
        width, height = 1 + (bits & 0x3FFF), 1 + ((bits >> 14) & 0x3FFF)
    elif kind == b"VP8 " and head[23:26] == b"\x9d\x01\x2a":
        width = int.from_bytes(head[26:28], "little") & 0x3FFF
        height = int.from_bytes(head[28:30], "little") & 0x3FFF
    else:
        return None
    return ImageHeader(width, height, "WEBP", 4)


def read_header(source: Path | Buffer, where: str) -> ImageHeader:
    """Return the header of an image file or buffer; raise DecodeError when it has none."""
    try:
        if isinstance(source, Path):
            stream: IO[bytes] = source.open("rb")
        else:
            stream = io.BytesIO(source.data if isinstance(source, np.ndarray) else source)
        head = stream.read(30)
        stream.seek(0)
    except OSError as exc:
        raise UnreadableHeader(f"{where}: cannot read it: {exc.strerror or exc}") from exc
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        stream.close()
        webp = webp_header(head)
        if webp is None:
            raise UnreadableHeader(f"{where}: cannot read the image header (a damaged WebP)")
        return webp
    # Pillow's own bomb check would hide the declared size; vpcli's budgets replace it.
    saved, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None
    try:
        with stream, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Image.open(stream) as image:
                width, height = image.size
                mode = image.mode
                fmt = image.format or "image"
                args = image.tile[0].args if image.tile else None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError) as exc:
        reason = "not an image file" if isinstance(exc, UnidentifiedImageError) else str(exc)
        raise UnreadableHeader(f"{where}: cannot read the image header ({reason})") from exc
    finally:
        Image.MAX_IMAGE_PIXELS = saved
    bands = 3 if mode in ("P", "PA") else Image.getmodebands(mode)  # palettes decode to colour
    # Pillow shows 16-bit colour as 8-bit modes; the raw mode of the tile keeps the depth.
    raw = str(args[0] if isinstance(args, tuple) and args else args or "")
    sample = max(_SAMPLE_BYTES.get(mode, 1), 2 if "16" in raw else 4 if "32" in raw else 1)
    return ImageHeader(int(width), int(height), fmt, bands * sample)


def check_image(
    source: Path | Buffer, where: str, limits: LimitsParams = DEFAULT_LIMITS, *, map_: bool = False
) -> ImageHeader:
    """Read an image's header and refuse it when it is over the pixel or byte budget."""
    header = read_header(source, where)
    if map_:
        check_map_size(header.width, header.height, where, limits)
    else:
        limits.check_frame(header.width, header.height, where)
    limits.check_bytes(header.decoded_bytes, where)
    return header


def check_map_size(width: int, height: int, where: str, limits: LimitsParams) -> None:
    """Raise DecodeError for a map over ``max_map_pixels``."""
    if width * height > limits.max_map_pixels:
        raise DecodeError(
            f"{where}: a {width}x{height} map ({width * height / 1e6:.0f} M pixels) is over "
            f"the budget limits.max_map_pixels = {limits.max_map_pixels}"
        )
