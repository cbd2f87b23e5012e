"""Fuzzing the readers: mutated MCAP and video files and random bytes raise only vpcli errors."""

from __future__ import annotations

import functools
import signal
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import drive_frames, write_video
from tests.mcap_fixtures import compressed_payload, raw_payload, scene, write_ros2
from vpcli.errors import VpcliError
from vpcli.sources import SourceOptions, open_source

SECONDS_PER_EXAMPLE = 20
FUZZ = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=True,
)


class Hang(Exception):
    """A reader took longer than SECONDS_PER_EXAMPLE."""


@contextmanager
def time_limit(seconds: int) -> Iterator[None]:
    """Raise Hang when the block runs longer than ``seconds``."""

    def handler(_signum: int, _frame: object) -> None:
        raise Hang(f"reader still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, handler)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def read_all(path: Path, **options: object) -> int:
    """Open a path as vpcli does and decode every frame; return the count."""
    count = 0
    with time_limit(SECONDS_PER_EXAMPLE):
        try:
            source = open_source([path], SourceOptions(**options))  # type: ignore[arg-type]
            with source:
                for frame in source:
                    assert frame.image.ndim == 2
                    count += 1
        except VpcliError:
            pass
    return count


@functools.cache
def seed_files() -> dict[str, bytes]:
    """Valid files to mutate (not a test argument: hypothesis would print them)."""
    root = Path(tempfile.mkdtemp(prefix="vpcli-fuzz-"))
    raw = write_ros2(
        root / "raw.mcap", [raw_payload(scene(i), "rgb8") for i in range(4)], chunk_size=2048
    )
    jpeg = write_ros2(
        root / "jpeg.mcap", [compressed_payload(scene(i)) for i in range(4)], chunk_size=2048
    )
    video = write_video(root / "v.mp4", drive_frames(6, width=96, height=64))
    return {
        "raw.mcap": raw.read_bytes(),
        "jpeg.mcap": jpeg.read_bytes(),
        "v.mp4": video.read_bytes(),
    }


mutations = st.lists(
    st.tuples(st.floats(0.0, 1.0), st.binary(min_size=1, max_size=64)), min_size=1, max_size=6
)


def mutate(data: bytes, edits: list[tuple[float, bytes]], cut: float | None) -> bytes:
    """Overwrite bytes at relative positions, then optionally cut the file."""
    buf = bytearray(data)
    for where, chunk in edits:
        pos = int(where * (len(buf) - 1))
        buf[pos : pos + len(chunk)] = chunk
    if cut is not None:
        buf = buf[: int(len(buf) * cut)]
    return bytes(buf)


@pytest.mark.parametrize("seed_name", ["raw.mcap", "jpeg.mcap", "v.mp4"])
@FUZZ
@given(edits=mutations, cut=st.none() | st.floats(0.0, 1.0))
def test_mutated_files_raise_only_vpcli_errors(
    seed_name: str,
    edits: list[tuple[float, bytes]],
    cut: float | None,
    tmp_path: Path,
) -> None:
    path = tmp_path / f"fuzz-{seed_name}"
    path.write_bytes(mutate(seed_files()[seed_name], edits, cut))
    read_all(path)


@pytest.mark.parametrize("suffix", [".mcap", ".mp4", ".png"])
@FUZZ
@given(data=st.binary(max_size=4096))
def test_random_bytes_raise_only_vpcli_errors(suffix: str, data: bytes, tmp_path: Path) -> None:
    path = tmp_path / f"random{suffix}"
    path.write_bytes(data)
    read_all(path)


@FUZZ
@given(data=st.binary(min_size=8, max_size=512))
def test_mcap_magic_followed_by_random_bytes(data: bytes, tmp_path: Path) -> None:
    path = tmp_path / "magic.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + data)
    read_all(path)
