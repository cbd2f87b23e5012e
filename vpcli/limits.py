"""Decoder budgets: how large a frame, a message, an MCAP chunk or a map may decode to.

Every reader compares the size an input *declares* (an image header, a codec context, an
MCAP chunk record) with these budgets before it allocates, so that a small file cannot
take gigabytes. The ``[limits]`` table of the config file sets them; ``docs/errors.md``
lists the defaults.
"""

from __future__ import annotations

from dataclasses import dataclass

from vpcli.errors import DecodeError
from vpcli.schema import check, param

MIB = 1 << 20

MAX_PIXELS_BUDGET = 1_000_000_000
"""The largest pixel budget a config may set (a gigapixel)."""


@dataclass(frozen=True)
class LimitsParams:
    """Budgets checked before decoding: pixels per frame and map, bytes per message and chunk."""

    max_frame_pixels: int = param(
        64_000_000,
        "Pixels of one decoded frame: image files, image messages, video frames, truth masks.",
        low=256,
        high=MAX_PIXELS_BUDGET,
    )
    max_message_bytes: int = param(
        256 * MIB,
        "Bytes one image decodes to at its full depth.",
        doc="Width x height x channels x bytes per sample (256 MiB).",
        unit="bytes",
        low=4096,
        high=4096 * MIB,
    )
    max_chunk_bytes: int = param(
        256 * MIB,
        "Uncompressed bytes of one MCAP chunk (256 MiB).",
        unit="bytes",
        low=4096,
        high=4096 * MIB,
    )
    max_map_pixels: int = param(
        16_000_000,
        "Pixels of a `simulate` map (4000 x 4000).",
        low=256,
        high=MAX_PIXELS_BUDGET,
    )

    def validate(self) -> None:
        """Raise UsageError on a budget of the wrong type or out of range."""
        check(self, "limits")

    def check_frame(self, width: int, height: int, where: str) -> None:
        """Raise DecodeError for an empty frame or one over ``max_frame_pixels``."""
        if width <= 0 or height <= 0:
            raise DecodeError(f"{where}: frame size {width}x{height} is not plausible")
        if width * height > self.max_frame_pixels:
            raise DecodeError(
                f"{where}: a {width}x{height} frame ({_mega(width * height)} pixels) is over "
                f"the budget limits.max_frame_pixels = {self.max_frame_pixels}"
            )

    def check_bytes(self, size: int, where: str, what: str = "image") -> None:
        """Raise DecodeError when an image or message would decode to over its byte budget."""
        if size > self.max_message_bytes:
            raise DecodeError(
                f"{where}: the {what} would decode to {size / MIB:.0f} MiB, over the budget "
                f"limits.max_message_bytes = {self.max_message_bytes}"
            )

    def check_chunk(self, size: int, where: str) -> None:
        """Raise DecodeError for an MCAP chunk declaring over ``max_chunk_bytes``."""
        if size > self.max_chunk_bytes:
            raise DecodeError(
                f"{where}: a chunk declares {size / MIB:.0f} MiB uncompressed, over the "
                f"budget limits.max_chunk_bytes = {self.max_chunk_bytes}"
            )


DEFAULT_LIMITS = LimitsParams()


def _mega(pixels: int) -> str:
    """Format a pixel count as '144 M'."""
    if pixels >= 10_000_000:
        return f"{pixels / 1e6:.0f} M"
    return f"{pixels / 1e6:.2f} M" if pixels >= 1_000_000 else str(pixels)
