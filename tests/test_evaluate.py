"""vpcli evaluate: floor-class metrics on synthetic masks, truth matching, CLI round trips."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from tests.conftest import ROOT
from vpcli.cli import app
from vpcli.core.metrics import floor_scores, score_frame, summarise_scores

ROOM_MAP = ROOT / "sample_data" / "maps" / "room.png"
runner = CliRunner()


def test_floor_scores_of_known_overlap() -> None:
    truth = np.zeros((10, 20), np.uint8)
    truth[:, :10] = 255  # left half is floor: 100 px
    pred = np.zeros((10, 20), np.uint8)
    pred[:, 5:15] = 255  # 100 px, 50 of them on the truth floor
    iou, precision, recall = floor_scores(pred, truth)
    assert iou == pytest.approx(50 / 150)
    assert precision == pytest.approx(0.5)
    assert recall == pytest.approx(0.5)
    assert floor_scores(truth, truth) == (1.0, 1.0, 1.0)


def test_empty_classes_follow_the_documented_conventions() -> None:
    empty = np.zeros((4, 4), np.uint8)
    full = np.full((4, 4), 255, np.uint8)
    assert floor_scores(empty, empty) == (1.0, 1.0, 1.0)
    assert floor_scores(empty, full) == (0.0, 1.0, 0.0)  # nothing predicted: no false positive
    assert floor_scores(full, empty) == (0.0, 0.0, 1.0)  # no floor in the truth: nothing missed


def test_truth_of_another_size_is_resized_nearest_neighbour() -> None:
    pred = np.zeros((12, 16), np.uint8)
    pred[6:] = 255
    truth = np.zeros((24, 32), np.uint8)
    truth[12:] = 1  # nonzero = floor, any value
    s = score_frame(pred, truth, frame_index=3, timestamp_ns=30)
    assert (s.iou, s.precision, s.recall) == (1.0, 1.0, 1.0)
    assert s.plane_fraction == pytest.approx(0.5) and s.truth_fraction == pytest.approx(0.5)


def test_summary_names_the_worst_frame_and_counts_frames_without_plane() -> None:
    truth = np.full((8, 8), 255, np.uint8)
    scores = []
    for i, rows in enumerate((8, 4, 6, 0)):
        pred = np.zeros((8, 8), np.uint8)
        pred[:rows] = 255
        scores.append(score_frame(pred, truth, frame_index=i, timestamp_ns=i * 10, no_plane=i == 3))
    summary = summarise_scores(scores)
    assert summary["frames"] == 4
    assert summary["mean_iou"] == pytest.approx((1 + 0.5 + 0.75 + 0) / 4)
    assert summary["median_iou"] == pytest.approx(0.625)
    assert summary["worst_frame"] == {"frame_index": 3, "timestamp_ns": 30, "iou": 0.0}
    assert summary["frames_without_plane"] == 1
    assert summarise_scores([])["worst_frame"] is None


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short simulator run (camera.mp4 + masks/) analysed with --layers into run/an."""
    root = tmp_path_factory.mktemp("evaluate")
    sim = root / "run"
    result = runner.invoke(
        app,
        ["simulate", str(ROOM_MAP), "--steps", "12", "--out", str(sim), "--no-rrd"],
    )
    assert result.exit_code == 0, result.output
    result = runner.invoke(
        app,
        ["analyze", str(sim / "camera.mp4"), "--layers", "--no-rrd", "-q", "-o", str(sim / "an")],
    )
    assert result.exit_code == 0, result.output
    return sim


def evaluate_json(*args: str) -> dict[str, object]:
    result = runner.invoke(app, ["evaluate", *args, "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)  # type: ignore[no-any-return]


def test_round_trip_against_the_simulator_masks(sim_run: Path) -> None:
    an = sim_run / "an"
    report = evaluate_json(str(an), "--truth", str(sim_run / "masks"))
    assert set(report) == {
        "analysis",
        "truth",
        "match_rule",
        "plane_frames",
        "truth_masks",
        "matched",
        "planes_without_truth",
        "warnings",
        "truth_without_plane",
        "summary",
        "csv",
        "plot",
    }
    assert report["match_rule"] == "index.csv"
    assert report["plane_frames"] == report["matched"] == 11  # frame 0 has no pair
    assert report["truth_masks"] == 12 and report["truth_without_plane"] == 1
    assert report["planes_without_truth"] == 0
    summary = report["summary"]
    assert isinstance(summary, dict)
    assert 0.7 < summary["mean_iou"] <= 1.0
    assert summary["min_iou"] <= summary["median_iou"] <= 1.0
    assert 0.0 <= summary["mean_precision"] <= 1.0 and 0.0 <= summary["mean_recall"] <= 1.0
    assert summary["frames_without_plane"] == 0
    rows = (an / "evaluation.csv").read_text().splitlines()
    assert rows[0].startswith("frame,timestamp_ns,iou,precision,recall")
    assert len(rows) == 12 and rows[1].startswith("1,100000000,")
    plot = cv2.imread(str(an / "iou.png"))
    assert plot is not None and plot.shape[2] == 3


def test_masks_matched_by_file_name_frame_or_timestamp_and_resized(
    sim_run: Path, tmp_path: Path
) -> None:
    an = sim_run / "an" / "analysis.mcap"
    reference = evaluate_json(str(an), "-t", str(sim_run / "masks"))["summary"]
    by_frame = tmp_path / "by_frame"
    by_stamp = tmp_path / "by_stamp"
    big = tmp_path / "big"
    for d in (by_frame, by_stamp, big):
        d.mkdir()
    for line in (sim_run / "masks" / "index.csv").read_text().splitlines()[1:]:
        frame, stamp, name = line.split(",")
        shutil.copy(sim_run / "masks" / name, by_frame / f"mask_{int(frame)}.png")
        shutil.copy(sim_run / "masks" / name, by_stamp / f"{stamp}.png")
        mask = cv2.imread(str(sim_run / "masks" / name), cv2.IMREAD_GRAYSCALE)
        big_mask = cv2.resize(mask, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
        cv2.imwrite(str(big / f"frame{int(frame):04d}.png"), big_mask)
    out = tmp_path / "e.csv"
    report = evaluate_json(str(an), "-t", str(by_frame), "--csv", str(out))
    assert report["match_rule"] == "file name = frame index"
    assert report["summary"] == reference and out.is_file()
    report = evaluate_json(str(an), "-t", str(by_stamp))
    assert report["match_rule"] == "file name = timestamp_ns"
    assert report["summary"] == reference
    report = evaluate_json(str(an), "-t", str(big))
    summary = report["summary"]
    assert isinstance(summary, dict) and isinstance(reference, dict)
    assert summary["mean_iou"] == pytest.approx(reference["mean_iou"], abs=0.02)


def one_line_error(*args: str) -> str:
    result = runner.invoke(app, ["evaluate", *args])
    assert result.exit_code == 1, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vpcli: error: "), result.stderr
    return lines[0]


def test_bad_inputs_give_one_line_errors(sim_run: Path, tmp_path: Path) -> None:
    masks = str(sim_run / "masks")
    plain = tmp_path / "plain"
    result = runner.invoke(
        app, ["analyze", str(sim_run / "camera.mp4"), "--no-rrd", "-q", "-o", str(plain)]
    )
    assert result.exit_code == 0
    assert "--layers" in one_line_error(str(plain), "--truth", masks)
    assert "not found" in one_line_error(str(tmp_path / "missing.mcap"), "--truth", masks)
    an = str(sim_run / "an")
    assert "not found" in one_line_error(an, "--truth", str(tmp_path / "nope"))
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no mask images" in one_line_error(an, "--truth", str(empty))
    other = tmp_path / "other"
    other.mkdir()
    cv2.imwrite(str(other / "500000.png"), np.zeros((8, 8), np.uint8))
    assert "matches" in one_line_error(an, "--truth", str(other))
    bad_index = tmp_path / "bad_index"
    bad_index.mkdir()
    (bad_index / "index.csv").write_text("name,when\na.png,1\n")
    assert "index.csv" in one_line_error(an, "--truth", str(bad_index))
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap at all")
    assert "readable" in one_line_error(str(junk), "--truth", masks)


def test_without_truth_the_run_folder_needs_masks(sim_run: Path) -> None:
    result = runner.invoke(app, ["evaluate", str(sim_run / "an")])
    assert result.exit_code == 2 and "--truth" in result.stderr


def test_truth_is_cropped_to_the_analysis_region_of_interest(sim_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "roi"
    args = ["analyze", str(sim_run / "camera.mp4"), "--layers", "--no-rrd", "-q", "-o", str(out)]
    assert runner.invoke(app, [*args, "--roi", "0,120,320,120"]).exit_code == 0
    report = evaluate_json(str(out), "--truth", str(sim_run / "masks"))
    summary = report["summary"]
    assert isinstance(summary, dict) and report["matched"] == 11
    # the bottom half is nearly all floor: a truth not cropped would score far lower
    assert summary["mean_precision"] > 0.95
