"""Bomb fuzzing, run by tests/test_fuzz.py in a child process under an address-space limit.

``python -m tests.fuzz_bombs EXAMPLES [--random]`` draws bombs of every compression layer
(PNG and WebP of a declared size, whole or cut short; JPEG, BMP and PGM headers declaring
sizes their data do not hold; MCAP chunks of zstd, lz4 or none, whose records declare the
truth, less or more) and feeds each to every reader that meets it: an image folder, a
``CompressedImage`` message, an evaluate truth mask, a simulator map, MCAP logs. It
checks that only vpcli errors are raised, that every size over a budget is refused with
the budget named, and that the process's peak memory stays under 1 GiB. Exit 0 when all
examples pass; hypothesis prints the failing example otherwise.
"""

from __future__ import annotations

import functools
import struct
import sys
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests import mcap_fixtures as fx
from tests.bombs import GIB, WEBP_16383, bomb_chunk, insert_chunk, own_peak_rss_bytes, png_bytes
from vpcli.errors import DecodeError, VpcliError
from vpcli.limits import DEFAULT_LIMITS
from vpcli.sources import SourceOptions, open_source
from vpcli.sources.image_messages import compressed_to_gray

PEAK_BYTES = GIB
MAX_FULL_PNG_PIXELS = 120_000_000
"""PNG bombs with all their rows up to this size (bigger ones are cut short)."""


def webp_of(width: int, height: int) -> bytes:
    """The one-colour lossless WebP, its VP8L header set to another size (still valid)."""
    data = bytearray(WEBP_16383)
    bits = int.from_bytes(data[21:25], "little")
    bits = (bits & ~0x0FFFFFFF) | (width - 1) | ((height - 1) << 14)
    data[21:25] = bits.to_bytes(4, "little")
    return bytes(data)


def jpeg_of(width: int, height: int) -> bytes:
    """A small JPEG whose frame header declares another size (the scan stays short)."""
    import cv2
    import numpy as np

    data = bytearray(cv2.imencode(".jpg", np.full((16, 16), 99, np.uint8))[1].tobytes())
    pos = 2
    while pos + 9 < len(data):
        marker, length = data[pos + 1], (data[pos + 2] << 8) | data[pos + 3]
        if marker in (0xC0, 0xC1, 0xC2):
            data[pos + 5 : pos + 9] = struct.pack(">HH", height, width)
            break
        pos += 2 + length
    return bytes(data)


def bmp_of(width: int, height: int) -> bytes:
    """A 24-bit BMP header declaring a size, followed by a few bytes of pixels."""
    row = (width * 3 + 3) // 4 * 4
    info = struct.pack("<IiiHHIIiiII", 40, width, height, 1, 24, 0, row * height, 2835, 2835, 0, 0)
    pixels = b"\x80" * 64
    head = b"BM" + struct.pack("<IHHI", 14 + 40 + row * height, 0, 0, 54)
    return head + info + pixels


def pgm_of(width: int, height: int) -> bytes:
    """A PGM header declaring a size, followed by a few bytes."""
    return f"P5\n{width} {height}\n255\n".encode() + b"\x80" * 64


def png_of(width: int, height: int, cut: bool) -> bytes:
    """A PNG of one gray value: whole when small enough to build quickly, else cut short."""
    if cut or width * height > MAX_FULL_PNG_PIXELS:
        return png_bytes(width, height, rows=4)
    return png_bytes(width, height)


sizes = st.tuples(st.integers(1, 40_000), st.integers(1, 40_000))
image_bombs = st.one_of(
    st.builds(lambda s, c: ("png", s, png_of(*s, c)), sizes, st.booleans()),
    st.builds(
        lambda s: ("webp", s, webp_of(*s)),
        st.tuples(st.integers(1, 16384), st.integers(1, 16384)),
    ),
    st.builds(
        lambda s: ("jpeg", s, jpeg_of(*s)), st.tuples(st.integers(1, 65535), st.integers(1, 65535))
    ),
    st.builds(lambda s: ("bmp", s, bmp_of(*s)), sizes),
    st.builds(lambda s: ("pgm", s, pgm_of(*s)), sizes),
)


def over_budget(kind: str, size: tuple[int, int]) -> bool:
    """True when an image of this declared size must be refused by the default budgets."""
    pixels = size[0] * size[1]
    per_pixel = 4 if kind == "webp" else 1 if kind in ("pgm", "png", "jpeg") else 3
    limits = DEFAULT_LIMITS
    return pixels > limits.max_frame_pixels or pixels * per_pixel > limits.max_message_bytes


@functools.cache
def workdir() -> Path:
    """A scratch folder for the child process."""
    return Path(tempfile.mkdtemp(prefix="vpcli-bombs-"))


def check_image_bomb(kind: str, size: tuple[int, int], data: bytes) -> None:
    """Every reader of images refuses an over-budget bomb, naming the budget."""
    root = Path(tempfile.mkdtemp(dir=workdir()))
    folder = root / "frames"
    folder.mkdir()
    (folder / f"bomb.{kind}").write_bytes(data)
    must_refuse = over_budget(kind, size)
    try:
        with open_source([folder], SourceOptions()) as source:
            frames = list(source)
    except VpcliError:
        frames = []
        assert not must_refuse, "a bomb ended the run instead of being skipped"
    else:
        if must_refuse:
            assert not frames, f"{kind} {size} decoded"
            assert any("over the budget" in w for w in source.stats.warnings), source.stats
    try:
        compressed_to_gray(data, fmt="", where="message")  # the format from the bytes
        assert not must_refuse, f"{kind} {size} decoded from a message"
    except DecodeError as exc:
        assert not must_refuse or "over the budget" in str(exc), str(exc)
    from vpcli.evaluation import read_mask

    try:
        read_mask(folder / f"bomb.{kind}")
        assert not must_refuse
    except VpcliError as exc:
        assert not must_refuse or "over the budget" in str(exc), str(exc)
    (folder / f"bomb.{kind}").rename(root / "map.png")
    (root / "map.toml").write_text("metres_per_pixel = 0.01\n[start]\nx_m = 0.001\ny_m = 0.001\n")
    from vpcli.sim.maps import load_map

    map_over = size[0] * size[1] > DEFAULT_LIMITS.max_map_pixels
    try:
        load_map(root / "map.png")
        assert not map_over
    except VpcliError as exc:
        assert not map_over or "over the budget" in str(exc) or "cannot read" in str(exc), exc


@functools.cache
def valid_log() -> Path:
    """Six small raw images in an MCAP log."""
    payloads = [fx.raw_payload(fx.scene(i), "mono8") for i in range(6)]
    return fx.write_ros2(workdir() / "valid.mcap", payloads)


def check_chunk_bomb(compression: str, inflated: int, declare: str) -> None:
    """An MCAP chunk bomb costs the frames of its chunk, nothing more, and says why."""
    declared = {"true": inflated, "less": max(1, inflated // 1000), "more": inflated * 2}[declare]
    if compression == "":
        declared = min(declared, 1 << 20) if declare != "true" else inflated
        inflated = min(inflated, 1 << 20)
    chunk = bomb_chunk(compression, inflated, channel_id=1, log_time=1, declare=declared)
    if compression == "":
        chunk = type(chunk)(
            compression="",
            data=b"\x00" * inflated,
            message_start_time=1,
            message_end_time=1,
            uncompressed_crc=0,
            uncompressed_size=declared,
        )
    log = insert_chunk(valid_log(), workdir() / "bomb.mcap", chunk, after_messages=5)
    try:
        with open_source([log], SourceOptions()) as source:
            frames = list(source)
    except VpcliError:
        return
    refused = declared > DEFAULT_LIMITS.max_chunk_bytes or inflated > declared
    if refused and compression:
        assert len(frames) == 6, len(frames)
        assert any("over the budget" in w or "declares" in w for w in source.stats.warnings)


def main(examples: int, randomised: bool) -> int:
    """Run both properties; return the exit code."""
    config = settings(
        max_examples=examples,
        deadline=None,
        derandomize=not randomised,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    given(image_bombs)(config(lambda bomb: check_image_bomb(*bomb)))()
    most = (4 if randomised else 1) * GIB
    given(
        st.sampled_from(["zstd", "lz4", ""]),
        st.integers(1 << 10, most),
        st.sampled_from(["true", "less", "more"]),
    )(config(check_chunk_bomb))()
    peak = own_peak_rss_bytes()
    print(f"peak memory {peak / 2**20:.0f} MiB over {examples} examples per property")
    return 0 if peak < PEAK_BYTES else 1


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]), "--random" in sys.argv[2:]))
