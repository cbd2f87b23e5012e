"""One run on the real dashcam clip in ../shared/realdata (skipped when absent)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import av
import pytest
from typer.testing import CliRunner

from tests.conftest import REALDATA
from vpcli.cli import app

CLIP = REALDATA / "dashcam" / "solidWhiteRight.mp4"

pytestmark = [
    pytest.mark.realdata,
    pytest.mark.skipif(not CLIP.is_file(), reason="../shared/realdata is absent"),
]


def test_dashcam_analysis_is_complete_and_on_the_clip_time_base(tmp_path: Path) -> None:
    out = tmp_path / "dash"
    result = CliRunner().invoke(app, ["analyze", str(CLIP), "-o", str(out), "--layers"])
    assert result.exit_code == 0, result.output
    with av.open(str(CLIP)) as container:
        stream = container.streams.video[0]
        stamps = [round(f.pts * stream.time_base * 1e9) for f in container.decode(stream)]
    rows = list(csv.DictReader((out / "analysis.csv").open()))
    assert len(rows) == len(stamps) - 1 == 220
    assert [int(r["timestamp_ns"]) for r in rows] == stamps[1:]
    for row in rows:
        assert row["status"] in {"ok", "no_plane", "no_motion"}
        values = [
            float(row[k])
            for k in (
                "force_x",
                "force_y",
                "theta_rad",
                "translation_m",
                "rotation_rad",
                "plane_fraction",
            )
        ]
        assert all(math.isfinite(v) for v in values)
        assert abs(float(row["translation_m"])) <= 0.05 + 1e-12
    assert (out / "analysis.rrd").stat().st_size > 0
