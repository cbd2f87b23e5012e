"""``vpcli simulate`` through the CLI: outputs, overwrite protection, trials, errors."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import av
import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from vpcli.cli import app

MAPS = Path(__file__).resolve().parents[1] / "sample_data" / "maps"
FAST = ["--steps", "10", "--resolution", "160x120", "--focal-px", "150", "-q"]


@pytest.fixture(autouse=True)
def _plain_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TERMINAL_WIDTH", "200")
    monkeypatch.setenv("TYPER_USE_RICH", "0")


@pytest.fixture
def room(tmp_path: Path) -> Path:
    """A copy of the sample room map with its sidecar."""
    shutil.copy(MAPS / "room.png", tmp_path / "room.png")
    shutil.copy(MAPS / "room.toml", tmp_path / "room.toml")
    return tmp_path / "room.png"


def invoke(*args: str) -> tuple[int, str, str]:
    """Run vpcli; return exit code, stdout and stderr."""
    result = CliRunner().invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_one_run_writes_every_output(room: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    code, _, err = invoke("simulate", str(room), "--out", str(out), *FAST)
    assert code == 0, err
    for name in (
        "trajectory.csv",
        "path.png",
        "camera.mp4",
        "analysis.csv",
        "simulation.rrd",
        "params.toml",
        "summary.json",
        "simulation.json",
    ):
        assert (out / name).is_file(), name
    with (out / "trajectory.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == [
        "step",
        "time_s",
        "x_m",
        "y_m",
        "heading_rad",
        "translation_m",
        "rotation_rad",
        "theta_rad",
        "clearance_m",
        "collided",
        "status",
        "refused",
    ]
    assert len(rows) == 10 and rows[0]["status"] == "start"
    assert {r["refused"] for r in rows} <= {"0", "1"}
    assert [int(r["step"]) for r in rows] == list(range(10))
    assert float(rows[-1]["time_s"]) == pytest.approx(0.9)
    # the camera video: H.264, one frame per step at step * dt
    with av.open(str(out / "camera.mp4")) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        frames = list(container.decode(stream))
    assert len(frames) == 10
    assert [round(float(f.time), 3) for f in frames] == [round(0.1 * i, 3) for i in range(10)]
    assert frames[0].width == 160 and frames[0].height == 120
    # masks named by frame index, with an index of timestamps
    with (out / "masks" / "index.csv").open() as f:
        index = list(csv.DictReader(f))
    assert [int(r["timestamp_ns"]) for r in index] == [i * 100_000_000 for i in range(10)]
    mask = cv2.imread(str(out / "masks" / "000003.png"), cv2.IMREAD_GRAYSCALE)
    assert mask.shape == (120, 160) and set(np.unique(mask)) <= {0, 255}
    # the control series, as analyze writes it, one row per frame pair
    with (out / "analysis.csv").open() as f:
        control = list(csv.DictReader(f))
    assert len(control) == 9 and control[0]["frame"] == "1"
    # the summary of the one trial is the trajectory's: its collision, distance, clearance
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"] == 1
    collided = rows[-1]["collided"] == "1"
    assert [r["collided"] for r in rows[:-1]] == ["0"] * 9  # a collision ends the run
    assert summary["collision_free"] == (0 if collided else 1)
    assert summary["collision_free_rate"] == (0.0 if collided else 1.0)
    xy = np.array([[float(r["x_m"]), float(r["y_m"])] for r in rows])
    distance_m = float(np.hypot(*np.diff(xy, axis=0).T).sum())
    assert distance_m > 0.1  # the robot drove (10 steps at up to 0.05 m)
    assert summary["mean_distance_m"] == pytest.approx(distance_m, abs=1e-4)
    assert summary["mean_speed_m_s"] == pytest.approx(distance_m / 0.9, abs=1e-3)
    clearance_m = min(float(r["clearance_m"]) for r in rows)
    assert summary["min_clearance_m"] == pytest.approx(clearance_m, abs=1e-4)
    path = cv2.imread(str(out / "path.png"))
    assert path is not None and path.ndim == 3


def test_refuses_to_overwrite_without_force(room: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert invoke("simulate", str(room), "--out", str(out), "--no-rrd", *FAST)[0] == 0
    code, _, err = invoke("simulate", str(room), "--out", str(out), "--no-rrd", *FAST)
    assert code == 1
    assert "already exist" in err and "--force" in err
    assert "Traceback" not in err
    code, _, err = invoke("simulate", str(room), "--out", str(out), "--no-rrd", "--force", *FAST)
    assert code == 0, err


def test_trials_write_lines_and_summary(room: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    code, stdout, err = invoke(
        "simulate",
        str(room),
        "--out",
        str(out),
        "--no-rrd",
        "--trials",
        "3",
        "--seed",
        "1",
        "--motion-error",
        "0.2",
        "--plane-error",
        "0.2",
        "--steps",
        "6",
        "--resolution",
        "160x120",
        "--focal-px",
        "150",
    )
    assert code == 0, err
    assert "collision-free" in stdout
    with (out / "trials.csv").open() as f:
        trials = list(csv.DictReader(f))
    assert [t["trial"] for t in trials] == ["0", "1", "2"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"] == 3
    assert 0.0 <= summary["collision_free_rate"] <= 1.0
    assert summary["motion_error"] == 0.2 and summary["plane_error"] == 0.2
    assert {"mean_distance_m", "min_clearance_m"} <= set(summary)
    for i in range(3):
        assert (out / "trials" / f"trajectory-{i:03d}.csv").is_file()


def test_same_seed_same_trajectory(room: Path, tmp_path: Path) -> None:
    args = ("--no-rrd", "--motion-error", "0.2", "--plane-error", "0.2", "--seed", "5", *FAST)
    assert invoke("simulate", str(room), "--out", str(tmp_path / "a"), *args)[0] == 0
    assert invoke("simulate", str(room), "--out", str(tmp_path / "b"), *args)[0] == 0
    a = (tmp_path / "a" / "trajectory.csv").read_bytes()
    b = (tmp_path / "b" / "trajectory.csv").read_bytes()
    assert a == b


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["--motion-error", "2"], 2, "sim.motion_error"),
        (["--trials", "0"], 2, "trials.count"),
        (["--resolution", "big"], 2, "--resolution"),
        (["--camera-pitch-deg", "120"], 2, "pitch_deg"),
        (["--start-x", "0.05"], 2, "obstacle"),
    ],
)
def test_bad_options_are_usage_errors(
    room: Path, tmp_path: Path, args: list[str], code: int, message: str
) -> None:
    c, _, err = invoke("simulate", str(room), "--out", str(tmp_path / "o"), *FAST, *args)
    assert c == code
    assert message in err
    assert "Traceback" not in err


def test_missing_map_is_an_input_error(tmp_path: Path) -> None:
    code, _, err = invoke("simulate", str(tmp_path / "nope.png"), *FAST)
    assert code == 1
    assert "map not found" in err


def test_recording_shows_the_map_view_and_entities(room: Path, tmp_path: Path) -> None:
    """simulation.rrd, read back with the rerun SDK: analyze's views plus the map view, and the
    map entities logged on the frame timeline of every step."""
    from tests.test_sink_rerun import blueprint_views, column, temporal_chunks
    from vpcli.sim.topdown import ENTITY_MAP, ENTITY_MAP_MEMORY, ENTITY_MAP_PATH, ENTITY_MAP_ROBOT
    from vpcli.sinks.rerun_rrd import ENTITY_CAMERA, ENTITY_IMAGE

    out = tmp_path / "out"
    code, _, err = invoke("simulate", str(room), "--out", str(out), *FAST)
    assert code == 0, err
    views = blueprint_views(out / "simulation.rrd")
    assert ("2D", ENTITY_MAP) in views and ("2D", ENTITY_CAMERA) in views
    chunks = temporal_chunks(out / "simulation.rrd")
    for entity in (ENTITY_MAP_ROBOT, ENTITY_MAP_PATH, ENTITY_MAP_MEMORY):
        assert sorted(column(chunks["/" + entity], "frame")) == list(range(10)), entity
    assert sorted(column(chunks["/" + ENTITY_IMAGE], "frame")) == list(range(1, 10))


def test_analyze_recording_has_no_map_view(tmp_path: Path) -> None:
    """The product's Rerun sink adds no simulator view to analyze's recording."""
    from tests.test_sink_rerun import blueprint_views
    from vpcli.sim.topdown import ENTITY_MAP

    video = Path(__file__).resolve().parents[1] / "sample_data" / "room" / "camera.mp4"
    out = tmp_path / "run"
    code, _, err = invoke("analyze", str(video), "-o", str(out), "-q", "--max-frames", "3")
    assert code == 0, err
    views = blueprint_views(out / "analysis.rrd")
    assert ("2D", ENTITY_MAP) not in views and len(views) == 7
