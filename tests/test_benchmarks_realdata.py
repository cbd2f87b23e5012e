"""benchmarks/realdata.py in its --quick form on ../shared/realdata (skipped when absent)."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import pytest

from tests.conftest import REALDATA, ROOT, load_script

pytestmark = [
    pytest.mark.realdata,
    pytest.mark.skipif(not REALDATA.is_dir(), reason="no ../shared/realdata"),
]


@pytest.fixture(scope="module")
def realdata() -> ModuleType:
    """Return benchmarks/realdata.py as a module."""
    return load_script(ROOT / "benchmarks" / "realdata.py", "realdata_benchmark")


def test_quick_run_measures_every_clip_for_the_defaults_and_the_paper(
    realdata: ModuleType, tmp_path: Path
) -> None:
    out = tmp_path / "figures.json"
    assert realdata.main(["--quick", "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    assert set(figures) == {"defaults", "paper (docs/paper.toml)"}
    for per_clip in figures.values():
        assert set(per_clip) == {"camvid", "dashcam", "openbot"}
        camvid, dashcam, openbot = per_clip["camvid"], per_clip["dashcam"], per_clip["openbot"]
        assert set(camvid["means"]) == {"iou_ground", "iou_road", "corners_fit"}
        assert set(dashcam["means"]) == {"lane_plane", "sky_plane", "corners_fit"}
        assert set(openbot["means"]) == {"lower_plane", "top_plane"}
        for clip in per_clip.values():
            assert sum(clip["statuses"].values()) == 5  # 6 frames make 5 pairs
            assert all(0.0 <= v <= 1.0 for v in clip["means"].values())
    # the ground rule keeps the lane ahead and drops the sky where the paper's rule fails
    d = figures["defaults"]["dashcam"]["means"]
    assert d["lane_plane"] > 0.5 > d["sky_plane"]
    # the street's ground corners move as the chosen ground does, not as the paper's plane
    camvid_corners = [figures[s]["camvid"]["means"]["corners_fit"] for s in figures]
    assert camvid_corners[0] > 0.8 > 0.3 > camvid_corners[1]


def test_strides_keep_every_kth_frame_and_are_reported(
    realdata: ModuleType, tmp_path: Path
) -> None:
    clip = next(c for c in realdata.CLIPS if c.name == "openbot")
    frames = list(realdata.frames_of(clip, 7, stride=3))
    every = list(realdata.frames_of(clip, 7))
    assert [f[0] for f in frames] == [every[k][0] for k in (0, 3, 6)]
    assert [f[1] for f in frames] == [every[k][1] for k in (0, 3, 6)]
    out = tmp_path / "figures.json"
    assert realdata.main(["--quick", "--strides", "1,2", "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    strided = figures["defaults, every 2nd frame"]
    assert set(strided) == {"camvid", "dashcam", "openbot"}
    for clip_figures in strided.values():
        assert sum(clip_figures["statuses"].values()) == 2  # 6 frames read, 3 kept: 2 pairs
    section = realdata.stride_lines({1: {}, 2: {}})
    assert "| every 2nd | - |" in "\n".join(section)
    with pytest.raises(SystemExit):
        realdata.main(["--quick", "--strides", "0"])


def test_seeds_run_the_defaults_again_with_each_seed_and_report_the_range(
    realdata: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    drawn: list[tuple[int, int]] = []
    run_clip = realdata.run_clip

    def recording(params, clip, **kw):  # type: ignore[no-untyped-def]
        drawn.append((params.plane.seed, kw.get("stride", 1)))
        return run_clip(params, clip, **kw)

    monkeypatch.setattr(realdata, "run_clip", recording)
    out = tmp_path / "figures.json"
    args = ["--quick", "--clips", "openbot", "--strides", "1,2", "--seeds", "0,5", "--json"]
    assert realdata.main([*args, str(out)]) == 0
    figures = json.loads(out.read_text())
    for label in ("defaults, plane.seed 5", "defaults, every 2nd frame, plane.seed 5"):
        assert set(figures[label]) == {"openbot"}
    assert (5, 1) in drawn and (5, 2) in drawn
    assert not any(seed not in (0, 5) for seed, _ in drawn)
    # the range of each column over the runs: one value where they agree, '-' where not run
    low, high = realdata.ClipResult("openbot"), realdata.ClipResult("openbot")
    low.add("lower_plane", 0.5), high.add("lower_plane", 0.75)
    low.add("top_plane", 0.1), high.add("top_plane", 0.1)
    low.statuses["ok"] += 1
    high.statuses["ok"] += 1
    cells = realdata.range_cells([{"openbot": low}, {"openbot": high}])
    assert cells[:4] == ["-", "-", "-", "-"]
    assert cells[8:] == ["50.0 % to 75.0 %", "10.0 %", "100.0 %"]
    street = realdata.ClipResult("camvid")  # no pair had corners enough: no value, not 0 %
    street.add("iou_ground", 0.8), street.add("iou_road", 0.6)
    assert realdata.measure_cells({"camvid": street})[:3] == ["0.800", "0.600", "-"]
    table = "\n".join(realdata.seed_lines({1: {0: {"openbot": low}, 5: {"openbot": high}}}))
    assert "`plane.seed` = 0, 5" in table and "| every frame | - |" in table
    with pytest.raises(SystemExit):
        realdata.main(["--quick", "--seeds", "x"])
    with pytest.raises(SystemExit):
        realdata.main(["--quick", "--seeds", "-1"])


def test_a_config_with_a_region_of_interest_is_refused(
    realdata: ModuleType, tmp_path: Path
) -> None:
    config = tmp_path / "roi.toml"
    config.write_text("[frames]\nroi_px = [0, 300, 960, 240]\n")
    with pytest.raises(SystemExit) as stopped:
        realdata.main(["--quick", "--clips", "openbot", "--config", str(config)])
    assert stopped.value.code == 2  # argparse's usage error
