"""MCAP source: every image type and encoding round-trips; split, truncated and odd logs."""

from __future__ import annotations

import itertools
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.writer import CompressionType
from typer.testing import CliRunner

from tests import mcap_fixtures as fx
from tests.conftest import REALDATA
from vpcli.cli import app
from vpcli.config import PipelineParams
from vpcli.core import FrameResult, Pipeline, Status
from vpcli.errors import DecodeError, InputError, UsageError
from vpcli.sources import SourceOptions, open_source
from vpcli.sources.base import Frame
from vpcli.sources.image_messages import Scale16, compressed_to_gray, raw_to_gray
from vpcli.sources.mcap_log import McapSource, inspect_log

ROSBAGS = sorted((REALDATA / "rosbag2_mcap").glob("*.mcap"))
DASHCAM = REALDATA / "dashcam" / "solidWhiteRight.mp4"
T0 = 1_700_000_000_000_000_000


def read_all(paths: list[Path], **options: object) -> tuple[list[Frame], McapSource]:
    """Read every frame of an MCAP log; return the frames and the (closed) source."""
    source = McapSource(paths, SourceOptions(**options))  # type: ignore[arg-type]
    with source:
        frames = list(source)
    return frames, source


def smooth_rgb(height: int = 48, width: int = 64) -> np.ndarray:
    """A smooth colour gradient (demosaicing is exact away from sharp edges)."""
    yy, xx = np.mgrid[0:height, 0:width]
    return np.stack([40 + xx * 2, 60 + yy * 2, 200 - xx - yy], axis=2).astype(np.uint8)


# --- round trips of every message type and encoding -------------------------------------


@pytest.mark.parametrize("encoding", [e for e in fx.RAW_ENCODINGS if not e.startswith("bayer")])
def test_ros2_raw_round_trip(tmp_path: Path, encoding: str) -> None:
    images = [fx.scene(i) for i in range(4)]
    path = fx.write_ros2(tmp_path / "raw.mcap", [fx.raw_payload(im, encoding) for im in images])
    frames, source = read_all([path])
    assert len(frames) == 4
    for frame, im in zip(frames, images, strict=True):
        assert frame.image.dtype == np.uint8
        np.testing.assert_array_equal(frame.image, fx.gray_of(im))
    assert source.stats.undecodable == 0


@pytest.mark.parametrize("encoding", [e for e in fx.RAW_ENCODINGS if e.startswith("bayer")])
def test_ros2_bayer_round_trip(tmp_path: Path, encoding: str) -> None:
    # A uniform colour demosaics exactly with the right pattern and is off by 19-37 gray
    # levels with any other, so this pins the ROS-to-OpenCV pattern mapping.
    uniform = np.zeros((32, 48, 3), np.uint8)
    uniform[:] = (200, 50, 100)
    smooth = smooth_rgb()
    path = fx.write_ros2(
        tmp_path / "bayer.mcap",
        [fx.raw_payload(uniform, encoding), fx.raw_payload(smooth, encoding)],
    )
    frames, _ = read_all([path])
    np.testing.assert_array_equal(frames[0].image, fx.gray_of(uniform))
    diff = np.abs(frames[1].image.astype(int) - fx.gray_of(smooth).astype(int))
    assert diff[2:-2, 2:-2].max() <= 2


def test_raw_rows_with_padding(tmp_path: Path) -> None:
    im = fx.scene(3)
    payload = fx.raw_payload(im, "bgr8", pad=5)
    assert payload.step == im.shape[1] * 3 + 5
    frames, _ = read_all([fx.write_ros2(tmp_path / "pad.mcap", [payload])])
    np.testing.assert_array_equal(frames[0].image, fx.gray_of(im))


def test_mono16_big_endian_and_fixed_scale() -> None:
    gray = fx.gray_of(fx.scene(1))
    big = fx.raw_payload(fx.scene(1), "mono16", big_endian=True)
    out = raw_to_gray(
        big.data,
        width=big.width,
        height=big.height,
        step=big.step,
        encoding="mono16",
        big_endian=True,
    )
    np.testing.assert_array_equal(out, gray)
    # A 12-bit camera: the shift is fixed by the first frame and kept for later frames.
    scale = Scale16()
    twelve = (gray.astype(np.uint16) << 4).astype("<u2")
    first = raw_to_gray(
        twelve.tobytes(),
        width=gray.shape[1],
        height=gray.shape[0],
        step=0,
        encoding="16UC1",
        scale16=scale,
    )
    np.testing.assert_array_equal(first, gray)
    assert scale.shift == 4
    darker = (twelve // 2).astype("<u2")
    second = raw_to_gray(
        darker.tobytes(),
        width=gray.shape[1],
        height=gray.shape[0],
        step=0,
        encoding="mono16",
        scale16=scale,
    )
    np.testing.assert_array_equal(second, gray // 2)


@pytest.mark.parametrize(
    "writer", [fx.write_ros2, fx.write_foxglove_protobuf, fx.write_foxglove_json]
)
@pytest.mark.parametrize("fmt", ["jpeg", "png"])
def test_compressed_round_trip(tmp_path: Path, writer: object, fmt: str) -> None:
    images = [fx.scene(i) for i in range(3)]
    mono = [cv2.cvtColor(fx.gray_of(im), cv2.COLOR_GRAY2RGB) for im in images]
    path = writer(tmp_path / "c.mcap", [fx.compressed_payload(im, fmt) for im in mono])  # type: ignore[operator]
    frames, _ = read_all([path], time_base="header")
    assert len(frames) == 3
    for frame, im in zip(frames, images, strict=True):
        diff = np.abs(frame.image.astype(int) - fx.gray_of(im).astype(int))
        if fmt == "png":
            assert diff.max() == 0
        else:  # JPEG quality 95: well under one gray level on average
            assert diff.mean() < 1.0
            assert diff.max() <= 12


@pytest.mark.parametrize("writer", [fx.write_foxglove_protobuf, fx.write_foxglove_json])
@pytest.mark.parametrize("encoding", ["mono8", "rgb8", "bgra8", "yuyv", "bayer_grbg8", "mono16"])
def test_foxglove_raw_round_trip(tmp_path: Path, writer: object, encoding: str) -> None:
    im = smooth_rgb() if encoding.startswith("bayer") else fx.scene(2)
    path = writer(tmp_path / "raw.mcap", [fx.raw_payload(im, encoding, pad=2)])  # type: ignore[operator]
    frames, _ = read_all([path])
    diff = np.abs(frames[0].image.astype(int) - fx.gray_of(im).astype(int))
    assert diff[2:-2, 2:-2].max() <= (2 if encoding.startswith("bayer") else 0)


def test_open_source_dispatches_and_estimates(tmp_path: Path) -> None:
    path = fx.write_ros2(
        tmp_path / "drive.mcap", [fx.raw_payload(fx.scene(i), "mono8") for i in range(7)]
    )
    with open_source([path], SourceOptions()) as source:
        assert source.estimated_frames() == 7
        frames = list(source)
    assert [f.index for f in frames] == list(range(7))
    assert [f.timestamp_ns for f in frames] == [T0 + i * 40_000_000 for i in range(7)]
    assert source.name == "drive"


# --- time bases, order, duplicates -------------------------------------------------------


def test_time_bases(tmp_path: Path) -> None:
    n = 5
    stamps = [5_000_000_000 + i * 33_000_000 for i in range(n)]
    path = fx.write_ros2(
        tmp_path / "t.mcap",
        [fx.raw_payload(fx.scene(i), "mono8") for i in range(n)],
        stamps_ns=stamps,
    )
    log_frames, _ = read_all([path], time_base="log")
    header_frames, _ = read_all([path], time_base="header")
    assert [f.timestamp_ns for f in log_frames] == [T0 + i * 40_000_000 for i in range(n)]
    assert [f.timestamp_ns for f in header_frames] == stamps


def test_header_out_of_order_and_duplicates_are_skipped(tmp_path: Path) -> None:
    stamps = [100, 200, 200, 150, 300, 250, 400]
    path = fx.write_ros2(
        tmp_path / "t.mcap",
        [fx.raw_payload(fx.scene(i), "mono8") for i in range(len(stamps))],
        stamps_ns=stamps,
    )
    frames, source = read_all([path], time_base="header")
    assert [f.timestamp_ns for f in frames] == [100, 200, 300, 400]
    assert [f.index for f in frames] == [0, 1, 4, 6]
    assert source.stats.duplicates == 1
    assert source.stats.out_of_order == 2
    # The same log on log time: nothing skipped.
    frames, source = read_all([path], time_base="log")
    assert len(frames) == len(stamps)
    assert source.stats.out_of_order == source.stats.duplicates == 0


def test_zero_header_stamps_warn(tmp_path: Path) -> None:
    path = fx.write_ros2(
        tmp_path / "z.mcap",
        [fx.raw_payload(fx.scene(i), "mono8") for i in range(3)],
        stamps_ns=[0, 0, 0],
    )
    frames, source = read_all([path], time_base="header")
    assert len(frames) == 1
    assert source.stats.duplicates == 2
    assert any("zero header stamp" in w for w in source.stats.warnings)


# --- topic selection ---------------------------------------------------------------------


def test_two_image_topics_need_a_choice(tmp_path: Path) -> None:
    payloads = [fx.compressed_payload(fx.scene(i)) for i in range(3)]
    path = fx.write_ros2(
        tmp_path / "two.mcap",
        payloads,
        topic="/front/image_raw/compressed",
        extra_image_topic="/rear/image_raw/compressed",
    )
    with pytest.raises(UsageError) as err, McapSource([path], SourceOptions()):
        pass
    text = str(err.value)
    assert "--topic" in text
    assert "/front/image_raw/compressed (sensor_msgs/msg/CompressedImage, 3 messages)" in text
    assert "/rear/image_raw/compressed" in text
    frames, _ = read_all([path], topic="/rear/image_raw/compressed", time_base="header")
    assert len(frames) == 3


def test_topic_not_found_or_not_images(tmp_path: Path) -> None:
    path = fx.write_ros2(tmp_path / "one.mcap", [fx.raw_payload(fx.scene(0), "mono8")])
    with pytest.raises(UsageError, match=r"/nope is not in one.mcap; image topics: /camera/image"):
        McapSource([path], SourceOptions(topic="/nope")).__enter__()
    with pytest.raises(InputError, match=r"/chatter holds std_msgs/msg/String"):
        McapSource([path], SourceOptions(topic="/chatter")).__enter__()


def test_log_without_images(tmp_path: Path) -> None:
    path = fx.write_no_images(tmp_path / "noimg.mcap")
    with pytest.raises(InputError) as err:
        McapSource([path], SourceOptions()).__enter__()
    text = str(err.value)
    assert text.startswith("no image topic in noimg.mcap; topics: ")
    assert "/chatter (std_msgs/msg/String, 5 messages)" in text
    assert "/status (std_msgs/msg/String, 5 messages)" in text


def test_not_an_mcap(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_text("this is not a log\n")
    with pytest.raises(InputError, match="is not an MCAP file"):
        McapSource([bad], SourceOptions()).__enter__()
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="is empty"):
        McapSource([empty], SourceOptions()).__enter__()


# --- split, truncated and damaged logs ---------------------------------------------------


def test_split_log_reads_as_one_stream(tmp_path: Path) -> None:
    payloads = [fx.raw_payload(fx.scene(i), "mono8") for i in range(9)]
    whole = fx.write_ros2(tmp_path / "whole.mcap", payloads)
    parts = fx.split_ros2(tmp_path, payloads, 3)
    ref, _ = read_all([whole])
    for order in itertools.permutations(parts):
        frames, source = read_all(list(order))
        assert [f.timestamp_ns for f in frames] == [f.timestamp_ns for f in ref]
        assert [f.index for f in frames] == list(range(9))
        for a, b in zip(frames, ref, strict=True):
            np.testing.assert_array_equal(a.image, b.image)
        assert source.estimated_frames() == 9
    info = inspect_log(parts)
    assert info.image_topics[0].message_count == 9


def test_truncated_log_keeps_complete_chunks(tmp_path: Path) -> None:
    payloads = [fx.raw_payload(fx.scene(i), "rgb8") for i in range(40)]
    whole = fx.write_ros2(
        tmp_path / "drive.mcap",
        payloads,
        chunk_size=16 * 1024,
        compression=CompressionType.NONE,
    )
    ref, _ = read_all([whole])
    cut = fx.truncate(whole, 0.6)
    frames, source = read_all([cut])
    assert 10 <= len(frames) < 40
    for a, b in zip(frames, ref, strict=False):
        assert a.timestamp_ns == b.timestamp_ns
        np.testing.assert_array_equal(a.image, b.image)
    (warning,) = source.stats.warnings
    assert "drive_cut.mcap is damaged" in warning
    assert "truncated" in warning
    assert f"read {len(frames)} messages of the topic" in warning
    assert f"up to log time {frames[-1].timestamp_ns} ns" in warning
    assert source.estimated_frames() == len(frames)
    info = inspect_log([cut])
    assert not info.indexed
    assert info.damaged is not None


def test_corrupt_chunk_is_a_warning_not_a_traceback(tmp_path: Path) -> None:
    payloads = [fx.raw_payload(fx.scene(i), "mono8") for i in range(30)]
    path = fx.write_ros2(
        tmp_path / "crc.mcap", payloads, chunk_size=8 * 1024, compression=CompressionType.NONE
    )
    data = bytearray(path.read_bytes())
    middle = data.find(fx.raw_payload(fx.scene(20), "mono8").data[:64])
    assert middle > 0
    data[middle + 10] ^= 0xFF
    path.write_bytes(bytes(data))
    frames, source = read_all([path])
    assert 5 <= len(frames) < 30
    assert any("CRCValidationError" in w for w in source.stats.warnings)
    with pytest.raises(DecodeError), McapSource([path], SourceOptions(strict=True)) as strict:
        list(strict)


# --- changes mid-stream and undecodable messages -----------------------------------------


def test_size_and_encoding_changes_mid_stream(tmp_path: Path) -> None:
    small = [fx.scene(i, height=40, width=56) for i in range(3)]
    big = [fx.scene(i, height=48, width=64) for i in range(3)]
    payloads = [fx.raw_payload(im, "mono8") for im in small]
    payloads += [fx.raw_payload(big[0], "bgr8"), fx.raw_payload(big[1], "rgb8")]
    payloads += [fx.raw_payload(big[2], "yuyv")]
    frames, source = read_all([fx.write_ros2(tmp_path / "mixed.mcap", payloads)])
    assert [f.image.shape for f in frames] == [(40, 56)] * 3 + [(48, 64)] * 3
    assert source.stats.undecodable == 0
    pipeline = Pipeline(PipelineParams())
    results = [
        pipeline.step(f.image, frame_index=f.index, timestamp_ns=f.timestamp_ns) for f in frames
    ]
    assert results[0] is None and results[3] is None  # the size change restarts the pair
    assert all(r is not None for r in results[1:3] + results[4:])


def test_undecodable_messages_are_skipped_and_counted(tmp_path: Path) -> None:
    payloads = [fx.compressed_payload(fx.scene(i)) for i in range(6)]
    payloads[2] = fx.Payload(data=b"\xff\xd8 not really a jpeg", fmt="jpeg")
    payloads[4] = fx.Payload(data=b"", fmt="png")
    path = fx.write_ros2(tmp_path / "bad.mcap", payloads)
    frames, source = read_all([path])
    assert [f.index for f in frames] == [0, 1, 3, 5]
    assert source.stats.undecodable == 2
    assert len(source.stats.warnings) == 2
    assert any("cannot decode the compressed image" in w for w in source.stats.warnings)
    assert any("empty compressed image" in w for w in source.stats.warnings)
    with pytest.raises(DecodeError), McapSource([path], SourceOptions(strict=True)) as strict:
        list(strict)


def test_raw_message_shorter_than_declared_is_skipped(tmp_path: Path) -> None:
    payloads = [fx.raw_payload(fx.scene(i), "mono8") for i in range(3)]
    payloads[1] = fx.Payload(data=b"\x00" * 10, width=64, height=48, step=64, encoding="mono8")
    frames, source = read_all([fx.write_ros2(tmp_path / "short.mcap", payloads)])
    assert [f.index for f in frames] == [0, 2]
    assert source.stats.undecodable == 1
    assert "10 bytes of data" in source.stats.warnings[0]


def test_a_topic_of_undecodable_images_stops_with_a_clear_error(tmp_path: Path) -> None:
    depth = fx.Payload(data=b"\x00" * 64 * 48 * 4, width=64, height=48, step=256, encoding="32FC1")
    path = fx.write_ros2(tmp_path / "depth.mcap", [depth] * 60)
    with pytest.raises(InputError, match=r"undecodable messages in a row.*32FC1"):
        read_all([path])


def test_absurd_sizes_are_rejected_before_allocating() -> None:
    with pytest.raises(DecodeError, match=r"over the budget limits\.max_frame_pixels"):
        raw_to_gray(b"\x00" * 16, width=100_000, height=100_000, step=100_000, encoding="mono8")
    with pytest.raises(DecodeError, match="needs"):
        raw_to_gray(b"\x00" * 16, width=64, height=48, step=64, encoding="mono8")
    with pytest.raises(DecodeError, match="shorter than"):
        raw_to_gray(b"\x00" * 10_000, width=64, height=48, step=10, encoding="rgb8")
    with pytest.raises(DecodeError, match="not supported"):
        raw_to_gray(b"\x00" * 10_000, width=8, height=8, step=8, encoding="nv12")
    # A PNG header that declares 70000 x 70000 pixels is refused before decoding.
    ok, buf = cv2.imencode(".png", np.zeros((4, 4), np.uint8))
    assert ok
    data = bytearray(buf.tobytes())
    data[16:24] = (70_000).to_bytes(4, "big") * 2
    with pytest.raises(DecodeError, match="cannot read the image header"):
        compressed_to_gray(bytes(data), fmt="png")  # its IHDR CRC no longer matches
    data[29:33] = zlib.crc32(bytes(data[12:29])).to_bytes(4, "big")
    with pytest.raises(DecodeError, match=r"70000x70000 frame .* over the budget"):
        compressed_to_gray(bytes(data), fmt="png")
    with pytest.raises(DecodeError, match="depth"):
        compressed_to_gray(buf.tobytes(), fmt="16UC1; compressedDepth png")


# --- real rosbag2 files ------------------------------------------------------------------


@pytest.mark.realdata
@pytest.mark.parametrize("path", ROSBAGS, ids=[p.name for p in ROSBAGS])
def test_real_rosbags_have_no_image_topic(path: Path, tmp_path: Path) -> None:
    info = inspect_log([path])
    assert info.profile == "ros2"
    assert info.topics and not info.image_topics
    with pytest.raises(InputError, match=f"no image topic in {path.name}; topics: "):
        McapSource([path], SourceOptions()).__enter__()
    result = CliRunner().invoke(app, ["analyze", str(path), "-o", str(tmp_path / "run"), "-q"])
    assert result.exit_code == 1, result.output
    assert "no image topic in" in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "run").exists()


@pytest.mark.realdata
def test_real_split_bag_as_one(tmp_path: Path) -> None:
    parts = [p for p in ROSBAGS if p.name.startswith("multiple_files_")]
    if len(parts) != 3:
        pytest.skip("../shared/realdata/rosbag2_mcap/multiple_files_* not present")
    info = inspect_log(parts)
    (chatter,) = info.topics
    assert chatter.message_count == 1324 + 1324 + 529
    with pytest.raises(InputError, match=r"no image topic in multiple_files_0\.mcap, "):
        McapSource(parts, SourceOptions()).__enter__()


# --- the real dashcam clip through a robot log -------------------------------------------

DASH_FRAMES = 60


def _dashcam(kind: str) -> tuple[list[fx.Payload], list[int], list[np.ndarray]]:
    """The first frames of the dashcam: payloads of the given kind, pts in ns, PyAV gray."""
    import av

    payloads, times, grays = [], [], []
    with av.open(str(DASHCAM)) as container:
        stream = container.streams.video[0]
        for frame in itertools.islice(container.decode(stream), DASH_FRAMES):
            gray = frame.to_ndarray(format="gray")
            grays.append(gray)
            times.append(round(frame.pts * stream.time_base * 1_000_000_000))
            if kind == "png":
                payloads.append(
                    fx.compressed_payload(cv2.cvtColor(gray, cv2.COLOR_GRAY2RGB), "png")
                )
            else:
                payloads.append(fx.compressed_payload(frame.to_ndarray(format="rgb24"), "jpeg"))
    return payloads, times, grays


def _analyse(paths: list[Path]) -> tuple[list[Frame], list[FrameResult]]:
    """Run the default pipeline over the first frames of an input."""
    pipeline = Pipeline(PipelineParams())
    with open_source(paths, SourceOptions()) as source:
        frames = list(itertools.islice(iter(source), DASH_FRAMES))
    results = [
        pipeline.step(f.image, frame_index=f.index, timestamp_ns=f.timestamp_ns) for f in frames
    ]
    return frames, [r for r in results if r is not None]


def _fields(result: object) -> tuple[object, ...]:
    """The comparable fields of a FrameResult (the fit matrix is compared apart)."""
    keys = ("frame_index", "timestamp_ns", "status", "plane_fraction", "command", "planar_flow_px")
    return tuple(getattr(result, k) for k in keys)


Analysis = tuple[list[Frame], list[FrameResult]]


@pytest.fixture(scope="module")
def dashcam_mp4() -> Analysis:
    """The default pipeline over the first frames of the dashcam video (shared by 3 tests)."""
    if not DASHCAM.is_file():
        pytest.skip("../shared/realdata/dashcam not present")
    return _analyse([DASHCAM])


@pytest.fixture(scope="module")
def dashcam_jpeg_log(tmp_path_factory: pytest.TempPathFactory) -> Analysis:
    """The same frames as a ROS 2 log of JPEG CompressedImages, analysed alike."""
    if not DASHCAM.is_file():
        pytest.skip("../shared/realdata/dashcam not present")
    payloads, times, _ = _dashcam("jpeg")
    log = fx.write_ros2(
        tmp_path_factory.mktemp("jpeg") / "dash.mcap",
        payloads,
        topic="/camera/image_raw/compressed",
        log_times_ns=times,
        chatter=0,
    )
    return _analyse([log])


@pytest.mark.realdata
def test_dashcam_lossless_log_equals_the_mp4_exactly(tmp_path: Path, dashcam_mp4: Analysis) -> None:
    payloads, times, _ = _dashcam("png")
    log = fx.write_ros2(
        tmp_path / "dash.mcap",
        payloads,
        topic="/camera/image_raw/compressed",
        log_times_ns=times,
        chatter=0,
    )
    video_frames, video_results = dashcam_mp4
    log_frames, log_results = _analyse([log])
    assert [f.timestamp_ns for f in log_frames] == [f.timestamp_ns for f in video_frames]
    assert len(log_results) == DASH_FRAMES - 1
    for a, b in zip(log_results, video_results, strict=True):  # frame for frame, every field
        assert _fields(a) == _fields(b)
        if a.fit is not None and b.fit is not None:
            np.testing.assert_array_equal(a.fit.matrix, b.fit.matrix)


WARM_UP_FRAMES = 8
"""Frames of a run before the ground's horizon estimate settles (see vpcli/core/ground.py)."""


def _settled_ok_pairs(log: Analysis, video: Analysis) -> list[tuple[FrameResult, FrameResult]]:
    """The (log, video) results of the frames after the warm-up that both call ok."""
    pairs = list(zip(log[1], video[1], strict=True))[WARM_UP_FRAMES:]
    return [(a, b) for a, b in pairs if a.status is b.status is Status.OK]


@pytest.mark.realdata
def test_dashcam_jpeg_log_matches_the_mp4_within_jpeg_tolerance(
    dashcam_mp4: Analysis, dashcam_jpeg_log: Analysis
) -> None:
    video_frames, video_results = dashcam_mp4
    log_frames, log_results = dashcam_jpeg_log
    assert [f.timestamp_ns for f in log_frames] == [f.timestamp_ns for f in video_frames]
    # Pixels: JPEG q95 noise (~0.4 level) plus the ~1.3 level offset between PyAV's gray
    # (limited-range Y stretched) and BT.601 gray of the RGB frame a robot would publish.
    diffs = np.stack(
        [a.image.astype(np.int16) - b.image for a, b in zip(log_frames, video_frames, strict=True)]
    )
    assert np.abs(diffs).mean() < 2.0
    assert np.percentile(np.abs(diffs), 99) <= 6
    # Control: +-1 gray level of noise moves a frame's plane fraction, and a frame near a
    # decision (which candidate is the ground, where its horizon is cut) may flip; the run
    # as a whole must agree, and frames that agree on a non-ok status exactly.
    assert [r.frame_index for r in log_results] == [r.frame_index for r in video_results]
    assert [r.timestamp_ns for r in log_results] == [r.timestamp_ns for r in video_results]
    same = [a.status == b.status for a, b in zip(log_results, video_results, strict=True)]
    assert sum(same) >= 0.95 * len(same)
    gaps = np.array(
        [
            abs(a.plane_fraction - b.plane_fraction)
            for a, b in zip(log_results, video_results, strict=True)
        ]
    )
    # the first frames, while the ground's horizon is still being found (its median over
    # 5 frames), differ by up to 0.34 between the two inputs: compared after that warm-up
    settled = gaps[WARM_UP_FRAMES:]
    assert np.median(settled) <= 0.05 and np.percentile(settled, 90) <= 0.15
    for a, b, agree in zip(log_results, video_results, same, strict=True):
        if agree and a.status is not Status.OK:
            assert a.command == b.command
    # The frames both call ok: the plane agrees (its motion and the command that follows
    # from it: test_dashcam_jpeg_log_keeps_the_motion_of_the_mp4). Measured at three
    # versions of the ground finder (e29bff4, 0c8da96, d139367): mean plane gaps 0.001 to
    # 0.02, mean planar flow gaps 1 to 10 %, median per-frame flow gaps 0.25 to 0.39 px,
    # mean T gaps 0.001 to 0.003 m.
    ok = _settled_ok_pairs(dashcam_jpeg_log, dashcam_mp4)
    assert len(ok) >= 0.9 * (len(log_results) - WARM_UP_FRAMES)
    fraction = np.array([[a.plane_fraction, b.plane_fraction] for a, b in ok])
    assert abs(fraction[:, 0].mean() - fraction[:, 1].mean()) <= 0.05


@pytest.mark.realdata
@pytest.mark.xfail(
    strict=True,
    reason="known: the dashcam's road holds two grounds, and +-1 grey level of JPEG noise "
    "decides which one a run keeps. From frame 34 the JPEG log keeps the road's own motion "
    "(median planar flow 10 to 14 px; Lucas-Kanade on the lane marks gives 10 to 26 px in "
    "the lower rows), the mp4 a near-identity motion (about 1 px) that the poorly measured "
    "asphalt agrees with; both mark the road as plane, and the larger motion attracts more "
    "(mean T 0.030 against 0.008 m). Up to 2026-12-24, with the prewarp "
    "by the last pair's ground (flow.prewarp_lag_pairs = 1), both runs kept the second.",
)
def test_dashcam_jpeg_log_keeps_the_motion_of_the_mp4(
    dashcam_mp4: Analysis, dashcam_jpeg_log: Analysis
) -> None:
    """The frames both call ok: the plane's motion agrees (mean within 20 %, median gap), and
    so does the mean translation that its attraction gives."""
    ok = _settled_ok_pairs(dashcam_jpeg_log, dashcam_mp4)
    flow = np.array([[a.planar_flow_px, b.planar_flow_px] for a, b in ok])
    assert abs(flow[:, 0].mean() - flow[:, 1].mean()) <= 0.2 * flow[:, 1].mean()
    assert np.median(np.abs(flow[:, 0] - flow[:, 1])) <= 0.6
    translation = np.array([[a.command.translation_m, b.command.translation_m] for a, b in ok])
    assert abs(translation[:, 0].mean() - translation[:, 1].mean()) <= 0.01


@pytest.mark.realdata
@pytest.mark.xfail(
    strict=True,
    reason="known: on the dashcam, +-1 grey level of JPEG noise flips the turn direction of "
    "37 to 44 % of the ok frames (rotation correlates at 0.16 to 0.30 between the inputs): the "
    "command of this clip is dominated by image noise (reported in issue 11's closing note)",
)
def test_dashcam_jpeg_log_turns_like_the_mp4_frame_by_frame(
    dashcam_mp4: Analysis, dashcam_jpeg_log: Analysis
) -> None:
    """Frame by frame, the ok frames' commands turn the same way on both inputs."""
    ok = _settled_ok_pairs(dashcam_jpeg_log, dashcam_mp4)
    rotation = np.array([[a.command.rotation_rad, b.command.rotation_rad] for a, b in ok])
    assert np.mean(np.sign(rotation[:, 0]) == np.sign(rotation[:, 1])) >= 0.8
    assert np.corrcoef(rotation.T)[0, 1] > 0.5
