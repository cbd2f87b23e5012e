"""benchmarks/realdata.py in its --quick form on ../shared/realdata (skipped when absent)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from tests.conftest import REALDATA

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [
    pytest.mark.realdata,
    pytest.mark.skipif(not REALDATA.is_dir(), reason="no ../shared/realdata"),
]


def test_quick_run_measures_every_clip_for_the_defaults_and_the_paper(tmp_path: Path) -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import realdata
    finally:
        sys.path.pop(0)
    out = tmp_path / "figures.json"
    assert realdata.main(["--quick", "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    assert set(figures) == {"defaults", "paper (docs/paper.toml)"}
    for per_clip in figures.values():
        assert set(per_clip) == {"camvid", "dashcam", "openbot"}
        camvid, dashcam, openbot = per_clip["camvid"], per_clip["dashcam"], per_clip["openbot"]
        assert set(camvid["means"]) == {"iou_ground", "iou_road"}
        assert set(dashcam["means"]) == {"lane_plane", "sky_plane"}
        assert set(openbot["means"]) == {"lower_plane", "top_plane"}
        for clip in per_clip.values():
            assert sum(clip["statuses"].values()) == 5  # 6 frames make 5 pairs
            assert all(0.0 <= v <= 1.0 for v in clip["means"].values())
    # the ground rule keeps the lane ahead and drops the sky where the paper's rule fails
    d = figures["defaults"]["dashcam"]["means"]
    assert d["lane_plane"] > 0.5 > d["sky_plane"]


def test_strides_keep_every_kth_frame_and_are_reported(tmp_path: Path) -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import realdata
    finally:
        sys.path.pop(0)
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
