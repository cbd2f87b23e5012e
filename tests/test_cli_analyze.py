"""vpcli analyze and export through typer's CliRunner."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vpcli.cli import app
from vpcli.sinks.control_series import COLUMNS

runner = CliRunner()


def analyze(*args: str) -> object:
    return runner.invoke(app, ["analyze", *args])


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_analyze_video_writes_csv_mcap_rrd_params(drive_video: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = analyze(str(drive_video), "--out", str(out))
    assert result.exit_code == 0, result.output
    assert "frames analysed  11" in result.output
    rows = read_csv(out / "analysis.csv")
    assert len(rows) == 11
    assert tuple(rows[0]) == COLUMNS
    assert [int(r["frame"]) for r in rows] == list(range(1, 12))
    stamps = [int(r["timestamp_ns"]) for r in rows]
    assert stamps == [i * 100_000_000 for i in range(1, 12)]
    assert all(r["status"] == "ok" for r in rows)
    # obstacle on the left of every frame: the robot turns right
    assert all(float(r["rotation_rad"]) < 0 for r in rows)
    for name in ("analysis.mcap", "analysis.rrd", "params.toml", "summary.json"):
        assert (out / name).is_file()
    assert not list(out.glob("*.part"))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_analysed"] == 11 and summary["stopped_early"] is False


def test_export_reproduces_the_csv(drive_video: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert analyze(str(drive_video), "-o", str(out), "--no-rrd", "--layers").exit_code == 0
    exported = runner.invoke(app, ["export", str(out / "analysis.mcap")])
    assert exported.exit_code == 0
    assert exported.stdout == (out / "analysis.csv").read_text()
    target = tmp_path / "force.csv"
    assert runner.invoke(app, ["export", str(out), "-o", str(target)]).exit_code == 0
    assert target.read_text() == (out / "analysis.csv").read_text()
    again = runner.invoke(app, ["export", str(out), "-o", str(target)])
    assert again.exit_code == 1 and "--force" in again.output


def test_mcap_topics_and_plane_images(drive_video: Path, tmp_path: Path) -> None:
    import cv2
    import numpy as np
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from mcap.reader import make_reader

    out = tmp_path / "run"
    assert analyze(str(drive_video), "-o", str(out), "--no-rrd", "--layers").exit_code == 0
    with (out / "analysis.mcap").open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {
            "/vp/control",
            "/vp/dominant_plane",
            "/vp/field/planar_flow",
            "/vp/field/gradient",
            "/vp/field/potential",
        }
        assert summary.schemas[topics["/vp/control"].schema_id].encoding == "jsonschema"
        assert summary.schemas[topics["/vp/dominant_plane"].schema_id].name == (
            "foxglove.CompressedImage"
        )
        planes = list(reader.iter_messages(topics=["/vp/dominant_plane"]))
    assert len(planes) == 11
    msg = CompressedImage()
    msg.ParseFromString(planes[0][2].data)
    assert msg.format == "png"
    image = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert image.shape == (180, 240) and set(np.unique(image)) <= {0, 255}
    assert planes[0][2].log_time == 100_000_000


def test_image_folder_in_natural_order_with_fps(image_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = analyze(str(image_folder), "-o", str(out), "--fps", "5", "--no-rrd")
    assert result.exit_code == 0, result.output
    rows = read_csv(out / "analysis.csv")
    assert [int(r["timestamp_ns"]) for r in rows] == [i * 200_000_000 for i in range(1, 8)]
    assert all(float(r["rotation_rad"]) < 0 for r in rows)


def test_glob_input(image_folder: Path, tmp_path: Path) -> None:
    result = analyze(str(image_folder / "frame*.png"), "-o", str(tmp_path / "g"), "--no-rrd")
    assert result.exit_code == 0, result.output
    assert len(read_csv(tmp_path / "g" / "analysis.csv")) == 7


def test_frame_selection(drive_video: Path, tmp_path: Path) -> None:
    out = tmp_path / "sel"
    result = analyze(
        str(drive_video),
        "-o",
        str(out),
        "--no-rrd",
        "--start",
        "0.2",
        "--every",
        "2",
        "--max-frames",
        "4",
    )
    assert result.exit_code == 0, result.output
    rows = read_csv(out / "analysis.csv")
    assert [int(r["frame"]) for r in rows] == [4, 6, 8]


def test_existing_results_need_force(drive_video: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert analyze(str(drive_video), "-o", str(out), "--no-rrd").exit_code == 0
    second = analyze(str(drive_video), "-o", str(out), "--no-rrd")
    assert second.exit_code == 1
    assert "--force" in second.output
    assert analyze(str(drive_video), "-o", str(out), "--no-rrd", "--force").exit_code == 0


def test_same_input_gives_identical_csv_and_mcap(drive_video: Path, tmp_path: Path) -> None:
    for name in ("a", "b"):
        assert (
            analyze(str(drive_video), "-o", str(tmp_path / name), "--no-rrd", "--layers").exit_code
            == 0
        )
    for f in ("analysis.csv", "analysis.mcap"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()


def test_config_file_and_options_and_effective_params(drive_video: Path, tmp_path: Path) -> None:
    config = tmp_path / "vp.toml"
    config.write_text('[flow]\nmethod = "lk"\n[plane]\nmodel = "affine"\n[field]\nsigma_px = 6.0\n')
    out = tmp_path / "run"
    result = analyze(
        str(drive_video),
        "-o",
        str(out),
        "--no-rrd",
        "-c",
        str(config),
        "--sigma",
        "8",
        "--tm",
        "0.1",
    )
    assert result.exit_code == 0, result.output
    from vpcli.config import load_params

    params = load_params(out / "params.toml")
    assert params.flow.method == "lk"
    assert params.plane.model == "affine"
    assert params.field.sigma_px == 8.0
    assert params.control.max_translation_m == 0.1
    rows = read_csv(out / "analysis.csv")
    assert max(abs(float(r["translation_m"])) for r in rows) <= 0.1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["missing.mp4"], "input not found"),
        (["{empty}"], "no images"),
        (["{text}"], "not a video"),
        (["{video}", "--sigma", "-1"], "field.sigma_px"),
        (["{video}", "--tolerance", "0"], "plane.tolerance_px"),
        (["{video}", "--every", "0"], "--every"),
        (["{video}", "--roi", "1,2,3"], "--roi"),
        (["{video}", "--config", "{badtoml}"], "invalid TOML"),
        (["{video}", "--config", "{unknown}"], "unknown parameter"),
    ],
)
def test_bad_input_gives_one_line_and_an_exit_code(
    args: list[str], message: str, drive_video: Path, tmp_path: Path
) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    text = tmp_path / "notes.mp4"
    text.write_text("this is not a video\n")
    badtoml = tmp_path / "bad.toml"
    badtoml.write_text("[flow\nmethod=")
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[flow]\nspeed = 3\n")
    subst = {
        "{empty}": str(empty),
        "{text}": str(text),
        "{video}": str(drive_video),
        "{badtoml}": str(badtoml),
        "{unknown}": str(unknown),
    }
    argv = [subst.get(a, a) for a in args] + ["-o", str(tmp_path / "out")]
    result = analyze(*argv)
    assert result.exit_code in (1, 2)
    assert message in result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.output.splitlines() if line.startswith("vpcli: error:")]
    assert len(lines) == 1


def test_unknown_flow_back_end_is_a_usage_error(drive_video: Path, tmp_path: Path) -> None:
    result = analyze(str(drive_video), "--flow", "horn-schunck", "-o", str(tmp_path / "o"))
    assert result.exit_code == 2
