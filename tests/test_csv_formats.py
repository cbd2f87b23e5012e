"""Every CSV vpcli writes, byte for byte, against golden files written by the formatters
before they became one writer (``vpcli.csv_text``).

The inputs are synthetic records with awkward values (-0.0, NaN, infinities, 5e-324,
1e300, text that needs quoting or looks like a formula); the golden files under
``tests/golden_csv/`` were written from the same records by the five hand-made formatters
that ``vpcli.csv_text`` replaced. A change of any column, float format or quoting fails here.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from vpcli.batch.worker import RunResult
from vpcli.core.metrics import FloorScore
from vpcli.core.records import FrameResult, MotionCommand, Status
from vpcli.sim.loop import StepRecord
from vpcli.sim.trials import TrialResult

GOLDEN = Path(__file__).resolve().parent / "golden_csv"

FLOATS: tuple[float, ...] = (
    0.0,
    -0.0,
    1.0,
    -1.5,
    1 / 3,
    -2 / 3,
    0.1 + 0.2,
    1e-7,
    -4.25e-5,
    123456.789,
    12345678.9,
    1e300,
    -1e-300,
    5e-324,
    math.nan,
    math.inf,
    -math.inf,
    2.5,
    0.125,
    999999.9999996,
    -0.00000049,
    0.00005,
)
TEXTS: tuple[str, ...] = (
    "clip.mp4",
    "a,b.mp4",
    'say "hi".mp4',
    "=cmd|x",
    "-1.mp4",
    "+x",
    "@home",
    "é ü 日本",
    "two\nlines",
    "",
    " padded ",
)
ROWS = 29


def floats(i: int, n: int) -> list[float]:
    """Return n of the awkward floats for row i (every value reaches every column)."""
    return [FLOATS[(i * 7 + k * 3) % len(FLOATS)] for k in range(n)]


def step_records() -> list[StepRecord]:
    """Simulator trajectory records."""
    statuses = ("start", "ok", "no_plane", "no_motion", "collision")
    out = []
    for i in range(ROWS):
        f = floats(i, 8)
        out.append(
            StepRecord(
                i,
                f[0],
                f[1],
                f[2],
                f[3],
                f[4],
                f[5],
                f[6],
                f[7],
                i % 3 == 0,
                statuses[i % 5],
                refused=i % 4 == 1,
            )
        )
    return out


def trial_results() -> list[TrialResult]:
    """Trial results, with and without a collision step."""
    out = []
    for i in range(ROWS):
        f = floats(i, 4)
        collided = i % 2 == 1
        out.append(TrialResult(i, 7 * i, 3 * i, collided, 5 * i if collided else None, *f))
    return out


def floor_scores() -> list[FloorScore]:
    """Floor scores of vpcli evaluate."""
    return [
        FloorScore(i, 1_000_000_000 + 33_333_333 * i, *floats(i, 5), no_plane=i % 4 == 2)
        for i in range(ROWS)
    ]


def run_results() -> list[RunResult]:
    """Batch rows: every text oddity in input and error, None cells, awkward floats."""
    out = []
    for i in range(ROWS):
        f = floats(i, 3)
        known = i % 3 != 0
        out.append(
            RunResult(
                input=TEXTS[i % len(TEXTS)],
                run=f"run-{i:03d}",
                status=("done", "failed", "skipped", "interrupted", "not_run")[i % 5],
                exit_code=(0, 1, 2, 130)[i % 4] if known else None,
                frames_read=10 * i if known else None,
                frames_analysed=10 * i - 1 if known else None,
                frames_no_plane=i if known else None,
                mean_translation_m=f[0] if known else None,
                mean_rotation_rad=f[1] if known else None,
                elapsed_s=f[2] if i % 5 else None,
                error=TEXTS[(i * 5) % len(TEXTS)] if i % 2 else "",
            )
        )
    return out


def frame_results() -> list[FrameResult]:
    """Control-series results: every status, with and without the ground normal and pitch."""
    out = []
    statuses = (Status.OK, Status.NO_PLANE, Status.NO_MOTION)
    for i in range(ROWS):
        f = floats(i, 10)
        out.append(
            FrameResult(
                frame_index=i,
                timestamp_ns=(2**63 - 1) if i == ROWS - 1 else 1_000 * i,
                status=statuses[i % 3],
                plane_fraction=f[0],
                command=MotionCommand(f[1], f[2], f[3], f[4], f[5]),
                planar_flow_px=1.0,
                ground_normal=None if i % 4 == 0 else (f[6], f[7], f[8]),
                camera_pitch_rad=None if i % 5 == 0 else f[9],
            )
        )
    return out


def mask_index(folder: Path) -> str:
    """Write a few masks with MaskWriter and return its index.csv."""
    from vpcli.sim.files import MaskWriter

    with MaskWriter(folder) as masks:
        for i in range(5):
            masks.write(np.full((4, 6), 255 * (i % 2), np.uint8), 3 * i, 100_000_000 * 3 * i)
    return (folder / "index.csv").read_bytes().decode("utf-8")


def control_csv(path: Path) -> str:
    """Write the results with the control-series writer and return the file."""
    from vpcli.sinks.csv_table import ControlCsvWriter

    with ControlCsvWriter(path) as writer:
        for result in frame_results():
            writer.write(result)
    return path.read_bytes().decode("utf-8")


def written(tmp_path: Path, name: str) -> str:
    """Return the CSV text the current code writes for one golden file."""
    if name == "control":
        return control_csv(tmp_path / "analysis.csv")
    if name == "masks_index":
        return mask_index(tmp_path / "masks")
    if name == "trajectory":
        from vpcli.sim.files import trajectory_csv

        return trajectory_csv(step_records())
    if name == "trials":
        from vpcli.sim.trials import trials_csv

        return trials_csv(trial_results())
    if name == "evaluation":
        from vpcli.commands.evaluate import evaluation_csv

        return evaluation_csv(floor_scores())
    if name == "batch":
        from vpcli.batch.table import csv_text

        return csv_text(run_results())
    raise AssertionError(name)


NAMES = ("control", "masks_index", "trajectory", "trials", "evaluation", "batch")


@pytest.mark.parametrize("name", NAMES)
def test_csv_is_byte_identical_to_the_golden_file(tmp_path: Path, name: str) -> None:
    golden = (GOLDEN / f"{name}.csv").read_bytes()
    assert written(tmp_path, name).encode("utf-8") == golden


def test_golden_files_hold_the_awkward_values() -> None:
    """The golden files exercise what they claim: NaN, infinities, -0.0, quoting, formulas."""
    control = (GOLDEN / "control.csv").read_text(encoding="utf-8")
    assert "nan" in control and "-inf" in control and "4.94065646e-324" in control
    assert ",ok,,,," in control  # optional columns empty
    trajectory = (GOLDEN / "trajectory.csv").read_text(encoding="utf-8")
    assert "-0.00000" in trajectory and "inf" in trajectory
    batch = (GOLDEN / "batch.csv").read_text(encoding="utf-8")
    assert '"a,b.mp4"' in batch and '"say ""hi"".mp4"' in batch and '"two\nlines"' in batch
    assert len((GOLDEN / "trials.csv").read_text(encoding="utf-8").splitlines()) == ROWS + 1


def test_a_trial_without_moves_writes_its_distance_as_a_float() -> None:
    """A one-step trial has no move: its distance is 0.0 (float), written ``0.0000``."""
    from vpcli.sim.trials import trial_result, trials_csv

    result = trial_result(0, 3, step_records()[:1], 0.1)
    assert isinstance(result.distance_m, float)
    assert trials_csv([result]).splitlines()[1].split(",")[5] == "0.0000"


def test_table_refuses_unknown_format_columns_and_rows_of_another_length() -> None:
    """A format for a column the table lacks, or a row of the wrong length, is a ValueError."""
    from vpcli.csv_text import CsvTable, fixed

    with pytest.raises(ValueError, match="unknown columns"):
        CsvTable.of(("a", "b"), {"c": fixed(1)})
    table = CsvTable.of(("a", "b"), {"b": fixed(1)})
    assert table.text([(1, 2), {"a": "x"}]) == "a,b\n1,2.0\nx,\n"
    with pytest.raises(ValueError, match="1 values for 2 columns"):
        table.line([1])
