"""Lens distortion: read with the intrinsics, removed from the frames, undone in scoring."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from tests.mcap_fixtures import (
    CalibrationSpec,
    raw_payload,
    scene,
    write_foxglove_json,
    write_foxglove_protobuf,
    write_ros2,
)
from vpcli.cli import app
from vpcli.config import CameraParams, FrameParams, PipelineParams
from vpcli.core.camera import CameraIntrinsics
from vpcli.core.metrics import score_frame
from vpcli.core.pipeline import Pipeline
from vpcli.core.rectify import Rectifier
from vpcli.errors import UsageError
from vpcli.readers import read_metadata, read_plane_images
from vpcli.sim.maps import Pose, load_map
from vpcli.sim.render import Renderer, camera_intrinsics
from vpcli.sources import SourceOptions
from vpcli.sources.calibration import load_calibration_file, parse_camera_option
from vpcli.sources.mcap_calibration import read_log_calibration
from vpcli.sources.mcap_log import McapSource

ROOT = Path(__file__).resolve().parents[1]
ROOM_MAP = ROOT / "sample_data" / "maps" / "room.png"
K1 = -0.08
"""Barrel distortion of the rendered wide-angle camera (focal 150 px at 320x240)."""

runner = CliRunner()


def wide_camera(k1: float = K1) -> CameraParams:
    """A low wide-angle camera, as on a small indoor robot."""
    return CameraParams(height_m=0.25, pitch_deg=15.0, focal_px=150.0, distortion_k1=k1)


def render(camera: CameraParams, poses: list[Pose]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Render gray frames and floor masks of the sample room with this camera."""
    env = replace(load_map(ROOM_MAP), camera=camera)
    renderer = Renderer(env)
    frames = [renderer.render(p) for p in poses]
    return [f.image for f in frames], [f.floor_mask for f in frames]


def drive(n: int = 2) -> list[Pose]:
    """Poses driving straight into the room's open floor, 4 cm a frame."""
    return [Pose(1.2 + 0.04 * i * np.cos(0.6), 1.2 + 0.04 * i * np.sin(0.6), 0.6) for i in range(n)]


# --- reading the coefficients -------------------------------------------------------


def test_camera_option_takes_the_coefficients_after_the_matrix() -> None:
    cal = parse_camera_option("150,150,159.5,119.5,-0.08")
    assert cal.distortion == (-0.08, 0.0, 0.0, 0.0)
    assert cal.distortion_model == "plumb_bob"
    intrinsics = cal.for_image(320, 240)
    assert intrinsics.distortion == (-0.08, 0.0, 0.0, 0.0) and intrinsics.has_distortion
    full = parse_camera_option("150,150,159.5,119.5,-0.1,0.02,0.001,0.002,0.003")
    assert full.distortion == (-0.1, 0.02, 0.001, 0.002, 0.003)
    assert parse_camera_option("150,150,159.5,119.5").distortion == ()


def test_files_give_their_coefficients(tmp_path: Path) -> None:
    yaml = tmp_path / "cam.yaml"
    yaml.write_text(
        "image_width: 320\nimage_height: 240\n"
        "camera_matrix: {rows: 3, cols: 3, data: [150, 0, 159.5, 0, 150, 119.5, 0, 0, 1]}\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients: {rows: 1, cols: 5, data: [-0.12, 0.01, 0, 0, 0]}\n"
    )
    assert load_calibration_file(yaml).distortion == (-0.12, 0.01, 0.0, 0.0, 0.0)
    toml = tmp_path / "cam.toml"
    toml.write_text(
        "[camera]\nfx_px = 150\nfy_px = 150\ncx_px = 159.5\ncy_px = 119.5\n"
        'distortion = [0.1, 0.02, 0.0, 0.01]\ndistortion_model = "equidistant"\n'
    )
    cal = load_calibration_file(toml)
    assert cal.distortion == (0.1, 0.02, 0.0, 0.01) and cal.distortion_model == "equidistant"
    assert cal.for_image(320, 240).fisheye
    fox = tmp_path / "cal.json"
    fox.write_text(json.dumps(CalibrationSpec(d=(-0.2, 0.03, 0.0, 0.0, 0.0)).foxglove()))
    assert load_calibration_file(fox).distortion == (-0.2, 0.03, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('distortion = [0.1, 0.2, 0.3]\ndistortion_model = "plumb_bob"', "takes 4, 5, 8, 12 or 14"),
        ('distortion = [0.1, 0.2, 0.3]\ndistortion_model = "equidistant"', "takes 4 coeff"),
        ('distortion = [0.1, 0, 0, 0]\ndistortion_model = "kannala"', "'kannala' is not sup"),
        ('distortion = "0.1"', "distortion must be a list of numbers"),
        ('distortion = [0.1, "x", 0, 0]', "distortion must be a number"),
    ],
)
def test_bad_coefficients_are_one_clear_error(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "cam.toml"
    path.write_text(f"fx_px = 150\nfy_px = 150\ncx_px = 159.5\ncy_px = 119.5\n{text}\n")
    with pytest.raises(UsageError, match=message):
        load_calibration_file(path)


def test_zero_coefficients_of_any_model_are_a_pinhole() -> None:
    cal = parse_camera_option("150,150,159.5,119.5,0,0,0,0")
    assert not cal.for_image(320, 240).has_distortion
    pipeline = Pipeline(PipelineParams(), intrinsics=cal.for_image(320, 240))
    assert pipeline.rectifier is None


@pytest.mark.parametrize("writer", [write_ros2, write_foxglove_protobuf, write_foxglove_json])
def test_logs_give_their_coefficients(tmp_path: Path, writer: object) -> None:
    d = (-0.25, 0.05, 0.001, -0.002, 0.0)
    spec = CalibrationSpec(topic="/camera/camera_info", d=d)
    payloads = [raw_payload(scene(i), "mono8") for i in range(3)]
    path = writer(tmp_path / "a.mcap", payloads, calibrations=[spec])  # type: ignore[operator]
    with McapSource([path], SourceOptions()) as source:
        assert source.info is not None and source.topic is not None
        found = read_log_calibration(source.paths, source.info, source.topic)
    assert found.calibration is not None, found.note
    assert found.calibration.distortion == pytest.approx(d)


def test_a_log_distortion_vpcli_cannot_apply_keeps_its_matrix_and_warns(tmp_path: Path) -> None:
    spec = CalibrationSpec(topic="/camera/camera_info", d=(0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    payloads = [raw_payload(scene(i), "mono8") for i in range(3)]
    path = write_ros2(tmp_path / "k.mcap", payloads, calibrations=[spec])
    with McapSource([path], SourceOptions()) as source:
        assert source.info is not None and source.topic is not None
        found = read_log_calibration(source.paths, source.info, source.topic)
    assert found.calibration is not None and found.calibration.fx_px == 50.0
    assert found.calibration.distortion == ()
    assert any("takes 4, 5, 8, 12 or 14 coefficients" in w for w in found.warnings)
    assert any("the frames are not rectified" in w for w in found.warnings)


def test_rectified_image_topic_has_no_distortion_left(tmp_path: Path) -> None:
    spec = CalibrationSpec(topic="/camera/camera_info", d=(-0.25, 0.05, 0.0, 0.0, 0.0))
    payloads = [raw_payload(scene(i), "mono8") for i in range(3)]
    path = write_ros2(
        tmp_path / "r.mcap", payloads, topic="/camera/image_rect", calibrations=[spec]
    )
    with McapSource([path], SourceOptions()) as source:
        assert source.info is not None and source.topic is not None
        found = read_log_calibration(source.paths, source.info, source.topic)
    assert found.calibration is not None and found.calibration.distortion == ()


# --- the rectifier -----------------------------------------------------------------------


def test_rectified_frame_is_the_pinhole_frame() -> None:
    pose = drive(1)
    (bent,), (bent_mask,) = render(wide_camera(), pose)
    (pin,), (pin_mask,) = render(wide_camera(0.0), pose)
    rect = Rectifier(camera_intrinsics(wide_camera()))
    assert rect.invalid_share == 0.0  # barrel: the rectified view lies inside the frame
    out = rect.apply(bent)
    raw_error = np.abs(bent.astype(float) - pin).mean()
    rect_error = np.abs(out.astype(float) - pin).mean()
    assert rect_error < 0.3 * raw_error, (rect_error, raw_error)
    mask = rect.apply_mask(bent_mask)
    iou = score_frame(mask, pin_mask, frame_index=0, timestamp_ns=0).iou
    raw_iou = score_frame(bent_mask, pin_mask, frame_index=0, timestamp_ns=0).iou
    assert iou > 0.98 and iou > raw_iou


def test_rectified_floor_moves_by_a_homography() -> None:
    """Through the bent lens no homography explains the floor's flow; rectified, one does."""
    images, masks = render(wide_camera(), drive(2))
    rect = Rectifier(camera_intrinsics(wide_camera()))

    def floor_residual(a: np.ndarray, b: np.ndarray, floor: np.ndarray) -> float:
        dis = cv2.DISOpticalFlow.create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        flow = dis.calc(a, b, None)
        ys, xs = np.nonzero(cv2.erode(floor, np.ones((9, 9), np.uint8)) > 0)
        keep = slice(None, None, 7)
        src = np.stack([xs, ys], axis=1)[keep].astype(np.float32)
        dst = src + flow[ys[keep], xs[keep]]
        h, _ = cv2.findHomography(src, dst, cv2.LMEDS)
        mapped = cv2.perspectiveTransform(src[None], h)[0]
        return float(np.median(np.hypot(*(mapped - dst).T)))

    bent = floor_residual(images[0], images[1], masks[0])
    fixed = floor_residual(rect.apply(images[0]), rect.apply(images[1]), rect.apply_mask(masks[0]))
    assert fixed < 0.6 * bent, (fixed, bent)


def test_fisheye_model_rectifies() -> None:
    k = CameraIntrinsics(150, 150, 159.5, 119.5, 320, 240, (0.05, 0.01, 0.0, 0.0), "equidistant")
    rect = Rectifier(k)
    image = np.tile(np.arange(320, dtype=np.uint8), (240, 1))
    out = rect.apply(image)
    assert out.shape == image.shape and not np.array_equal(out, image)
    assert abs(int(out[120, 160]) - int(image[120, 160])) <= 1  # the centre stays


@pytest.mark.parametrize("distortion", [(-1.5, 0.0, 0.0, 0.0), (3.0, 0.0, 0.0, 0.0)])
def test_coefficients_no_lens_has_are_an_error(distortion: tuple[float, ...]) -> None:
    k = CameraIntrinsics(150, 150, 159.5, 119.5, 320, 240, distortion, "plumb_bob")
    with pytest.raises(UsageError, match=r"leave \d+% of the rectified image without a source"):
        Rectifier(k)


def test_corners_where_the_lens_model_folds_back_have_no_texture() -> None:
    """A calibration's polynomial may fold back in the corners: those pixels are flat."""
    k = CameraIntrinsics(300, 300, 319.5, 239.5, 640, 480, (-0.3, 0.0, 0.0, 0.0), "plumb_bob")
    rect = Rectifier(k)
    assert 0.05 < rect.invalid_share < 0.2
    rng = np.random.default_rng(0)
    out = rect.apply(rng.integers(0, 256, (480, 640), dtype=np.uint8))
    corner, centre = out[:40, :40], out[220:260, 300:340]
    assert corner.std() == 0.0 and centre.std() > 30.0


def test_pipeline_rectifies_and_keeps_the_pinhole_intrinsics() -> None:
    intrinsics = camera_intrinsics(wide_camera())
    pipeline = Pipeline(PipelineParams(), intrinsics=intrinsics)
    assert pipeline.rectifier is not None
    assert pipeline.intrinsics is not None and not pipeline.intrinsics.has_distortion
    assert pipeline.intrinsics.size == (240, 180)  # 320x240 raised to the 240 px minimum width
    (image,), _ = render(wide_camera(), drive(1))
    prepared = pipeline.prepare(image)
    plain = Pipeline(PipelineParams(), intrinsics=intrinsics.undistorted()).prepare(image)
    assert prepared.shape == plain.shape and not np.array_equal(prepared, plain)
    off = PipelineParams(frames=FrameParams(rectify=False))
    assert Pipeline(off, intrinsics=intrinsics).rectifier is None


# --- analyze and evaluate --------------------------------------------------------------


def test_evaluate_rectifies_the_truth_of_a_rectified_run(tmp_path: Path) -> None:
    sim = tmp_path / "sim"
    camera_set = [
        *("--camera-height", "0.25", "--camera-pitch-deg", "15", "--focal-px", "150"),
        *("--set", f"camera.distortion_k1={K1}"),
    ]
    args = ["simulate", str(ROOM_MAP), "--steps", "8", "--out", str(sim), "--no-rrd", *camera_set]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    an, pin = tmp_path / "an", tmp_path / "pinhole"
    camera = f"150,150,159.5,119.5,{K1}"
    args = ["analyze", str(sim / "camera.mp4"), "--camera", camera, "--layers", "--no-rrd"]
    # at 160x120, where the bent border of the truth weighs enough to show in the score
    args += ["--set", "frames.min_width_px=160"]
    result = runner.invoke(app, [*args, "-o", str(an)])
    assert result.exit_code == 0, result.output
    assert "plumb_bob distortion -0.08,0,0,0, rectified" in result.output
    summary = json.loads((an / "summary.json").read_text())
    assert summary["intrinsics"]["distortion"] == [K1, 0.0, 0.0, 0.0]
    assert summary["intrinsics"]["rectified"] is True
    record = json.loads(read_metadata(an / "analysis.mcap")["rectification_json"])
    rect = Rectifier.from_record(record)
    assert rect.intrinsics.size == (160, 120)

    result = runner.invoke(app, ["evaluate", str(an), "--truth", str(sim / "masks"), "--json"])
    assert result.exit_code == 0, result.output
    reported = json.loads(result.stdout)["summary"]["mean_iou"]
    masks = sorted((sim / "masks").glob("*.png"))
    rectified, raw = [], []
    for t, plane in read_plane_images(an / "analysis.mcap"):
        frame = round(t / 1e8 * 1.0)  # 10 Hz simulator clock
        truth = cv2.imread(str(masks[frame]), cv2.IMREAD_GRAYSCALE)
        rectified.append(
            score_frame(plane, rect.apply_mask(truth), frame_index=0, timestamp_ns=0).iou
        )
        raw.append(score_frame(plane, truth, frame_index=0, timestamp_ns=0).iou)
    assert reported == pytest.approx(float(np.mean(rectified)), abs=1e-6)
    # it made a difference, frame by frame (a frame without a plane scores 0 either way)
    assert max(abs(r - w) for r, w in zip(rectified, raw, strict=True)) > 1e-3

    # Switched off: the coefficients are recorded, not applied, and evaluate scores as is.
    off = tmp_path / "off"
    result = runner.invoke(app, [*args, "--set", "frames.rectify=false", "-o", str(off)])
    assert result.exit_code == 0, result.output
    assert "not rectified (frames.rectify = false)" in result.output
    summary = json.loads((off / "summary.json").read_text())
    assert summary["intrinsics"]["rectified"] is False
    assert "rectification_json" not in read_metadata(off / "analysis.mcap")

    # The same log with the pinhole K alone: the bent floor's normal is not the ground's.
    result = runner.invoke(app, [*args[:3], "150,150,159.5,119.5", *args[4:], "-o", str(pin)])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["evaluate", str(pin), "--truth", str(sim / "masks"), "--json"])
    assert result.exit_code == 0, result.output
    pinhole = json.loads(result.stdout)["summary"]["mean_iou"]
    # The simulator's clip is not the same bits from run to run: its H.264 encoding (libx264
    # through PyAV, one thread) varies between runs, while the rendered
    # frames, masks and trajectory do not (2026-12-24). Over 21 runs of this test the rectified
    # run scored 0.68 to 0.97 and the pinhole one 0.24 to 0.49, at least 0.29 below it: the
    # bound was 0.8, set on one encoding.
    assert reported > 0.6 and pinhole < reported - 0.2, (reported, pinhole)
