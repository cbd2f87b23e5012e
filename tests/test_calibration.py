"""Camera intrinsics from the option, calibration files and MCAP logs written here."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.mcap_fixtures import (
    CalibrationSpec,
    compressed_payload,
    raw_payload,
    scene,
    write_foxglove_json,
    write_foxglove_protobuf,
    write_ros2,
)
from tests.test_fuzz import SECONDS_PER_EXAMPLE, mutate, mutations, time_limit
from vpcli.config import FrameParams, PipelineParams
from vpcli.core.camera import CameraIntrinsics
from vpcli.core.pipeline import Pipeline
from vpcli.errors import UsageError, VpcliError
from vpcli.sources import SourceOptions
from vpcli.sources.calibration import (
    camera_request,
    choose_intrinsics,
    load_calibration_file,
    parse_camera_option,
)
from vpcli.sources.mcap_calibration import LogCalibration, read_log_calibration
from vpcli.sources.mcap_log import McapSource

ROS_YAML = """\
image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [525.5, 0, 319.25, 0, 524.0, 241.75, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.1, -0.2, 0.001, 0.002, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [520, 0, 320, 0, 0, 520, 240, 0, 0, 0, 1, 0]
"""


def payloads(n: int = 4, *, compressed: bool = False) -> list:
    if compressed:
        return [compressed_payload(scene(i), "png") for i in range(n)]
    return [raw_payload(scene(i), "mono8") for i in range(n)]


def log_calibration(path: Path, topic: str | None = None) -> LogCalibration:
    """Open a log as analyze does and read its calibration for the image topic."""
    with McapSource([path], SourceOptions(topic=topic)) as source:
        assert source.info is not None and source.topic is not None
        return read_log_calibration(source.paths, source.info, source.topic)


# --- the option ------------------------------------------------------------------


def test_camera_option_is_bound_to_the_image_size() -> None:
    cal = parse_camera_option("500, 510.5,319.5,239.5")
    intrinsics = cal.for_image(640, 480)
    assert intrinsics == CameraIntrinsics(500.0, 510.5, 319.5, 239.5, 640, 480)
    assert cal.source == "option"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("500,500,320", "--camera must be fx,fy,cx,cy in pixels"),
        ("500,500,320,240,1,2,3", "--camera must be fx,fy,cx,cy in pixels"),
        ("500,500,320,240,-0.1,x", "--camera must be fx,fy,cx,cy in pixels"),
        ("500,500,320,240,nan", "distortion coefficients must be finite numbers"),
        ("500,abc,320,240", "--camera must be fx,fy,cx,cy in pixels"),
        ("", "--camera must be fx,fy,cx,cy in pixels"),
        ("-500,500,320,240", "focal length fx_px must be positive, got -500"),
        ("500,0,320,240", "focal length fy_px must be positive, got 0"),
        ("nan,500,320,240", "fx_px must be a finite number"),
        ("500,500,inf,240", "cx_px must be a finite number"),
    ],
)
def test_camera_option_errors(text: str, message: str) -> None:
    with pytest.raises(UsageError, match=message):
        parse_camera_option(text)


def test_principal_point_outside_the_image_is_an_error() -> None:
    cal = parse_camera_option("1000,1000,960,540")  # a 1920x1080 calibration
    with pytest.raises(UsageError, match=r"principal point \(960, 540\).*640x480 image"):
        cal.for_image(640, 480)


def test_camera_and_calibration_together_are_an_error(tmp_path: Path) -> None:
    path = tmp_path / "cam.yaml"
    path.write_text(ROS_YAML)
    with pytest.raises(UsageError, match="not both"):
        camera_request("1,1,1,1", path)
    assert camera_request(None, None) is None


# --- calibration files ------------------------------------------------------------


def test_ros_yaml_file(tmp_path: Path) -> None:
    path = tmp_path / "camera.yaml"
    path.write_text(ROS_YAML)
    cal = load_calibration_file(path)
    assert (cal.fx_px, cal.fy_px, cal.cx_px, cal.cy_px) == (525.5, 524.0, 319.25, 241.75)
    assert (cal.width_px, cal.height_px, cal.distortion_model) == (640, 480, "plumb_bob")
    assert cal.for_image(640, 480).matrix()[0, 2] == 319.25
    with pytest.raises(
        UsageError, match=r"calibration for 640x480 images, but the images are 320x240"
    ):
        cal.for_image(320, 240)


def test_simple_toml_and_json(tmp_path: Path) -> None:
    toml = tmp_path / "cam.toml"
    toml.write_text("[camera]\nfx_px = 400\nfy_px = 401.5\ncx_px = 159.5\ncy_px = 119.5\n")
    cal = load_calibration_file(toml)
    assert (cal.fx_px, cal.fy_px, cal.width_px) == (400.0, 401.5, None)
    assert cal.for_image(320, 240).size == (320, 240)
    js = tmp_path / "cam.json"
    js.write_text(
        json.dumps(
            {
                "fx_px": 400,
                "fy_px": 400,
                "cx_px": 160,
                "cy_px": 120,
                "width_px": 320,
                "height_px": 240,
            }
        )
    )
    cal = load_calibration_file(js)
    assert (cal.width_px, cal.height_px) == (320, 240)
    with pytest.raises(UsageError, match="320x240 images, but the images are 640x480"):
        cal.for_image(640, 480)


def test_foxglove_calibration_json_file(tmp_path: Path) -> None:
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps({"frame_id": "cam", **CalibrationSpec().foxglove()}))
    cal = load_calibration_file(path)
    assert (cal.fx_px, cal.fy_px, cal.cx_px, cal.cy_px) == (50.0, 52.0, 31.5, 23.5)
    assert (cal.width_px, cal.height_px) == (64, 48)


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("missing.yaml", None, "calibration file not found"),
        ("cam.txt", "x", "must end in .yaml/.yml"),
        ("bad.yaml", "image_width: [1,\n", "is not valid YAML"),
        ("list.yaml", "- 1\n- 2\n", "is not a ROS camera_info YAML file"),
        ("nok.yaml", "image_width: 640\nimage_height: 480\n", "missing camera_matrix"),
        (
            "short.yaml",
            ROS_YAML.replace("0, 0, 1]\ndistortion", "0]\ndistortion"),
            "camera_matrix must have a data list of 9 numbers",
        ),
        ("text.yaml", ROS_YAML.replace("525.5", "abc"), "camera_matrix data must be a number"),
        ("neg.yaml", ROS_YAML.replace("525.5", "-525.5"), "focal length fx_px must be positive"),
        (
            "zero.yaml",
            ROS_YAML.replace("image_width: 640", "image_width: 0"),
            "image_width must be a positive integer",
        ),
        ("bad.toml", "fx_px = \n", "is not valid TOML"),
        ("typo.toml", "fx = 1\n", "unknown key 'fx'"),
        ("few.toml", "fx_px = 1.0\nfy_px = 1.0\n", "missing cx_px, cy_px"),
        ("str.toml", 'fx_px = "500"\nfy_px = 1\ncx_px = 1\ncy_px = 1\n', "fx_px must be a number"),
        (
            "half.toml",
            "fx_px = 1\nfy_px = 1\ncx_px = 1\ncy_px = 1\nwidth_px = 64\n",
            "both width_px and height_px",
        ),
        ("bad.json", "{", "is not valid JSON"),
        ("k.json", '{"K": [1, 2], "width": 4, "height": 4}', "K must be a list of 9 numbers"),
    ],
)
def test_calibration_file_errors(tmp_path: Path, name: str, text: str | None, message: str) -> None:
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    with pytest.raises(UsageError, match=message):
        load_calibration_file(path)


# --- MCAP logs ------------------------------------------------------------------------


def test_ros2_camera_info_matched_by_frame_id(tmp_path: Path) -> None:
    spec = CalibrationSpec(topic="/calib/left", frame_id="camera")  # another namespace
    path = write_ros2(tmp_path / "a.mcap", payloads(), calibrations=[spec])
    found = log_calibration(path)
    assert found.calibration is not None, found.note
    cal = found.calibration
    assert (cal.fx_px, cal.fy_px, cal.cx_px, cal.cy_px) == (50.0, 52.0, 31.5, 23.5)
    assert (cal.width_px, cal.height_px) == (64, 48)
    assert cal.source == "mcap:/calib/left"
    assert "frame_id" in found.note


@pytest.mark.parametrize("writer", [write_foxglove_protobuf, write_foxglove_json])
def test_foxglove_camera_calibration(tmp_path: Path, writer: object) -> None:
    spec = CalibrationSpec(topic="/camera/calibration", fx_px=61.0)
    path = writer(tmp_path / "f.mcap", payloads(), calibrations=[spec])  # type: ignore[operator]
    found = log_calibration(path)
    assert found.calibration is not None, found.note
    assert found.calibration.fx_px == 61.0
    assert found.calibration.source == "mcap:/camera/calibration"


def test_namespace_match_without_frame_ids(tmp_path: Path) -> None:
    specs = [
        CalibrationSpec(topic="/cam/camera_info", frame_id="", fx_px=40.0),
        CalibrationSpec(topic="/cam/color/camera_info", frame_id="", fx_px=45.0),
        CalibrationSpec(topic="/other/camera_info", frame_id="", fx_px=99.0),
    ]
    path = write_ros2(
        tmp_path / "n.mcap",
        payloads(compressed=True),
        topic="/cam/color/image_raw/compressed",
        frame_id="",
        calibrations=specs,
    )
    found = log_calibration(path)
    assert found.calibration is not None and found.calibration.fx_px == 45.0  # deepest
    assert "namespace" in found.note


def test_frame_id_beats_namespace_and_a_conflict_excludes(tmp_path: Path) -> None:
    specs = [
        CalibrationSpec(topic="/left/camera_info", frame_id="left_optical", fx_px=40.0),
        CalibrationSpec(topic="/right/camera_info", frame_id="right_optical", fx_px=41.0),
    ]
    path = write_ros2(
        tmp_path / "s.mcap",
        payloads(),
        topic="/left/image",
        frame_id="right_optical",
        calibrations=specs,
    )
    found = log_calibration(path)
    assert found.calibration is not None and found.calibration.fx_px == 41.0
    path = write_ros2(
        tmp_path / "c.mcap", payloads(), topic="/left/image", frame_id="mid", calibrations=specs
    )
    found = log_calibration(path)
    assert found.calibration is None
    assert "frame_id 'left_optical', images 'mid'" in found.note


def test_log_without_calibration(tmp_path: Path) -> None:
    found = log_calibration(write_ros2(tmp_path / "none.mcap", payloads()))
    assert found.calibration is None
    assert "no calibration topic" in found.note


def test_uncalibrated_camera_info_is_ignored(tmp_path: Path) -> None:
    spec = CalibrationSpec(fx_px=0.0, fy_px=0.0, cx_px=0.0, cy_px=0.0)
    found = log_calibration(write_ros2(tmp_path / "u.mcap", payloads(), calibrations=[spec]))
    assert found.calibration is None
    assert "zero focal lengths" in found.note


def test_binning_and_roi_are_applied(tmp_path: Path) -> None:
    # calibrated at 128x96; the images are the ROI (0, 0, 128, 96) binned by 2: 64x48
    spec = CalibrationSpec(
        width=256,
        height=192,
        fx_px=200.0,
        fy_px=200.0,
        cx_px=100.0,
        cy_px=60.0,
        roi=(20, 10, 128, 96),
        binning=(2, 2),
    )
    found = log_calibration(write_ros2(tmp_path / "b.mcap", payloads(), calibrations=[spec]))
    cal = found.calibration
    assert cal is not None
    assert (cal.width_px, cal.height_px) == (64, 48)
    assert cal.fx_px == pytest.approx(100.0)
    assert cal.cx_px == pytest.approx((100.0 - 20 + 0.5) / 2 - 0.5)
    assert cal.cy_px == pytest.approx((60.0 - 10 + 0.5) / 2 - 0.5)


def test_rectified_topic_uses_the_projection_matrix(tmp_path: Path) -> None:
    p = (48.0, 0.0, 32.0, 0.0, 0.0, 49.0, 24.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    spec = CalibrationSpec(topic="/camera/camera_info", p=p)
    rect = write_ros2(
        tmp_path / "r.mcap", payloads(), topic="/camera/image_rect", calibrations=[spec]
    )
    cal = log_calibration(rect).calibration
    assert cal is not None and (cal.fx_px, cal.fy_px, cal.cx_px, cal.cy_px) == (48, 49, 32, 24)
    raw = write_ros2(
        tmp_path / "w.mcap", payloads(), topic="/camera/image_raw", calibrations=[spec]
    )
    cal = log_calibration(raw).calibration
    assert cal is not None and cal.fx_px == 50.0


def test_differing_tied_calibrations_warn(tmp_path: Path) -> None:
    specs = [
        CalibrationSpec(topic="/camera/a_info", fx_px=40.0),
        CalibrationSpec(topic="/camera/b_info", fx_px=41.0),
    ]
    found = log_calibration(write_ros2(tmp_path / "t.mcap", payloads(), calibrations=specs))
    assert found.calibration is not None and found.calibration.fx_px == 40.0
    assert any("match /camera/image equally and differ" in w for w in found.warnings)


def test_choose_intrinsics_prefers_the_user_and_skips_a_misfit_log() -> None:
    user = parse_camera_option("50,50,31.5,23.5")
    logged = load_like_log(60.0, 64, 48)
    choice = choose_intrinsics(user, logged, "", (64, 48))
    assert choice.intrinsics is not None and choice.intrinsics.fx_px == 50.0
    assert choice.record["source"] == "option" and choice.record["overrides"] == logged.origin
    misfit = load_like_log(60.0, 128, 96)
    choice = choose_intrinsics(None, misfit, "", (64, 48))
    assert choice.intrinsics is None
    assert "128x96 images, but the images are 64x48" in choice.record["reason"]
    assert choice.warnings
    choice = choose_intrinsics(None, None, "the log has no calibration topic", (64, 48))
    assert choice.record == {"source": "none", "reason": "the log has no calibration topic"}


def load_like_log(fx: float, width: int, height: int):  # type: ignore[no-untyped-def]
    from vpcli.sources.calibration import Calibration

    return Calibration(
        fx,
        fx,
        width / 2 - 0.5,
        height / 2 - 0.5,
        width,
        height,
        source="mcap:/c",
        origin="/c (sensor_msgs/msg/CameraInfo)",
    )


# --- the pipeline ----------------------------------------------------------------------


def test_pipeline_stores_the_processed_intrinsics() -> None:
    cam = CameraIntrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    params = PipelineParams(frames=FrameParams(scale=0.5, roi_px=(0, 240, 640, 240)))
    pipeline = Pipeline(params, intrinsics=cam)
    assert pipeline.intrinsics == cam.cropped((0, 240, 640, 240)).resized(320, 120)
    assert pipeline.intrinsics is not None and pipeline.intrinsics.cy_px == pytest.approx(
        -0.5
    )  # the top edge
    assert Pipeline(params).intrinsics is None


def test_truncated_log_still_gives_its_calibration(tmp_path: Path) -> None:
    from tests.mcap_fixtures import truncate

    spec = CalibrationSpec(fx_px=47.0)
    full = write_ros2(tmp_path / "t.mcap", payloads(12), calibrations=[spec], chunk_size=2048)
    cut = truncate(full, 0.6)
    found = log_calibration(cut)
    assert found.calibration is not None and found.calibration.fx_px == 47.0


def test_split_log_calibration_in_the_first_part(tmp_path: Path) -> None:
    first = write_ros2(tmp_path / "p_0.mcap", payloads(2), calibrations=[CalibrationSpec()])
    second = write_ros2(
        tmp_path / "p_1.mcap",
        payloads(2),
        log_times_ns=[1_800_000_000_000_000_000 + i for i in range(2)],
    )
    with McapSource([second, first], SourceOptions()) as source:
        assert source.info is not None and source.topic is not None
        found = read_log_calibration(source.paths, source.info, source.topic)
    assert found.calibration is not None and found.calibration.fx_px == 50.0


@pytest.mark.parametrize(
    ("data", "note"),
    [
        (b"{not json", "no readable message"),
        (json.dumps({"frame_id": "camera", "K": [1.0, 2.0]}).encode(), "K must be a list of 9"),
        (json.dumps({"frame_id": "camera", "K": "abc"}).encode(), "K must be a list of 9"),
        (json.dumps([1, 2, 3]).encode(), "is not a JSON object"),
        (
            json.dumps({"frame_id": "camera", "K": [1] * 9, "width": -4, "height": 4}).encode(),
            "width must be a positive integer",
        ),
    ],
)
def test_broken_calibration_messages_are_skipped(tmp_path: Path, data: bytes, note: str) -> None:
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import Writer

    from tests.mcap_fixtures import FOXGLOVE_RAW_JSON_SCHEMA

    path = tmp_path / "broken.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        image_schema = w.register_schema(
            "foxglove.RawImage",
            SchemaEncoding.JSONSchema,
            json.dumps(FOXGLOVE_RAW_JSON_SCHEMA).encode(),
        )
        cal_schema = w.register_schema(
            "foxglove.CameraCalibration", SchemaEncoding.JSONSchema, b"{}"
        )
        image = w.register_channel("/camera/image", MessageEncoding.JSON, image_schema)
        cal = w.register_channel("/camera/calibration", MessageEncoding.JSON, cal_schema)
        p = payloads(1)[0]
        doc = {
            "timestamp": {"sec": 1, "nsec": 0},
            "frame_id": "camera",
            "width": p.width,
            "height": p.height,
            "encoding": p.encoding,
            "step": p.step,
            "data": "",
        }
        w.add_message(cal, log_time=1, publish_time=1, data=data)
        w.add_message(image, log_time=2, publish_time=2, data=json.dumps(doc).encode())
        w.finish()
    found = log_calibration(path)
    assert found.calibration is None
    assert note in found.note


def test_camera_info_of_another_shape_is_skipped(tmp_path: Path) -> None:
    from mcap_ros2.writer import Writer as Ros2Writer

    from tests.mcap_fixtures import ROS2_IMAGE_MSGDEF

    path = tmp_path / "shape.mcap"
    with path.open("wb") as f:
        w = Ros2Writer(f)
        odd = w.register_msgdef("sensor_msgs/msg/CameraInfo", "float64[9] k\n")  # no width
        image = w.register_msgdef("sensor_msgs/msg/Image", ROS2_IMAGE_MSGDEF)
        p = payloads(1)[0]
        header = {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": "camera"}
        w.write_message("/camera/camera_info", odd, {"k": [1.0] * 9}, log_time=1)
        msg = {
            "header": header,
            "height": p.height,
            "width": p.width,
            "encoding": p.encoding,
            "is_bigendian": 0,
            "step": p.step,
            "data": p.data,
        }
        w.write_message("/camera/image", image, msg, log_time=2)
        w.finish()
    found = log_calibration(path)
    assert found.calibration is None
    assert "not a usable calibration" in found.note


@functools.cache
def _calibrated_log_bytes() -> bytes:
    """A small ROS 2 log with a CameraInfo topic, to mutate."""
    import tempfile

    root = Path(tempfile.mkdtemp(prefix="vpcli-fuzz-cal-"))
    path = write_ros2(
        root / "c.mcap", payloads(3), calibrations=[CalibrationSpec()], chunk_size=1024
    )
    return path.read_bytes()


@settings(
    max_examples=100,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=True,
)
@given(edits=mutations, cut=st.none() | st.floats(0.0, 1.0))
def test_mutated_calibrated_logs_raise_only_vpcli_errors(
    edits: list[tuple[float, bytes]], cut: float | None, tmp_path: Path
) -> None:
    path = tmp_path / "fuzz.mcap"
    path.write_bytes(mutate(_calibrated_log_bytes(), edits, cut))
    with time_limit(SECONDS_PER_EXAMPLE):
        try:
            with McapSource([path], SourceOptions()) as source:
                assert source.info is not None and source.topic is not None
                found = read_log_calibration(source.paths, source.info, source.topic)
        except VpcliError:
            return
    assert found.calibration is None or found.calibration.fx_px > 0


@pytest.mark.parametrize(
    ("size", "scale", "roi"),
    [
        ((640, 480), 0.5, None),
        ((640, 480), 0.5, (0, 240, 640, 240)),
        ((256, 96), 0.5, None),  # narrow: the pipeline raises the scale to keep 160 px
        ((961, 541), 0.37, (3, 5, 901, 500)),
        ((320, 240), 1.0, None),
    ],
)
def test_processed_intrinsics_fit_the_prepared_frame(
    size: tuple[int, int], scale: float, roi: tuple[int, int, int, int] | None
) -> None:
    w, h = size
    cam = CameraIntrinsics(w * 0.9, w * 0.9, (w - 1) / 2, (h - 1) / 2, w, h)
    pipeline = Pipeline(PipelineParams(frames=FrameParams(scale=scale, roi_px=roi)), intrinsics=cam)
    prepared = pipeline.prepare(np.zeros((h, w), np.uint8))
    assert pipeline.intrinsics is not None
    assert pipeline.intrinsics.size == (prepared.shape[1], prepared.shape[0])
    sx = prepared.shape[1] / (roi[2] if roi else w)
    assert pipeline.intrinsics.fx_px == pytest.approx(cam.fx_px * sx)
