"""Image messages to gray frames: pure functions from decoded message fields to uint8 arrays.

Raw images follow the ROS ``sensor_msgs/image_encodings`` names (which Foxglove's
``RawImage`` shares); compressed images are JPEG, PNG or WebP. Every function checks the
declared size against the data and against the budgets of
:class:`~vpcli.limits.LimitsParams` before it allocates (compressed images by their
header, read with Pillow), and raises :class:`~vpcli.errors.DecodeError` on a bad message.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.errors import DecodeError
from vpcli.headers import UnreadableHeader, check_image
from vpcli.limits import DEFAULT_LIMITS, LimitsParams

ImageU8 = npt.NDArray[np.uint8]
Buffer = bytes | bytearray | memoryview


@dataclass(frozen=True)
class RawEncoding:
    """How to read one raw encoding: bytes per pixel, bits per sample, the gray conversion."""

    bytes_per_pixel: int
    bits: int
    cv_code: int | None
    channels: int


_BAYER = {
    # ROS names the pattern by its first row pair; OpenCV by the second (checked by test).
    "rggb": cv2.COLOR_BayerBG2GRAY,
    "bggr": cv2.COLOR_BayerRG2GRAY,
    "gbrg": cv2.COLOR_BayerGR2GRAY,
    "grbg": cv2.COLOR_BayerGB2GRAY,
}

RAW_ENCODINGS: dict[str, RawEncoding] = {
    "mono8": RawEncoding(1, 8, None, 1),
    "8uc1": RawEncoding(1, 8, None, 1),
    "mono16": RawEncoding(2, 16, None, 1),
    "16uc1": RawEncoding(2, 16, None, 1),
    "rgb8": RawEncoding(3, 8, cv2.COLOR_RGB2GRAY, 3),
    "bgr8": RawEncoding(3, 8, cv2.COLOR_BGR2GRAY, 3),
    "8uc3": RawEncoding(3, 8, cv2.COLOR_BGR2GRAY, 3),
    "rgba8": RawEncoding(4, 8, cv2.COLOR_RGBA2GRAY, 4),
    "bgra8": RawEncoding(4, 8, cv2.COLOR_BGRA2GRAY, 4),
    "8uc4": RawEncoding(4, 8, cv2.COLOR_BGRA2GRAY, 4),
    "rgb16": RawEncoding(6, 16, cv2.COLOR_RGB2GRAY, 3),
    "bgr16": RawEncoding(6, 16, cv2.COLOR_BGR2GRAY, 3),
    "yuv422": RawEncoding(2, 8, cv2.COLOR_YUV2GRAY_UYVY, 2),
    "uyvy": RawEncoding(2, 8, cv2.COLOR_YUV2GRAY_UYVY, 2),
    "yuyv": RawEncoding(2, 8, cv2.COLOR_YUV2GRAY_YUY2, 2),
    "yuv422_yuy2": RawEncoding(2, 8, cv2.COLOR_YUV2GRAY_YUY2, 2),
    **{f"bayer_{p}8": RawEncoding(1, 8, code, 1) for p, code in _BAYER.items()},
    **{f"bayer_{p}16": RawEncoding(2, 16, code, 1) for p, code in _BAYER.items()},
}
"""Raw encodings vpcli reads, by lower-case name."""

COMPRESSED_FORMATS = ("jpeg", "jpg", "png", "webp")


ROBUST_FRACTION = 0.001
"""Scale16 lets at most this fraction of a frame's pixels (hot pixels) saturate at 255."""


@dataclass
class Scale16:
    """The right shift that maps 16-bit samples to 8 bits, one for a whole stream.

    With a declared bit depth (``bits``: a PGM's maxval, a PNG's ``sBIT`` chunk) the shift
    is ``bits - 8``. Without one (ROS ``mono16`` declares none) it follows a robust running
    range: the smallest shift that maps all but :data:`ROBUST_FRACTION` of the pixels of
    every frame so far into 8 bits. It only grows, so one hot pixel cannot crush a 10-bit
    stream to 4 gray levels and a black first frame cannot saturate the frames after it;
    ``changes`` counts how often it grew after the first frame (each change costs one
    frame pair its brightness constancy).
    """

    shift: int | None = None
    changes: int = 0

    def apply(self, image: npt.NDArray[np.uint16], bits: int | None = None) -> ImageU8:
        """Return the image shifted to 8 bits, updating the stream's shift."""
        needed = max(0, bits - 8) if bits is not None else robust_shift(image)
        if self.shift is None:
            self.shift = needed
        elif needed > self.shift:
            self.shift = needed
            self.changes += 1
        return np.asarray(np.minimum(image >> self.shift, 255), dtype=np.uint8)


def robust_shift(image: npt.NDArray[np.uint16]) -> int:
    """Return the smallest shift that maps all but a few pixels of ``image`` into 8 bits."""
    allowed = int(image.size * ROBUST_FRACTION)
    for shift in range(9):
        if np.count_nonzero(image > (256 << shift) - 1) <= allowed:
            return shift
    return 8


def raw_to_gray(
    data: Buffer,
    *,
    width: int,
    height: int,
    step: int,
    encoding: str,
    big_endian: bool = False,
    scale16: Scale16 | None = None,
    where: str = "image",
    limits: LimitsParams = DEFAULT_LIMITS,
) -> ImageU8:
    """Return the gray (height, width) uint8 image of a raw image message.

    ``step`` is the row length in bytes (0 means packed rows). 16-bit encodings are
    scaled with ``scale16`` (a fresh :class:`Scale16` when None).
    """
    enc = RAW_ENCODINGS.get(encoding.strip().lower())
    if enc is None:
        known = ", ".join(sorted(RAW_ENCODINGS))
        raise DecodeError(f"{where}: raw encoding {encoding!r} is not supported (known: {known})")
    limits.check_frame(width, height, where)
    limits.check_bytes(width * height * enc.bytes_per_pixel, where)
    row = width * enc.bytes_per_pixel
    step = step or row
    if step < row:
        raise DecodeError(f"{where}: step {step} is shorter than a {encoding} row ({row} bytes)")
    if len(data) < step * (height - 1) + row:
        raise DecodeError(
            f"{where}: {len(data)} bytes of data, a {width}x{height} {encoding} image with "
            f"step {step} needs {step * height}"
        )
    if enc.channels == 2 and width % 2:
        raise DecodeError(f"{where}: {encoding} needs an even width, got {width}")
    rows = np.lib.stride_tricks.as_strided(
        np.frombuffer(data, np.uint8), shape=(height, row), strides=(step, 1), writeable=False
    )
    if enc.bits == 16:
        dtype = np.dtype(">u2" if big_endian else "<u2")
        wide = np.ascontiguousarray(rows).view(dtype).astype(np.uint16)
        if enc.channels > 1:
            wide = wide.reshape(height, width, enc.channels)
        if enc.cv_code is not None and enc.channels > 1:
            wide = np.asarray(cv2.cvtColor(wide, enc.cv_code), dtype=np.uint16)
        image = (scale16 or Scale16()).apply(wide)
        if enc.cv_code is not None and enc.channels == 1:
            image = np.asarray(cv2.cvtColor(image, enc.cv_code), dtype=np.uint8)
        return np.ascontiguousarray(image)
    if enc.channels == 1 and enc.cv_code is None:
        return np.ascontiguousarray(rows)
    pixels = np.ascontiguousarray(rows)
    if enc.channels > 1:
        pixels = pixels.reshape(height, width, enc.channels)
    assert enc.cv_code is not None
    return np.ascontiguousarray(cv2.cvtColor(pixels, enc.cv_code))


def compressed_format(fmt: str) -> str:
    """Return 'jpeg', 'png' or 'webp' for a message's format string, or raise DecodeError.

    ROS formats look like ``jpeg``, ``png`` or ``bgr8; jpeg compressed bgr8``;
    Foxglove's are ``jpeg``, ``png``, ``webp``, also written as MIME types (``image/jpeg``).
    An empty format means: look at the bytes.
    """
    text = fmt.strip().lower()
    if "compresseddepth" in text.replace(" ", ""):
        raise DecodeError(f"compressed depth images ({fmt!r}) are not camera images")
    words = text.replace(";", " ").split()
    for word in words:
        word = word.removeprefix("image/")  # MIME names (image/jpeg) as some writers use
        if word in COMPRESSED_FORMATS:
            return "jpeg" if word == "jpg" else word
    if not words:
        return ""
    raise DecodeError(f"compressed format {fmt!r} is not supported (jpeg, png, webp)")


def compressed_to_gray(
    data: Buffer,
    *,
    fmt: str = "",
    where: str = "image",
    limits: LimitsParams = DEFAULT_LIMITS,
    scale16: Scale16 | None = None,
) -> ImageU8:
    """Return the gray uint8 image of a JPEG, PNG or WebP message (header checked first).

    A 16-bit PNG is shifted to 8 bits with ``scale16`` (the stream's; a fresh one when
    None), by its declared ``sBIT`` depth or the robust running range.
    """
    compressed_format(fmt)
    if len(data) == 0:
        raise DecodeError(f"{where}: empty compressed image")
    try:
        check_image(data, where, limits)
    except UnreadableHeader as exc:
        reason = str(exc).removeprefix(f"{where}: ")
        raise DecodeError(f"{where}: cannot decode the compressed image: {reason}") from exc
    buf = np.frombuffer(data, np.uint8)
    try:
        decoded = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH)
    except cv2.error as exc:
        raise DecodeError(f"{where}: cannot decode the compressed image: {exc}") from exc
    if decoded is None or decoded.size == 0:
        raise DecodeError(f"{where}: cannot decode the compressed image ({fmt or 'no format'})")
    if decoded.dtype == np.uint16:
        wide = np.asarray(decoded, dtype=np.uint16)
        decoded = (scale16 or Scale16()).apply(wide, declared_bits(buf))
    elif decoded.dtype != np.uint8:
        raise DecodeError(f"{where}: {decoded.dtype} samples are not supported")
    image = np.asarray(decoded, dtype=np.uint8)
    limits.check_frame(image.shape[1], image.shape[0], where)
    return np.ascontiguousarray(image)


def declared_bits(data: np.ndarray) -> int | None:
    """Return the significant bits a 16-bit PNG (``sBIT``) or PGM/PPM (maxval) declares."""
    head = data[:512].tobytes()
    if head[:2] in (b"P2", b"P5", b"P3", b"P6"):
        tokens = re.sub(rb"#[^\n]*", b" ", head[2:]).split()
        if len(tokens) >= 3 and tokens[2].isdigit():
            maxval = int(tokens[2])
            return maxval.bit_length() if 255 < maxval < 65535 else None
        return None
    if head[:8] != b"\x89PNG\r\n\x1a\n":
        return None
    raw = data[: 1 << 16].tobytes()
    pos = 8
    while pos + 8 <= len(raw):
        length = int.from_bytes(raw[pos : pos + 4], "big")
        kind = raw[pos + 4 : pos + 8]
        if kind in (b"IDAT", b"IEND"):
            return None
        if kind == b"sBIT" and length >= 1:
            bits = max(raw[pos + 8 : pos + 8 + min(length, 3)])
            return bits if 8 < bits < 16 else None
        pos += 12 + length
    return None
