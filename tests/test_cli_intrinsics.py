"""vpcli analyze with camera intrinsics: options, files, MCAP logs, errors and outputs."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.mcap_fixtures import CalibrationSpec, raw_payload, scene, write_ros2
from vpcli.cli import app
from vpcli.core.control import STOP
from vpcli.core.records import FrameResult, Status
from vpcli.readers import read_control_rows
from vpcli.sinks.control_series import COLUMNS
from vpcli.sinks.csv_table import ControlCsvWriter, format_row
from vpcli.sinks.mcap_log import McapSink

runner = CliRunner()

YAML_640 = """\
image_width: 640
image_height: 480
camera_matrix:
  rows: 3
  cols: 3
  data: [500, 0, 319.5, 0, 500, 239.5, 0, 0, 1]
distortion_model: plumb_bob
"""

NEW_COLUMNS = ("ground_normal_x", "ground_normal_y", "ground_normal_z", "camera_pitch_rad")


def analyze(*args: str):  # type: ignore[no-untyped-def]
    return runner.invoke(app, ["analyze", *args])


def summary_of(out: Path) -> dict:  # type: ignore[type-arg]
    return json.loads((out / "summary.json").read_text())


def error_lines(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith("vpcli: error:")]


def test_camera_option_is_recorded_and_printed(drive_video: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = analyze(
        str(drive_video), "-o", str(out), "--no-rrd", "--camera", "300,301,159.5,119.5"
    )
    assert result.exit_code == 0, result.output
    record = summary_of(out)["intrinsics"]
    assert record == {
        "source": "option",
        "origin": "--camera",
        "fx_px": 300.0,
        "fy_px": 301.0,
        "cx_px": 159.5,
        "cy_px": 119.5,
        "width_px": 320,
        "height_px": 240,
    }
    assert "intrinsics       fx 300 fy 301 cx 159.5 cy 119.5 px for 320x240 images" in result.output


def test_without_intrinsics_the_run_says_so(drive_video: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = analyze(str(drive_video), "-o", str(out), "--no-rrd")
    assert result.exit_code == 0, result.output
    assert summary_of(out)["intrinsics"] == {
        "source": "none",
        "reason": "no --camera or --calibration given",
    }
    assert "intrinsics       none (no --camera or --calibration given)" in result.output
    with (out / "analysis.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == COLUMNS and COLUMNS[-4:] == NEW_COLUMNS
    assert all(r[c] == "" for r in rows for c in NEW_COLUMNS)
    mcap_rows = read_control_rows(out / "analysis.mcap")
    assert all(r[c] is None for r in mcap_rows for c in NEW_COLUMNS)
    exported = runner.invoke(app, ["export", str(out)])
    assert exported.exit_code == 0 and exported.stdout == (out / "analysis.csv").read_text()


def test_calibration_files(drive_video: Path, tmp_path: Path) -> None:
    toml = tmp_path / "cam.toml"
    toml.write_text("fx_px = 280.0\nfy_px = 280.0\ncx_px = 160.0\ncy_px = 120.0\n")
    out = tmp_path / "run"
    result = analyze(str(drive_video), "-o", str(out), "--no-rrd", "--calibration", str(toml))
    assert result.exit_code == 0, result.output
    record = summary_of(out)["intrinsics"]
    assert record["source"] == "file" and record["fx_px"] == 280.0
    assert str(toml) in record["origin"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--camera", "300,300,160"], "--camera must be fx,fy,cx,cy in pixels"),
        (["--camera", "300,x,160,120"], "--camera must be fx,fy,cx,cy in pixels"),
        (["--camera", "-300,300,160,120"], "focal length fx_px must be positive, got -300"),
        (["--camera", "300,0,160,120"], "focal length fy_px must be positive, got 0"),
        (["--camera", "1000,1000,960,540"], "principal point (960, 540) lies outside the 320x240"),
        (
            ["--calibration", "{yaml}"],
            "is a calibration for 640x480 images, but the images are 320x240",
        ),
        (["--calibration", "{missing}"], "calibration file not found"),
        (
            ["--calibration", "{yaml}", "--camera", "1,1,1,1"],
            "give --camera or --calibration, not both",
        ),
    ],
)
def test_bad_intrinsics_are_one_usage_error_and_lose_nothing(
    drive_video: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    yaml_file = tmp_path / "cam640.yaml"
    yaml_file.write_text(YAML_640)
    subst = {"{yaml}": str(yaml_file), "{missing}": str(tmp_path / "nope.yaml")}
    out = tmp_path / "run"
    assert analyze(str(drive_video), "-o", str(out), "--no-rrd").exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    result = analyze(str(drive_video), "-o", str(out), "--force", *[subst.get(a, a) for a in args])
    assert result.exit_code == 2, result.output
    lines = error_lines(result.output)
    assert len(lines) == 1 and message in lines[0], result.output
    assert "Traceback" not in result.output
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the old run is intact


def _log(tmp_path: Path, specs: list[CalibrationSpec], name: str = "log.mcap") -> Path:
    payloads = [raw_payload(scene(i), "mono8") for i in range(6)]
    return write_ros2(tmp_path / name, payloads, calibrations=specs)


def test_log_calibration_is_used(tmp_path: Path) -> None:
    log = _log(tmp_path, [CalibrationSpec()])
    out = tmp_path / "run"
    result = analyze(str(log), "-o", str(out), "--no-rrd", "--scale", "1")
    assert result.exit_code == 0, result.output
    record = summary_of(out)["intrinsics"]
    assert record["source"] == "mcap:/camera/camera_info"
    assert (record["fx_px"], record["fy_px"], record["cx_px"], record["cy_px"]) == (
        50,
        52,
        31.5,
        23.5,
    )
    assert "from /camera/camera_info (sensor_msgs/msg/CameraInfo)" in result.output


def test_option_overrides_the_log(tmp_path: Path) -> None:
    log = _log(tmp_path, [CalibrationSpec()])
    out = tmp_path / "run"
    result = analyze(
        str(log), "-o", str(out), "--no-rrd", "--scale", "1", "--camera", "40,40,32,24"
    )
    assert result.exit_code == 0, result.output
    summary = summary_of(out)
    assert summary["intrinsics"]["source"] == "option"
    assert summary["intrinsics"]["overrides"] == "/camera/camera_info (sensor_msgs/msg/CameraInfo)"
    assert any("overrides the log's calibration" in w for w in summary["warnings"])


def test_log_without_or_with_a_misfit_calibration_proceeds(tmp_path: Path) -> None:
    out = tmp_path / "none"
    result = analyze(
        str(_log(tmp_path, [], "plain.mcap")), "-o", str(out), "--no-rrd", "--scale", "1"
    )
    assert result.exit_code == 0, result.output
    record = summary_of(out)["intrinsics"]
    assert record["source"] == "none" and "the log has no calibration topic" in record["reason"]
    assert "intrinsics       none (the log has no calibration topic" in result.output
    out = tmp_path / "misfit"
    log = _log(tmp_path, [CalibrationSpec(width=640, height=480)], "misfit.mcap")
    result = analyze(str(log), "-o", str(out), "--no-rrd", "--scale", "1")
    assert result.exit_code == 0, result.output
    summary = summary_of(out)
    assert summary["intrinsics"]["source"] == "none"
    assert "640x480 images, but the images are 64x48" in summary["intrinsics"]["reason"]
    assert any("640x480 images, but the images are 64x48" in w for w in summary["warnings"])


def test_ground_normal_is_written_to_csv_and_mcap(tmp_path: Path) -> None:
    results = [
        FrameResult(
            1,
            10,
            Status.OK,
            0.7,
            STOP,
            1.0,
            ground_normal=(0.01, -0.98, -0.2),
            camera_pitch_rad=0.2013579,
        ),
        FrameResult(2, 20, Status.NO_PLANE, 0.1, STOP, 0.0),
    ]
    with ControlCsvWriter(tmp_path / "a.csv") as w:
        for r in results:
            w.write(r)
    with McapSink(tmp_path / "a.mcap") as m:
        for r in results:
            m.write(r)
    with (tmp_path / "a.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert [rows[0][c] for c in NEW_COLUMNS] == ["0.01", "-0.98", "-0.2", "0.2013579"]
    assert [rows[1][c] for c in NEW_COLUMNS] == ["", "", "", ""]
    mcap_rows = read_control_rows(tmp_path / "a.mcap")
    assert [mcap_rows[0][c] for c in NEW_COLUMNS] == [0.01, -0.98, -0.2, 0.2013579]
    assert [mcap_rows[1][c] for c in NEW_COLUMNS] == [None, None, None, None]
    assert "".join(format_row(r) for r in mcap_rows) == "".join(
        line + "\n" for line in (tmp_path / "a.csv").read_text().splitlines()[1:]
    )


def test_export_reads_analyses_written_before_the_ground_columns() -> None:
    old = {c: 0 for c in COLUMNS if c not in NEW_COLUMNS} | {"status": "ok"}
    assert format_row(old).endswith(",ok,,,,\n")


def test_roi_outside_the_calibrated_image_is_a_usage_error(
    drive_video: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    result = analyze(
        str(drive_video), "-o", str(out), "--camera", "300,300,160,120", "--roi", "0,200,320,100"
    )
    assert result.exit_code == 2, result.output
    (line,) = error_lines(result.output)
    assert "does not fit the camera's 320x240 image" in line
    assert not out.exists()  # nothing written
