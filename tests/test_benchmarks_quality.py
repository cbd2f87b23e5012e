"""benchmarks/quality.py runs end to end in its quick mode and writes its report."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import cv2

ROOT = Path(__file__).resolve().parents[1]


def load_benchmark() -> object:
    spec = importlib.util.spec_from_file_location(
        "quality_benchmark", ROOT / "benchmarks" / "quality.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["quality_benchmark"] = module
    spec.loader.exec_module(module)
    return module


def test_quick_run_writes_tables_chart_and_json(tmp_path: Path) -> None:
    bench = load_benchmark()
    assert bench.main(["--quick", "--out", str(tmp_path)]) == 0  # type: ignore[attr-defined]
    text = (tmp_path / "benchmarks.md").read_text()
    for heading in (
        "### Quality versus speed",
        "### Mean IoU per scene",
        "### Closed loop: collision-free trials",
    ):
        assert heading in text
    assert "| defaults |" in text and "| paper" in text
    assert "python benchmarks/quality.py --quick" in text
    chart = cv2.imread(str(tmp_path / "benchmarks-quality.png"))
    assert chart is not None and chart.shape[2] == 3
    data = json.loads((tmp_path / "benchmarks-quality.json").read_text())
    row = data["settings"][0]
    assert row["setting"] == "defaults" and 0.0 <= row["mean_iou"] <= 1.0
    assert row["worst_scene_iou"] <= row["mean_iou"]
    assert len(data["closed_loop"]) == 2  # one map, without and with errors


def test_paper_config_is_a_valid_config() -> None:
    from vpcli.config import load_params

    params = load_params(ROOT / "docs" / "paper.toml")
    assert params.flow.method == "lk" and params.flow.direction == "forward"
    assert params.plane.model == "affine" and params.plane.tolerance_rel == 0.0
    assert params.plane.clean_px == 0 and params.frames.scale == 1.0
