"""benchmarks/wall_drive_overlay.py draws the wall drive with and without the rival first."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from tests.conftest import ROOT, load_script


def load_overlay() -> object:
    sys.path.insert(0, str(ROOT / "benchmarks"))  # it imports quality.py beside it
    return load_script(ROOT / "benchmarks" / "wall_drive_overlay.py", "wall_drive_overlay")


def test_the_picture_shows_both_settings_at_the_chosen_frames(tmp_path: Path) -> None:
    script = load_overlay()
    assert script.main(["--out", str(tmp_path)]) == 0  # type: ignore[attr-defined]
    picture = cv2.imread(str(tmp_path / "method-wall-drive.png"))
    assert picture is not None and picture.shape[0] > 400 and picture.shape[1] > 1000
    # the panels are the plane layers of the processed frames, and the settings differ
    import quality  # the benchmark beside it

    spec = next(s for s in quality.SPECS if s.name == "wall-drive")
    scene = quality.render_scene(spec, 40)
    from vpcli.config import PipelineParams

    on = script.panels(PipelineParams(), scene)  # type: ignore[attr-defined]
    off = script.panels(  # type: ignore[attr-defined]
        PipelineParams().with_overrides({"ground.rival_first": False}), scene
    )
    assert sorted(on) == sorted(off) == list(script.FRAMES)  # type: ignore[attr-defined]
    gray, plane, truth = on[36]
    assert gray.shape == plane.shape == truth.shape
    assert any(not np.array_equal(on[k][1], off[k][1]) for k in on)
