"""benchmarks/ablation.py in its --quick form: each piece switched off is measured."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from tests.conftest import REALDATA

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ablation():  # type: ignore[no-untyped-def]
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import ablation as module
    finally:
        sys.path.pop(0)
    return module


def test_quick_ablation_measures_the_pieces_it_is_given(ablation, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "rows.json"
    only = "defaults,without the horizon"
    assert ablation.main(["--quick", "--only", only, "--json", str(out)]) == 0
    rows = {r["setting"]: r for r in json.loads(out.read_text())}
    assert set(rows) == {"defaults", "without the horizon"}
    assert rows["without the horizon"]["overrides"] == {"ground.horizon": False}
    for row in rows.values():
        assert 0.0 < row["scenes_mean_iou"] <= 1.0
        assert row["turn_frames"] > 0
    if REALDATA.is_dir():
        assert set(rows["defaults"]["real"]) == {"camvid", "dashcam", "openbot"}
        # without the horizon the dashcam's sky is taken for ground, with it not
        sky = {name: row["real"]["dashcam"]["sky_plane"] for name, row in rows.items()}
        assert sky["defaults"] < 0.1 < 0.5 < sky["without the horizon"]


def test_unknown_settings_are_refused(ablation) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SystemExit) as exc:
        ablation.main(["--quick", "--only", "without the moon"])
    assert exc.value.code == 2


def test_the_page_lists_every_setting_and_its_overrides(ablation) -> None:  # type: ignore[no-untyped-def]
    row = ablation.Row("without the normal", {"ground.normal": False}, scenes_mean_iou=0.5)
    page = ablation.markdown([ablation.Row("defaults", {}), row], "python benchmarks/ablation.py")
    assert "| without the normal |" in page
    assert "- without the normal: `ground.normal = false`" in page
