"""Regenerate ``sample_data/room/golden/analysis.csv``: the expected analysis of the sample clip.

Run from anywhere: ``python sample_data/make_golden.py``. It analyses ``room/camera.mp4``
with the default parameters and the simulator camera's intrinsics (``vpcli analyze
room/camera.mp4 --camera 300,300,159.5,119.5 --no-rrd -q``, so that the ground normal and
pitch columns are covered too), prints how far the new CSV is from the committed one,
column by column, and replaces it.

``tests/test_golden.py`` runs the same analysis and compares it with the committed file
within ``TOLERANCES``: any change of behaviour (a default, the flow, the fit, the ground
finder, the control law) fails it. Regenerate on purpose only, and say why in the commit.
"""

from __future__ import annotations

import csv
import math
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parent
CLIP = HERE / "room" / "camera.mp4"
GOLDEN = HERE / "room" / "golden" / "analysis.csv"
CAMERA = "300,300,159.5,119.5"
"""fx, fy, cx, cy of the clip: the simulator's default camera (focal 300 px, 320x240)."""

EXACT_COLUMNS = ("frame", "timestamp_ns", "status")
"""Compared as text: which frames were analysed, at which times, with which outcome."""
TOLERANCES: dict[str, float] = {
    "force_x": 1e-3,
    "force_y": 1e-3,
    "theta_rad": 1e-3,
    "translation_m": 1e-5,
    "rotation_rad": 1e-5,
    "plane_fraction": 1e-3,
    "ground_normal_x": 1e-4,
    "ground_normal_y": 1e-4,
    "ground_normal_z": 1e-4,
    "camera_pitch_rad": 1e-4,
}
"""Largest absolute difference allowed per float column, in the column's unit (an empty
cell must stay empty). Float noise across machines and library builds stays orders of
magnitude below these; a changed default moves several columns far beyond them."""


def analyse(out: Path, extra_args: Sequence[str] = ()) -> Path:
    """Run ``vpcli analyze`` on the sample clip into ``out``; return its analysis.csv."""
    from typer.testing import CliRunner

    from vpcli.cli import app

    args = ["analyze", str(CLIP), "--camera", CAMERA, "-o", str(out), "--no-rrd", "-q", "--force"]
    args += extra_args
    result = CliRunner().invoke(app, args)
    if result.exit_code != 0:
        raise RuntimeError(f"vpcli {' '.join(args)} failed: {result.output}")
    return out / "analysis.csv"


def read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """Return the header and the rows of a CSV file."""
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def differences(expected: Path, actual: Path) -> list[str]:
    """Return what differs beyond the tolerances (empty when the CSVs agree), one per line."""
    header, want = read_rows(expected)
    got_header, got = read_rows(actual)
    if got_header != header:
        return [f"columns differ: expected {header}, got {got_header}"]
    unknown = set(header) - set(EXACT_COLUMNS) - set(TOLERANCES)
    if unknown:
        return [f"no tolerance for the columns {sorted(unknown)}: add them to TOLERANCES"]
    if len(got) != len(want):
        return [f"expected {len(want)} rows, got {len(got)}"]
    problems = []
    for row, (a, b) in enumerate(zip(want, got, strict=True), start=1):
        for column in header:
            x, y = a[column], b[column]
            if column in EXACT_COLUMNS or "" in (x, y):
                if x != y:
                    problems.append(f"row {row} {column}: expected {x!r}, got {y!r}")
            elif not math.isclose(float(x), float(y), rel_tol=0.0, abs_tol=TOLERANCES[column]):
                problems.append(
                    f"row {row} {column}: expected {x}, got {y} "
                    f"(off by {abs(float(x) - float(y)):.3g}, tolerance {TOLERANCES[column]:g})"
                )
    return problems


def largest_changes(expected: Path, actual: Path) -> dict[str, float]:
    """Return the largest absolute change per float column (for the regeneration report)."""
    _, want = read_rows(expected)
    _, got = read_rows(actual)
    out: dict[str, float] = {}
    for a, b in zip(want, got, strict=False):
        for column in TOLERANCES:
            if a.get(column) and b.get(column):
                change = abs(float(a[column]) - float(b[column]))
                out[column] = max(out.get(column, 0.0), change)
    return out


def main() -> int:
    """Analyse the clip and replace the golden CSV, reporting what changed."""
    with tempfile.TemporaryDirectory() as tmp:
        fresh = analyse(Path(tmp) / "run")
        if GOLDEN.is_file():
            problems = differences(GOLDEN, fresh)
            print(f"{len(problems)} differences beyond the tolerances from the old {GOLDEN.name}")
            for line in problems[:20]:
                print(f"  {line}")
            for column, change in largest_changes(GOLDEN, fresh).items():
                print(f"  largest change of {column}: {change:.3g}")
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_bytes(fresh.read_bytes())
    print(f"wrote {GOLDEN}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
