"""The frame-source contract, checked alike over every kind of input vpcli reads.

Each case writes the same five 64x48 frames as one kind of input (an H.264 video, a PNG
folder, MCAP logs of each message family, a split log, a rosbag2 folder) and opens it with
``open_source``, as ``vpcli analyze`` does. Every source must then: give its name, know its
frame count before decoding, yield gray uint8 frames of the input's size with increasing
indices and strictly increasing timestamps, count nothing as skipped on a clean input, and
release every file it opened when its ``with`` block ends (also early or on an error).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests import mcap_fixtures as fx
from tests.conftest import write_video
from vpcli.sources import SourceOptions, SourceStats, open_source

FRAMES = 5
HEIGHT, WIDTH = 48, 64
RGB = [fx.scene(i, height=HEIGHT, width=WIDTH) for i in range(FRAMES)]
GRAY = [fx.gray_of(im) for im in RGB]


@dataclass(frozen=True)
class Case:
    """One kind of input: how to write it in a folder, and the name its source must report."""

    kind: str
    write: Callable[[Path], list[Path]]
    name: str
    exact_pixels: bool = True
    """False for lossy inputs (H.264, JPEG): the pixels are compared within a tolerance."""


def _video(folder: Path) -> list[Path]:
    return [write_video(folder / "clip.mp4", GRAY)]


def _images(folder: Path) -> list[Path]:
    frames = folder / "shots"
    frames.mkdir()
    for i, im in enumerate(GRAY):
        cv2.imwrite(str(frames / f"f{i}.png"), im)
    return [frames]


def _ros2_raw(folder: Path) -> list[Path]:
    return [fx.write_ros2(folder / "raw.mcap", [fx.raw_payload(im, "rgb8") for im in RGB])]


def _ros2_compressed(folder: Path) -> list[Path]:
    payloads = [fx.compressed_payload(im, "png") for im in RGB]
    return [fx.write_ros2(folder / "png.mcap", payloads, topic="/camera/image/compressed")]


def _foxglove_protobuf(folder: Path) -> list[Path]:
    payloads = [fx.raw_payload(im, "mono8") for im in RGB]
    return [fx.write_foxglove_protobuf(folder / "fox.mcap", payloads)]


def _foxglove_json(folder: Path) -> list[Path]:
    payloads = [fx.compressed_payload(im, "jpeg") for im in RGB]
    return [fx.write_foxglove_json(folder / "foxjson.mcap", payloads)]


def _split(folder: Path) -> list[Path]:
    return fx.split_ros2(folder, [fx.raw_payload(im, "mono8") for im in RGB], 2)


def _rosbag2(folder: Path) -> list[Path]:
    bag = folder / "bag"
    bag.mkdir()
    fx.split_ros2(bag, [fx.raw_payload(im, "bgr8") for im in RGB], 2, stem="bag")
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  storage_identifier: mcap\n")
    return [bag]


CASES = [
    Case("video", _video, "clip", exact_pixels=False),
    Case("images", _images, "shots"),
    Case("ros2-raw", _ros2_raw, "raw"),
    Case("ros2-compressed", _ros2_compressed, "png"),
    Case("foxglove-protobuf", _foxglove_protobuf, "fox"),
    Case("foxglove-json-jpeg", _foxglove_json, "foxjson", exact_pixels=False),
    Case("split-log", _split, "run_0"),
    Case("rosbag2-folder", _rosbag2, "bag"),
]


def open_files() -> set[str]:
    """The files this process holds open (Linux's /proc; the test skips elsewhere)."""
    fds = Path("/proc/self/fd")
    if not fds.is_dir():
        pytest.skip("no /proc/self/fd to count open files")
    held = set()
    for fd in fds.iterdir():
        try:
            held.add(str(fd.readlink()))
        except OSError:  # the descriptor listdir itself used, closed meanwhile
            continue
    return held


def opened_under(folder: Path) -> set[str]:
    """The open files of this process inside a folder."""
    return {f for f in open_files() if f.startswith(str(folder))}


@pytest.fixture(params=CASES, ids=[c.kind for c in CASES])
def case(request: pytest.FixtureRequest, tmp_path: Path) -> tuple[Case, list[Path]]:
    """One kind of input, written in its own folder."""
    spec: Case = request.param
    return spec, spec.write(tmp_path)


def test_source_reads_every_frame_in_order(case: tuple[Case, list[Path]]) -> None:
    spec, paths = case
    source = open_source(paths, SourceOptions())
    assert source.name == spec.name
    with source as opened:
        assert opened is source
        assert isinstance(source.stats, SourceStats)
        assert source.estimated_frames() == FRAMES
        frames = list(source)
    assert [f.index for f in frames] == list(range(FRAMES))
    stamps = [f.timestamp_ns for f in frames]
    assert all(isinstance(t, int) and t >= 0 for t in stamps)
    assert all(b > a for a, b in itertools.pairwise(stamps)), stamps
    for frame, expected in zip(frames, GRAY, strict=True):
        assert frame.image.dtype == np.uint8
        assert frame.image.shape == (HEIGHT, WIDTH)
        diff = np.abs(frame.image.astype(np.int16) - expected)
        if spec.exact_pixels:
            assert diff.max() <= 1  # colour to gray may round either way
        else:
            assert diff.mean() < 4.0
    stats = source.stats
    assert (stats.undecodable, stats.out_of_order, stats.duplicates) == (0, 0, 0)
    assert stats.warnings == []


def test_source_releases_its_files_on_every_exit(
    case: tuple[Case, list[Path]], tmp_path: Path
) -> None:
    _, paths = case
    assert opened_under(tmp_path) == set()
    with open_source(paths, SourceOptions()) as source:  # stopped after two frames
        frames = iter(source)
        next(frames)
        next(frames)
    assert opened_under(tmp_path) == set()  # also while the generator is still alive
    del frames
    with pytest.raises(KeyError), open_source(paths, SourceOptions()) as source:
        next(iter(source))
        raise KeyError("a failure inside the with block propagates")
    assert opened_under(tmp_path) == set()
    with open_source(paths, SourceOptions()) as source:  # read to the end
        assert len(list(source)) == FRAMES
    assert opened_under(tmp_path) == set()


def _damaged_images(folder: Path) -> list[Path]:
    (frames,) = _images(folder)
    (frames / "f2.png").write_bytes(b"not an image")
    return [frames]


def _damaged_raw(folder: Path) -> list[Path]:
    payloads = [fx.raw_payload(im, "rgb8") for im in RGB]
    payloads[2] = replace(payloads[2], data=payloads[2].data[:100])  # a cut message
    return [fx.write_ros2(folder / "raw.mcap", payloads)]


def _damaged_compressed(folder: Path) -> list[Path]:
    payloads = [fx.compressed_payload(im, "png") for im in RGB]
    payloads[2] = fx.Payload(data=b"not an image", fmt="png")
    return [fx.write_ros2(folder / "png.mcap", payloads)]


def _damaged_foxglove(folder: Path) -> list[Path]:
    payloads = [fx.compressed_payload(im, "jpeg") for im in RGB]
    payloads[2] = fx.Payload(data=b"not an image", fmt="jpeg")
    return [fx.write_foxglove_json(folder / "foxjson.mcap", payloads)]


DAMAGED = {
    "images": (_damaged_images, "f2.png"),
    "ros2-raw": (_damaged_raw, "message 2"),
    "ros2-compressed": (_damaged_compressed, "message 2"),
    "foxglove-json-jpeg": (_damaged_foxglove, "message 2"),
}


@pytest.mark.parametrize("kind", list(DAMAGED))
def test_source_counts_a_damaged_frame_and_goes_on(kind: str, tmp_path: Path) -> None:
    """One undecodable frame of five: skipped, counted once, named in one warning."""
    write, where = DAMAGED[kind]
    with open_source(write(tmp_path), SourceOptions()) as source:
        assert source.estimated_frames() == FRAMES  # the index still counts it
        frames = list(source)
    assert [f.index for f in frames] == [0, 1, 3, 4]  # the input's own numbering
    stats = source.stats
    assert (stats.undecodable, stats.out_of_order, stats.duplicates) == (1, 0, 0)
    (warning,) = stats.warnings
    assert warning.startswith("skipped undecodable") and where in warning
