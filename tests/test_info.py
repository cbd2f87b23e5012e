"""``vpcli info``: videos, image folders and MCAP logs, as text and JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests import mcap_fixtures as fx
from tests.conftest import REALDATA
from vpcli.cli import app

ROSBAGS = sorted((REALDATA / "rosbag2_mcap").glob("*.mcap"))
DASHCAM = REALDATA / "dashcam" / "solidWhiteRight.mp4"

MCAP_KEYS = {
    "path",
    "kind",
    "profile",
    "library",
    "start_ns",
    "end_ns",
    "start",
    "end",
    "duration_s",
    "message_count",
    "indexed",
    "damaged",
    "topics",
}
TOPIC_KEYS = {
    "topic",
    "schema_name",
    "schema_encoding",
    "message_encoding",
    "message_count",
    "rate_hz",
    "start_ns",
    "end_ns",
    "image",
}


def info(*args: str) -> tuple[int, str]:
    """Run ``vpcli info`` and return the exit code and output."""
    result = CliRunner().invoke(app, ["info", *args])
    return result.exit_code, result.output


def info_json(path: Path) -> dict[str, object]:
    """Run ``vpcli info --json`` and parse the output."""
    code, out = info(str(path), "--json")
    assert code == 0, out
    data = json.loads(out)
    assert isinstance(data, dict)
    return data


def test_mcap_text_and_json(tmp_path: Path) -> None:
    payloads = [fx.compressed_payload(fx.scene(i)) for i in range(26)]
    path = fx.write_ros2(tmp_path / "drive.mcap", payloads, topic="/front/image_raw/compressed")
    code, out = info(str(path))
    assert code == 0, out
    assert "profile     ros2" in out
    assert "duration    1.000 s" in out
    assert "1 image topic vpcli can analyse" in out
    image_line = next(line for line in out.splitlines() if "/front/image_raw" in line)
    assert image_line.lstrip().startswith("*")
    assert "sensor_msgs/msg/CompressedImage" in image_line
    assert image_line.split()[-2:] == ["26", "25.00"]
    chatter_line = next(line for line in out.splitlines() if "/chatter" in line)
    assert not chatter_line.lstrip().startswith("*")

    data = info_json(path)
    assert set(data) == MCAP_KEYS
    assert data["kind"] == "mcap"
    assert data["profile"] == "ros2"
    assert data["indexed"] is True
    assert data["damaged"] is None
    assert data["message_count"] == 29
    topics = {t["topic"]: t for t in data["topics"]}  # type: ignore[attr-defined]
    assert all(set(t) == TOPIC_KEYS for t in topics.values())
    cam = topics["/front/image_raw/compressed"]
    assert cam["image"] is True
    assert cam["message_count"] == 26
    assert cam["rate_hz"] == pytest.approx(25.0)
    assert (cam["schema_encoding"], cam["message_encoding"]) == ("ros2msg", "cdr")
    assert topics["/chatter"]["image"] is False


@pytest.mark.parametrize("writer", [fx.write_foxglove_protobuf, fx.write_foxglove_json])
def test_foxglove_topics_are_images(tmp_path: Path, writer: object) -> None:
    path = writer(tmp_path / "fox.mcap", [fx.raw_payload(fx.scene(0), "rgb8")])  # type: ignore[operator]
    (topic,) = info_json(path)["topics"]  # type: ignore[misc]
    assert topic["schema_name"] == "foxglove.RawImage"
    assert topic["image"] is True


def test_truncated_mcap_is_described(tmp_path: Path) -> None:
    payloads = [fx.raw_payload(fx.scene(i), "mono8") for i in range(30)]
    whole = fx.write_ros2(tmp_path / "drive.mcap", payloads, chunk_size=8 * 1024)
    cut = fx.truncate(whole, 0.5)
    code, out = info(str(cut))
    assert code == 0, out
    assert "index       none (scanned)" in out
    assert "damaged     the file ends in the middle of a record (truncated)" in out
    data = info_json(cut)
    assert data["indexed"] is False
    assert data["damaged"]
    (cam,) = [t for t in data["topics"] if t["image"]]  # type: ignore[attr-defined]
    assert 0 < cam["message_count"] < 30


def test_mcap_without_images(tmp_path: Path) -> None:
    code, out = info(str(fx.write_no_images(tmp_path / "n.mcap")))
    assert code == 0, out
    assert "0 image topics" in out


def test_video(drive_video: Path) -> None:
    code, out = info(str(drive_video))
    assert code == 0, out
    assert "codec       h264" in out
    assert "resolution  320x240" in out
    assert "frames      12" in out
    data = info_json(drive_video)
    assert data == {
        "path": str(drive_video),
        "kind": "video",
        "container": data["container"],
        "codec": "h264",
        "width": 320,
        "height": 240,
        "frame_count": 12,
        "fps": 10.0,
        "duration_s": pytest.approx(1.2, abs=0.11),
        "rotation_deg": 0,
        "video_streams": [
            {
                "stream": 0,
                "codec": "h264",
                "width": 320,
                "height": 240,
                "fps": 10.0,
                "duration_s": pytest.approx(1.2, abs=0.11),
                "rotation_deg": 0,
            }
        ],
    }
    assert "mp4" in str(data["container"])


def test_image_folder(image_folder: Path) -> None:
    code, out = info(str(image_folder))
    assert code == 0, out
    assert "image folder: 8 images, 320x240" in out
    assert info_json(image_folder)["image_count"] == 8


def test_errors_are_one_line(tmp_path: Path) -> None:
    code, out = info(str(tmp_path / "missing.mcap"))
    assert code == 1
    assert "vpcli: error: input not found" in out
    bad = tmp_path / "bad.mcap"
    bad.write_text("hello")
    code, out = info(str(bad))
    assert code == 1
    assert "is not an MCAP file" in out
    assert "Traceback" not in out


@pytest.mark.realdata
def test_real_dashcam() -> None:
    if not DASHCAM.is_file():
        pytest.skip("../shared/realdata/dashcam not present")
    data = info_json(DASHCAM)
    assert (data["codec"], data["width"], data["height"]) == ("h264", 960, 540)
    assert data["frame_count"] == 221
    assert data["fps"] == pytest.approx(25.0)


@pytest.mark.realdata
@pytest.mark.parametrize("path", ROSBAGS, ids=[p.name for p in ROSBAGS])
def test_real_rosbags(path: Path) -> None:
    code, out = info(str(path))
    assert code == 0, out
    assert "profile     ros2" in out
    assert "0 image topics" in out
    data = info_json(path)
    assert data["profile"] == "ros2"
    assert data["topics"]
    for topic in data["topics"]:  # type: ignore[attr-defined]
        assert topic["schema_encoding"] == "ros2msg"
        assert topic["image"] is False
        code_text = topic["message_encoding"]
        assert code_text in ("cdr", "wrong_format")


@pytest.mark.parametrize(
    ("content", "expected"), [(b"", "is empty"), (b"not a video\n", "not a video FFmpeg can read")]
)
def test_info_opens_a_video_as_analyze_does(tmp_path: Path, content: bytes, expected: str) -> None:
    """Both open videos through vpcli.sources.video: the same one-line error."""
    bad = tmp_path / "clip.mp4"
    bad.write_bytes(content)
    code, out = info(str(bad))
    analyzed = CliRunner().invoke(app, ["analyze", str(bad), "-o", str(tmp_path / "run"), "-q"])
    assert code == analyzed.exit_code == 1
    assert expected in out
    assert out.strip() == analyzed.output.strip()
