"""The MCAP as Foxglove and ROS 2 users open it, and the CSV as pandas reads it."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from tests.conftest import drive_frames, write_video
from vpcli.cli import app
from vpcli.config import PipelineParams
from vpcli.core import FrameResult, Pipeline
from vpcli.csv_text import format_float
from vpcli.sinks.control_series import COLUMNS, FLOAT_COLUMNS, OPTIONAL_COLUMNS
from vpcli.sinks.display import display_vectors, field_scale, shown_fields
from vpcli.sinks.mcap_log import McapSink

runner = CliRunner()
EPOCH_NS = 1_765_432_100_223_456_789
"""An epoch time in nanoseconds that a double cannot hold (it reads back as ...456768)."""


def analyze(*args: str) -> Any:
    """Run ``vpcli analyze`` and return the result."""
    return runner.invoke(app, ["analyze", *args])


def read_csv(path: Path) -> list[dict[str, str]]:
    """Return the rows of a CSV."""
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def messages(path: Path, topic: str) -> list[Any]:
    """Return the raw MCAP messages of one topic, in log-time order."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return [m for _s, _c, m in make_reader(f).iter_messages(topics=[topic])]


def results_at_epoch(count: int = 4) -> list[FrameResult]:
    """Return pipeline results of a synthetic drive with epoch timestamps, layers on."""
    pipeline = Pipeline(PipelineParams(), layers=True)
    out = []
    for i, frame in enumerate(drive_frames(count + 1)):
        r = pipeline.step(frame, frame_index=i, timestamp_ns=EPOCH_NS + i * 33_333_333)
        if r is not None:
            out.append(r)
    return out


# --- Foxglove: timestamps -------------------------------------------------------------


def test_control_time_forms_survive_a_double_json_parser(tmp_path: Path) -> None:
    """``timestamp`` {sec, nsec} and ``timestamp_ns_str`` are exact where a double is not."""
    results = results_at_epoch()
    path = tmp_path / "a.mcap"
    with McapSink(path) as sink:
        for r in results:
            sink.write(r)
    raw = messages(path, "/vp/control")
    assert len(raw) == len(results)
    for message, result in zip(raw, results, strict=True):
        exact = result.timestamp_ns
        as_js = json.loads(message.data, parse_int=float)  # what JSON.parse does: doubles
        assert as_js["timestamp_ns"] != exact  # the integer form loses its last digits
        assert int(as_js["timestamp_ns_str"]) == exact
        sec, nsec = as_js["timestamp"]["sec"], as_js["timestamp"]["nsec"]
        assert sec == int(sec) and nsec == int(nsec) and 0 <= nsec < 1_000_000_000
        assert int(sec) * 1_000_000_000 + int(nsec) == exact
        assert message.log_time == exact
        assert json.loads(message.data)["timestamp_ns"] == exact  # exact for Python readers


def test_control_schema_lists_every_field(tmp_path: Path) -> None:
    """The vpcli.Control JSON schema describes and requires every field of the messages."""
    from mcap.reader import make_reader

    path = tmp_path / "s.mcap"
    with McapSink(path) as sink:
        sink.write(results_at_epoch(1)[0])
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        (schema,) = [s for s in summary.schemas.values() if s.name == "vpcli.Control"]
        doc = json.loads(schema.data)
        (message,) = [m for _s, _c, m in reader.iter_messages(topics=["/vp/control"])]
    fields = json.loads(message.data)
    assert set(doc["required"]) == set(fields) == set(doc["properties"])
    kinds = {"integer": int, "number": float, "string": str, "object": dict, "null": type(None)}
    for name, value in fields.items():
        declared = doc["properties"][name]["type"]
        allowed = tuple(kinds[k] for k in ([declared] if isinstance(declared, str) else declared))
        assert isinstance(value, allowed), name


# --- Foxglove: images and layers ------------------------------------------------------


def test_images_share_the_plane_timestamps(drive_video: Path, tmp_path: Path) -> None:
    """--images writes JPEG frames on the plane's timestamps; --image-scale downsizes them."""
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    out = tmp_path / "run"
    args = ["-o", str(out), "--no-rrd", "--layers", "--images", "--image-scale", "0.5"]
    result = analyze(str(drive_video), *args)
    assert result.exit_code == 0, result.output
    images = messages(out / "analysis.mcap", "/vp/camera/image")
    planes = messages(out / "analysis.mcap", "/vp/dominant_plane")
    assert len(images) == len(planes) == 11
    assert [m.log_time for m in images] == [m.log_time for m in planes]
    for m in images:
        msg = CompressedImage()
        msg.ParseFromString(m.data)
        assert msg.format == "jpeg"
        assert msg.timestamp.seconds * 10**9 + msg.timestamp.nanos == m.log_time
        image = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_UNCHANGED)
        assert image.shape == (90, 120)  # 320x240 input, processed at 240x180, then half
    rows = read_csv(out / "analysis.csv")
    assert [int(r["timestamp_ns"]) for r in rows] == [m.log_time for m in images]


def test_images_need_the_option(drive_video: Path, tmp_path: Path) -> None:
    """Without --images and --layers the MCAP holds only /vp/control."""
    out = tmp_path / "run"
    assert analyze(str(drive_video), "-o", str(out), "--no-rrd").exit_code == 0
    assert messages(out / "analysis.mcap", "/vp/camera/image") == []
    assert len(messages(out / "analysis.mcap", "/vp/control")) == 11


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--image-scale", "0"], "--image-scale"),
        (["--image-scale", "1.5"], "--image-scale"),
        (["--rrd-images-every", "0"], "--rrd-images-every"),
    ],
)
def test_bad_output_options_are_usage_errors(
    args: list[str], message: str, drive_video: Path, tmp_path: Path
) -> None:
    """Out-of-range output options stop with exit code 2 and one line naming the option."""
    result = analyze(str(drive_video), "-o", str(tmp_path / "o"), *args)
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.startswith("vpcli: error:")]
    assert len(lines) == 1 and message in lines[0]
    assert not (tmp_path / "o").exists()


def test_field_annotations_are_the_displayed_arrows(tmp_path: Path) -> None:
    """Each field topic holds one LINE_LIST: shaft and two head strokes per shown arrow."""
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations

    results = results_at_epoch(2)
    path = tmp_path / "f.mcap"
    with McapSink(path, layers=True) as sink:
        for r in results:
            sink.write(r)
    layers = results[0].layers
    assert layers is not None
    origins, vectors, scale = shown_fields(layers, 16)
    assert scale == field_scale(16)
    for name in ("planar_flow", "gradient", "potential"):
        raw = messages(path, f"/vp/field/{name}")
        assert [m.log_time for m in raw] == [r.timestamp_ns for r in results]
        msg = ImageAnnotations()
        msg.ParseFromString(raw[0].data)
        (points,) = msg.points
        assert points.type == points.Type.LINE_LIST
        xy = np.array([(p.x, p.y) for p in points.points]).reshape(-1, 6, 2)
        shown = np.hypot(vectors[name][:, 0], vectors[name][:, 1]) > 0
        assert len(xy) == shown.sum() > 0
        np.testing.assert_allclose(xy[:, 0], origins[shown], atol=1e-4)  # shaft start
        np.testing.assert_allclose(xy[:, 1] - xy[:, 0], vectors[name][shown], atol=1e-4)
        expected = display_vectors(getattr(layers, name)[:1], scale)[0]
        if np.hypot(*expected) > 0:
            np.testing.assert_allclose(xy[0, 1] - xy[0, 0], expected, atol=1e-4)


# --- ROS 2 ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ros2_run(drive_video: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A --ros2 --layers --images run of the drive video, and the same without --ros2."""
    out = tmp_path_factory.mktemp("ros2")
    for name, extra in (("ros2", ["--ros2"]), ("foxglove", [])):
        args = ["-o", str(out / name), "--no-rrd", "--layers", "--images", *extra]
        result = analyze(str(drive_video), *args)
        assert result.exit_code == 0, result.output
    return out


ROS2_TOPICS = {
    "/vp/cmd_vel": "geometry_msgs/msg/TwistStamped",
    "/vp/control": "vpcli_msgs/msg/Control",
    "/vp/camera/image/compressed": "sensor_msgs/msg/CompressedImage",
    "/vp/dominant_plane": "sensor_msgs/msg/Image",
    "/vp/field/planar_flow": "foxglove_msgs/msg/ImageAnnotations",
    "/vp/field/gradient": "foxglove_msgs/msg/ImageAnnotations",
    "/vp/field/potential": "foxglove_msgs/msg/ImageAnnotations",
}


def test_rosbags_reads_the_ros2_mcap_and_commands_equal_the_csv(ros2_run: Path) -> None:
    """rosbags reads every topic; TwistStamped T and R equal the CSV's translation, rotation."""
    from rosbags.highlevel import AnyReader

    rows = read_csv(ros2_run / "ros2" / "analysis.csv")
    assert len(rows) == 11
    assert sum(r["status"] == "ok" for r in rows) >= 3  # real commands to compare
    assert any(float(r["rotation_rad"]) != 0 for r in rows)
    twists: list[Any] = []
    controls: list[Any] = []
    stamps: list[int] = []
    with AnyReader([ros2_run / "ros2" / "analysis.mcap"]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == ROS2_TOPICS
        assert all(c.msgcount == 11 for c in reader.connections)
        for conn, t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/vp/cmd_vel":
                twists.append(msg)
                stamps.append(t)
            elif conn.topic == "/vp/control":
                controls.append(msg)
    for row, twist, control, t in zip(rows, twists, controls, stamps, strict=True):
        assert float(row["translation_m"]) == pytest.approx(twist.twist.linear.x, rel=1e-8)
        assert float(row["rotation_rad"]) == pytest.approx(twist.twist.angular.z, rel=1e-8)
        assert (twist.twist.linear.y, twist.twist.linear.z) == (0.0, 0.0)
        assert (twist.twist.angular.x, twist.twist.angular.y) == (0.0, 0.0)
        stamp = twist.header.stamp.sec * 10**9 + twist.header.stamp.nanosec
        assert stamp == t == int(row["timestamp_ns"])
        assert twist.header.frame_id == "camera"
        for column in COLUMNS:
            value = getattr(control, column)
            if column in OPTIONAL_COLUMNS and row[column] == "":
                assert math.isnan(value), column  # unknown: empty in the CSV, NaN in ROS 2
            elif column in FLOAT_COLUMNS:
                assert float(row[column]) == pytest.approx(value, rel=1e-8, abs=1e-12)
            else:
                assert str(value) == row[column]


def test_mcap_ros2_support_decodes_every_message(ros2_run: Path) -> None:
    """The file has the ros2 profile and cdr channels; mcap-ros2-support decodes them all."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = ros2_run / "ros2" / "analysis.mcap"
    count: dict[str, int] = {}
    planes = []
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        for _s, channel, _m, decoded in reader.iter_decoded_messages():
            count[channel.topic] = count.get(channel.topic, 0) + 1
            if channel.topic == "/vp/dominant_plane":
                assert decoded.encoding == "mono8" and decoded.step == decoded.width
                planes.append(np.frombuffer(bytes(decoded.data), np.uint8).reshape(180, 240))
    assert count == dict.fromkeys(ROS2_TOPICS, 11)
    from vpcli.readers import read_plane_images

    foxglove = [p for _t, p in read_plane_images(ros2_run / "foxglove" / "analysis.mcap")]
    assert len(foxglove) == len(planes)
    for a, b in zip(planes, foxglove, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("n_points", [0, 1, 2, 7, 120])
@pytest.mark.parametrize("timestamp_ns", [0, 123_456_789, 1_765_000_000_987_654_321])
def test_annotations_in_cdr_are_what_mcap_ros2_encodes(n_points: int, timestamp_ns: int) -> None:
    from mcap_ros2._dynamic import serialize_dynamic

    from vpcli.sinks.ros2_log import ANNOTATIONS_MSGDEF, annotations_cdr, annotations_message

    name = "foxglove_msgs/msg/ImageAnnotations"
    encode = serialize_dynamic(name, ANNOTATIONS_MSGDEF)[name]
    points = np.random.default_rng(n_points).normal(size=(n_points, 2)) * 80.0
    color = (0.1, 0.7, 0.3, 0.9)
    expected = bytes(encode(annotations_message(timestamp_ns, points, color)))
    assert annotations_cdr(timestamp_ns, points, color) == expected


def test_ros2_field_messages_are_the_same_without_the_direct_path(
    drive_video: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where mcap_ros2's writer cannot take encoded bytes, its encoder writes the same file."""
    from mcap.reader import make_reader

    from vpcli.sinks.ros2_log import Ros2McapSink

    def messages(path: Path) -> dict[str, list[tuple[int, int, int, bytes]]]:
        out: dict[str, list[tuple[int, int, int, bytes]]] = {}
        with path.open("rb") as f:
            for _s, channel, m in make_reader(f).iter_messages(log_time_order=True):
                record = (m.log_time, m.publish_time, m.sequence, bytes(m.data))
                out.setdefault(channel.topic, []).append(record)
        return out

    args = ["--no-rrd", "--layers", "--ros2"]
    assert analyze(str(drive_video), "-o", str(tmp_path / "direct"), *args).exit_code == 0
    monkeypatch.setattr(Ros2McapSink, "_put_cdr", lambda *a, **k: False)
    assert analyze(str(drive_video), "-o", str(tmp_path / "encoder"), *args).exit_code == 0
    direct = messages(tmp_path / "direct" / "analysis.mcap")
    assert direct == messages(tmp_path / "encoder" / "analysis.mcap")
    assert len(direct["/vp/field/potential"]) == 11


def test_export_reads_a_ros2_mcap_back_to_the_csv(ros2_run: Path) -> None:
    """``vpcli export`` gives the CSV back byte for byte from a --ros2 MCAP too."""
    result = runner.invoke(app, ["export", str(ros2_run / "ros2" / "analysis.mcap")])
    assert result.exit_code == 0, result.output
    assert result.stdout == (ros2_run / "ros2" / "analysis.csv").read_text()


# --- CSV ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (0.0, "0.0"),
        (-0.0, "0.0"),
        (3.0, "3.0"),
        (-2.0, "-2.0"),
        (0.125, "0.125"),
        (1e20, "1e+20"),
        (1.0 / 3.0, "0.333333333"),
        (123456789.0, "123456789.0"),
    ],
)
def test_floats_are_always_written_as_floats(value: float, text: str) -> None:
    """Every float has a point or an exponent, and reads back within 9 significant digits."""
    assert format_float(value) == text
    assert float(text) == pytest.approx(value, rel=1e-9)


def test_all_zero_run_reads_as_floats_in_pandas(tmp_path: Path) -> None:
    """A run where every command is zero still gives float64 columns in pandas."""
    pd = pytest.importorskip("pandas")
    frame = drive_frames(1)[0]
    video = write_video(tmp_path / "still.mp4", [frame] * 6)  # no motion: every row is 0
    out = tmp_path / "run"
    result = analyze(str(video), "-o", str(out), "--no-rrd")
    assert result.exit_code == 0, result.output
    table = pd.read_csv(out / "analysis.csv")
    assert len(table) == 5
    assert set(table["status"]) <= {"no_plane", "no_motion"}
    for column in ("force_x", "force_y", "theta_rad", "translation_m", "rotation_rad"):
        assert (table[column] == 0).all(), column
    for column in FLOAT_COLUMNS:
        assert table[column].dtype == np.float64, column
    assert table["frame"].dtype == np.int64 and table["timestamp_ns"].dtype == np.int64
    exported = runner.invoke(app, ["export", str(out)])
    assert exported.stdout == (out / "analysis.csv").read_text()


# --- Foxglove layouts -----------------------------------------------------------------

DOCS = Path(__file__).resolve().parents[1] / "docs"


def layout_references(layout: dict[str, Any]) -> tuple[set[str], set[str]]:
    """Return the topics and the message paths (topic.field.field) a Foxglove layout uses."""
    topics: set[str] = set()
    paths: set[str] = set()
    for panel_id, config in layout["configById"].items():
        if panel_id.startswith("Image!"):
            mode = config["imageMode"]
            topics.add(mode["imageTopic"])
            topics.update(mode.get("annotations", {}))
        elif panel_id.startswith("Plot!"):
            paths.update(p["value"] for p in config["paths"])
    return topics, paths


def panels_in(node: Any) -> set[str]:
    """Return the panel ids of a layout tree."""
    if isinstance(node, str):
        return {node}
    return panels_in(node["first"]) | panels_in(node["second"])


@pytest.mark.parametrize("name", ["foxglove", "ros2"])
def test_shipped_layouts_use_topics_and_fields_vpcli_writes(name: str, ros2_run: Path) -> None:
    """Every topic and plotted field of the shipped layout exists in a matching analysis."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    file = "foxglove-layout.json" if name == "foxglove" else "foxglove-layout-ros2.json"
    layout = json.loads((DOCS / file).read_text(encoding="utf-8"))
    assert panels_in(layout["layout"]) == set(layout["configById"])
    topics, paths = layout_references(layout)
    mcap_path = ros2_run / name / "analysis.mcap"
    first: dict[str, Any] = {}
    with mcap_path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        written = {c.topic for c in summary.channels.values()}
        for schema, channel, message in reader.iter_messages():
            if channel.topic in first:
                continue
            if channel.message_encoding == "json":
                first[channel.topic] = json.loads(message.data)
            elif channel.message_encoding == "cdr":
                decode = DecoderFactory().decoder_for("cdr", schema)
                assert decode is not None
                first[channel.topic] = decode(message.data)
    assert topics <= written, topics - written
    image_topics = {"/vp/camera/image", "/vp/camera/image/compressed"}
    assert topics & image_topics and "/vp/dominant_plane" in topics
    assert {p.split(".")[-1] for p in paths} >= {"theta_rad"}
    for path in paths:
        topic, *fields = path.split(".")
        value = first[topic]
        for field in fields:
            value = value[field] if isinstance(value, dict) else getattr(value, field)
        assert isinstance(value, float), path


def test_planes_read_back_from_a_ros2_mcap(ros2_run: Path) -> None:
    """The planes of a --ros2 file read back as those of the Foxglove file (for evaluate)."""
    from vpcli.readers import read_plane_images

    ros = list(read_plane_images(ros2_run / "ros2" / "analysis.mcap"))
    fox = list(read_plane_images(ros2_run / "foxglove" / "analysis.mcap"))
    assert [t for t, _ in ros] == [t for t, _ in fox] and len(ros) == 11
    for (_, a), (_, b) in zip(ros, fox, strict=True):
        np.testing.assert_array_equal(a, b)


def test_field_points_are_encoded_as_protobuf_would() -> None:
    from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation

    from vpcli.sinks.mcap_log import point2_field

    rng = np.random.default_rng(3)
    pts = (rng.normal(0.0, 80.0, (600, 2))).astype(np.float32)
    pts[:5] = [[0.0, 0.0], [-0.0, 1.5], [3.25, 0.0], [1e-30, -1e30], [319.5, 239.5]]
    expected = PointsAnnotation(type=PointsAnnotation.Type.LINE_LIST, thickness=1.0)
    expected.outline_color.r = 0.5
    for x, y in pts.tolist():
        expected.points.add(x=x, y=y)
    merged = PointsAnnotation(type=PointsAnnotation.Type.LINE_LIST, thickness=1.0)
    merged.outline_color.r = 0.5
    merged.MergeFromString(point2_field(pts))
    assert merged.SerializeToString() == expected.SerializeToString()
    assert [[p.x, p.y] for p in merged.points] == pts.tolist()
    assert point2_field(pts[:0]) == b""
