"""benchmarks/normal.py runs end to end in its quick mode and its pitch is close to the truth."""

from __future__ import annotations

import json
from pathlib import Path

from tests.conftest import ROOT, load_script


def load_benchmark() -> object:
    return load_script(ROOT / "benchmarks" / "normal.py", "normal_benchmark")


def test_quick_run_writes_the_table_and_measures_the_pitch(tmp_path: Path) -> None:
    bench = load_benchmark()
    assert bench.main(["--quick", "--out", str(tmp_path)]) == 0  # type: ignore[attr-defined]
    text = (tmp_path / "benchmarks-normal.md").read_text()
    assert "| parallax (px) |" in text and "At the default limit" in text
    data = json.loads((tmp_path / "benchmarks-normal.json").read_text())
    ok = [r for r in data["rows"] if r["result"] == "ok"]
    assert len(ok) == data["pairs"] == 4
    kept = [r for r in ok if r["parallax_px"] >= data["default_min_parallax_px"]]
    assert kept and all(r["pitch_error_deg"] < 2.0 for r in kept)
