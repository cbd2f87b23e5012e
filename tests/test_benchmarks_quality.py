"""benchmarks/quality.py runs end to end in its quick mode and writes its report."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2

from tests.conftest import ROOT, load_script


def load_benchmark() -> object:
    return load_script(ROOT / "benchmarks" / "quality.py", "quality_benchmark")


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


def test_quick_run_reports_the_wall_drive_and_the_new_scenes(tmp_path: Path) -> None:
    bench = load_benchmark()
    assert bench.main(["--quick", "--no-loop", "--out", str(tmp_path)]) == 0  # type: ignore[attr-defined]
    text = (tmp_path / "benchmarks.md").read_text()
    assert "### Drive towards a wall (wall-drive)" in text
    assert "| setting | mean IoU | first 7 | new |" in text
    assert "| wall-drive (new) |" in text
    data = json.loads((tmp_path / "benchmarks-quality.json").read_text())
    wall = data["settings"][0]["wall_drive"]["wall-drive"]
    assert set(wall) >= {"lost", "floor_fraction", "held_to_floor_fraction"}


def test_wall_measure_finds_the_first_frame_below_half() -> None:
    bench = load_benchmark()
    scene = bench.Scene(  # type: ignore[attr-defined]
        "wall-drive",
        "",
        [],
        [],
        [0] * 5,
        floor_fraction=[0.9, 0.7, 0.5, 0.3, 0.1],
        sky_fraction=[0.05, 0.0, 0.0, 0.0, 0.0],
    )
    result = bench.SceneResult(  # type: ignore[attr-defined]
        "wall-drive", 0.0, 0.0, 4, 0, 0, 0, 0.0, iou_frames=[1, 2, 3, 4], ious=[0.9, 0.8, 0.4, 0.9]
    )
    m = bench.wall_measure(result, scene)  # type: ignore[attr-defined]
    assert m["lost"] and m["frame"] == 3
    assert m["floor_fraction"] == 0.3 and m["wall_fraction"] == 0.7
    assert m["held_to_floor_fraction"] == 0.5
    result.ious[2] = 0.6
    m = bench.wall_measure(result, scene)  # type: ignore[attr-defined]
    assert not m["lost"] and m["held_to_floor_fraction"] == 0.1


def test_new_scenes_render_with_what_they_promise() -> None:
    bench = load_benchmark()
    specs = {s.name: s for s in bench.SPECS}  # type: ignore[attr-defined]
    assert len(specs) == 16 and sum(s.new for s in specs.values()) == 9
    held_out = {name for name, s in specs.items() if s.held_out}
    assert held_out == {"wall-drive-low", "wall-drive-high"}
    wall = bench.render_scene(specs["wall-drive"], 5)  # type: ignore[attr-defined]
    fl = wall.floor_fraction
    assert fl[0] > 0.85 and fl[-1] < 0.15 and fl == sorted(fl, reverse=True)
    assert 1.0 - fl[-1] - wall.sky_fraction[-1] >= 0.8  # the wall fills 80 % of the view
    car = bench.render_scene(specs["vehicle-ahead"], 2)  # type: ignore[attr-defined]
    assert car.mover_fraction[0] > 0.02 and car.mover_fraction[0] == car.mover_fraction[1]
    street = bench.render_scene(specs["street-sky"], 2)  # type: ignore[attr-defined]
    assert street.sky_fraction[0] > 0.02
    glossy = bench.render_scene(specs["low-wide-glossy"], 2)  # type: ignore[attr-defined]
    assert glossy.images[0].max() > 240  # the highlights


def test_held_out_scenes_are_scored_but_in_no_mean() -> None:
    bench = load_benchmark()
    specs = {s.name: s for s in bench.SPECS}  # type: ignore[attr-defined]
    scenes = [bench.render_scene(specs[name], 3) for name in ("left", "wall-drive-low")]  # type: ignore[attr-defined]
    (row,) = bench.evaluate_settings(scenes, {"defaults": {}}, log=lambda _line: None)  # type: ignore[attr-defined]
    left, wall = row["scenes"]["left"], row["scenes"]["wall-drive-low"]
    assert wall["mean_iou"] != left["mean_iou"]
    assert row["mean_iou"] == left["mean_iou"] and row["worst_scene"] == "left"
    assert row["mean_iou_new"] is None
    assert "wall-drive-low" in row["wall_drive"]


def test_the_robust_fits_other_seeds_are_settings_of_their_own() -> None:
    quality = load_benchmark()
    table = quality.settings()  # type: ignore[attr-defined]
    assert table["defaults"] == {}
    for seed in (1, 2, 3):
        assert table[f"defaults, plane.seed {seed}"] == {"plane.seed": seed}
        with_k = table[f"defaults + intrinsics, plane.seed {seed}"]
        assert with_k["plane.seed"] == seed
        assert with_k[quality.WITH_INTRINSICS] is True  # type: ignore[attr-defined]
    # the seed reaches the pipeline's parameters as evaluate_settings builds them
    from vpcli.config import PipelineParams

    assert PipelineParams().with_overrides({"plane.seed": 2}).plane.seed == 2


def test_the_real_footage_section_and_the_notes_after_it_are_kept(tmp_path: Path) -> None:
    quality: Any = load_benchmark()
    doc = tmp_path / "benchmarks.md"
    section = "<!-- realdata:start (x) -->\n## Real footage\n| a |\n<!-- realdata:end -->"
    doc.write_text(f"# old\n\nold tables\n\n{section}\n\n### A note after it\n\nkept.\n")
    page = quality.keep_realdata_section(doc, "# new\n\nnew tables\n")
    assert page == f"# new\n\nnew tables\n\n{section}\n\n### A note after it\n\nkept.\n"
    assert quality.keep_realdata_section(tmp_path / "absent.md", "# new\n") == "# new\n"
