"""Decompression bombs for the budget tests: small files that declare or inflate to gigabytes.

Every bomb is built by streaming (rows or blocks fed to the compressor), so making one
never needs the memory its decoding would take.
"""

from __future__ import annotations

import os
import resource
import struct
import subprocess
import sys
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Schema
from mcap.stream_reader import StreamReader

GIB = 1 << 30

WEBP_16383 = bytes.fromhex(
    "524946461e000000574542505650384c110000002ffebfff0f07d0fffef7bfff8188e87f0000"
)
"""A 38-byte lossless WebP of 16383 x 16383 white pixels (made once with Pillow)."""


def png_bytes(
    width: int, height: int, value: int = 255, *, rows: int | None = None, rows_per_call: int = 256
) -> bytes:
    """Return a gray 8-bit PNG of one value, compressed row block by row block.

    ``rows`` cuts the image data short after that many rows (the header keeps ``height``).
    """
    comp = zlib.compressobj(1)
    row = b"\x00" + bytes([value]) * width
    parts = []
    written = height if rows is None else min(rows, height)
    for top in range(0, written, rows_per_call):
        parts.append(comp.compress(row * min(rows_per_call, written - top)))
    parts.append(comp.flush())
    idat = b"".join(parts)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


MESSAGE_HEAD_BYTES = 31
"""Opcode, record length, channel id, sequence, log time and publish time of a message."""


def message_head(channel_id: int, data_bytes: int, log_time: int) -> bytes:
    """The record header of one MCAP message whose data (not included) has this length."""
    length = MESSAGE_HEAD_BYTES - 9 + data_bytes
    return struct.pack("<BQHIQQ", 0x05, length, channel_id, 0, log_time, log_time)


def bomb_chunk(
    compression: str, inflated: int, *, channel_id: int, log_time: int, declare: int | None = None
) -> Chunk:
    """Return a chunk holding one message of zeros that inflates to ``inflated`` bytes.

    ``declare`` sets the uncompressed size the record claims (default: the true size).
    """
    head = message_head(channel_id, max(0, inflated - MESSAGE_HEAD_BYTES), log_time)
    block = b"\x00" * (16 << 20)
    left = inflated - len(head)
    if compression == "zstd":
        import zstandard

        comp = zstandard.ZstdCompressor(level=1).compressobj(size=inflated)
        parts = [comp.compress(head)]
        while left > 0:
            parts.append(comp.compress(block[: min(len(block), left)]))
            left -= len(block)
        parts.append(comp.flush())
    else:
        import lz4.frame

        lz = lz4.frame.LZ4FrameCompressor(content_checksum=False)
        parts = [lz.begin(inflated), lz.compress(head)]
        while left > 0:
            parts.append(lz.compress(block[: min(len(block), left)]))
            left -= len(block)
        parts.append(lz.flush())
    return Chunk(
        compression=compression,
        data=b"".join(parts),
        message_start_time=log_time,
        message_end_time=log_time,
        uncompressed_crc=0,
        uncompressed_size=inflated if declare is None else declare,
    )


def insert_chunk(valid: Path, out: Path, chunk: Chunk, after_messages: int) -> Path:
    """Rewrite a valid MCAP unindexed, with ``chunk`` after the first messages."""
    records = [
        r
        for r in StreamReader(valid.open("rb")).records
        if isinstance(r, Header | Schema | Channel | Message)
    ]
    builder = RecordBuilder()
    seen = 0
    for record in records:
        record.write(builder)
        if isinstance(record, Message):
            seen += 1
            if seen == after_messages:
                chunk.write(builder)
    DataEnd(data_section_crc=0).write(builder)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
    magic = b"\x89MCAP0\r\n"
    out.write_bytes(magic + builder.end() + magic)
    return out


@dataclass(frozen=True)
class Limited:
    """The outcome of a command run under an address-space limit."""

    returncode: int
    stdout: str
    stderr: str
    max_rss_bytes: int


def own_peak_rss_bytes() -> int:
    """Return this process's peak resident memory since it started its program.

    ``ru_maxrss`` is no use here: Linux counts in it the memory of the parent the process
    was forked from (exec keeps the old address space's peak), so a child of a big pytest
    worker would report the worker's size. ``VmHWM`` is the peak of the new address space.
    """
    try:
        with Path("/proc/self/status").open() as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


_PEAK_LAUNCHER = """
import atexit, runpy, sys
report = sys.argv.pop(1)
def peak():
    with open("/proc/self/status") as status:
        kib = next(int(line.split()[1]) for line in status if line.startswith("VmHWM:"))
    with open(report, "w") as out:
        out.write(str(kib * 1024))
atexit.register(peak)
sys.argv[0] = "vpcli"
runpy.run_module("vpcli", run_name="__main__", alter_sys=True)
"""
"""Runs ``python -m vpcli ARGS`` and writes its own peak memory to a file at exit."""


def run_limited(args: Sequence[str], cwd: Path, *, address_space: int = 3 * GIB) -> Limited:
    """Run ``python -m vpcli ARGS`` with RLIMIT_AS set; return its output and peak RSS.

    The peak is the command's own ``VmHWM`` (see :func:`own_peak_rss_bytes`), written at its
    exit; when it cannot write it (killed, no /proc), the kernel's ``ru_maxrss``, which may
    include the parent's.
    """

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (address_space, address_space))

    out, err, peak = cwd / "limited.out", cwd / "limited.err", cwd / "limited.peak"
    peak.unlink(missing_ok=True)
    env = {**os.environ, "VPCLI_DEBUG": "0", "COLUMNS": "200"}
    with out.open("wb") as fo, err.open("wb") as fe:
        proc = subprocess.Popen(
            [sys.executable, "-c", _PEAK_LAUNCHER, str(peak), *args],
            cwd=cwd,
            stdout=fo,
            stderr=fe,
            stdin=subprocess.DEVNULL,
            env=env,
            preexec_fn=limit,
        )
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
    reported = peak.read_text() if peak.is_file() else ""
    return Limited(
        proc.returncode,
        out.read_text(encoding="utf-8", errors="replace"),
        err.read_text(encoding="utf-8", errors="replace"),
        int(reported) if reported else usage.ru_maxrss * 1024,
    )
