"""The Python API: vpcli.analyze writes the command's files, vpcli.frames the same results
in memory; import vpcli stays light; the examples of docs/api.md run."""

from __future__ import annotations

import csv
import io
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

import vpcli
from vpcli.cli import app
from vpcli.errors import InputError, UsageError
from vpcli.sinks.csv_table import HEADER, format_row

ROOT = Path(__file__).resolve().parents[1]
CLIP = ROOT / "sample_data" / "room" / "camera.mp4"
API_DOC = ROOT / "docs" / "api.md"


def _run_command(args: list[str]) -> None:
    """Run ``vpcli analyze`` in this process; fail with its output."""
    result = CliRunner().invoke(app, ["analyze", *args])
    assert result.exit_code == 0, result.output


def test_analyze_writes_the_files_of_the_command(tmp_path: Path) -> None:
    by_command = tmp_path / "command"
    _run_command(
        [
            *(str(CLIP), "--out", str(by_command), "--every", "2", "--max-frames", "12"),
            *("--tolerance", "0.4", "--layers", "--no-rrd", "--quiet"),
        ]
    )
    by_api = tmp_path / "api"
    summary = vpcli.analyze(
        CLIP,
        out=by_api,
        params={"plane.tolerance_px": 0.4},
        selection=vpcli.FrameSelection(every=2, max_frames=12),
        layers=True,
        rrd=False,
    )
    assert isinstance(summary, vpcli.RunSummary)
    assert summary.frames_read == 12 and summary.frames_analysed == 11
    for name in ("analysis.csv", "analysis.mcap"):
        assert (by_api / name).read_bytes() == (by_command / name).read_bytes(), name
    assert sorted(p.name for p in by_api.iterdir()) == [
        "analysis.csv",
        "analysis.mcap",
        "params.toml",
        "summary.json",
    ]


def test_analyze_with_other_parameters_writes_other_files(tmp_path: Path) -> None:
    """The byte comparison above can fail: the parameters reach the run."""
    selection = vpcli.FrameSelection(max_frames=6)
    vpcli.analyze(CLIP, out=tmp_path / "a", selection=selection, rrd=False)
    vpcli.analyze(
        str(CLIP),
        out=str(tmp_path / "b"),
        params={"control.max_translation_m": 0.01},
        selection=selection,
        rrd=False,
    )
    a = (tmp_path / "a" / "analysis.csv").read_bytes()
    b = (tmp_path / "b" / "analysis.csv").read_bytes()
    assert a != b


def test_frames_yields_the_rows_of_the_csv(tmp_path: Path) -> None:
    _run_command(
        [str(CLIP), "--out", str(tmp_path), "--max-frames", "10", "--tm", "0.01", "--no-rrd", "-q"]
    )
    with (tmp_path / "analysis.csv").open(newline="") as f:
        expected = list(csv.DictReader(f))
    with vpcli.frames(
        CLIP,
        params={"control.max_translation_m": 0.01},
        selection=vpcli.FrameSelection(max_frames=10),
    ) as results:
        rows = [vpcli.control_row(r) for r in results]
    assert len(rows) == len(expected) == 9
    got = list(csv.DictReader(io.StringIO(HEADER + "".join(map(format_row, rows)))))
    assert got == expected


def test_frames_closes_the_source_when_exhausted_closed_or_left() -> None:
    selection = vpcli.FrameSelection(max_frames=4)
    results = vpcli.frames(CLIP, selection=selection)
    source = results._source
    assert source._container is not None  # type: ignore[attr-defined]
    assert len(list(results)) == 3
    assert source._container is None  # type: ignore[attr-defined]

    results = vpcli.frames(CLIP, selection=selection)
    next(results)
    results.close()
    assert results._source._container is None  # type: ignore[attr-defined]
    assert list(results) == []

    with vpcli.frames(CLIP, selection=selection, layers=True) as results:
        first = next(results)
        assert first.layers is not None and first.layers.dominant_plane.ndim == 2
    assert results._source._container is None  # type: ignore[attr-defined]


def test_frames_raises_bad_arguments_at_once(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="input not found"):
        vpcli.frames(tmp_path / "missing.mp4")
    with pytest.raises(UsageError, match=r"plane\.tolerance_px"):
        vpcli.frames(CLIP, params={"plane.tolerance_px": -1.0})
    with pytest.raises(UsageError, match="does not fit the 320x240 frame"):
        vpcli.frames(CLIP, params={"frames.roi_px": (0, 0, 5000, 5000)})


def test_analyze_refuses_to_overwrite_and_writes_nothing_for_a_bad_roi(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with pytest.raises(UsageError, match="does not fit"):
        vpcli.analyze(CLIP, out=out, params={"frames.roi_px": (0, 0, 5000, 5000)})
    assert not out.exists()


HEAVY = ("numpy", "cv2", "av", "rerun", "mcap", "matplotlib", "rich", "vpcli.core")


def test_import_vpcli_imports_no_heavy_library() -> None:
    code = (
        "import sys, vpcli; names = sorted(vpcli.__all__); "
        f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules)); "
        "print(callable(vpcli.analyze), callable(vpcli.frames))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    heavy, lazy = done.stdout.splitlines()
    assert heavy == ""
    assert lazy == "True True"


def test_every_public_name_resolves() -> None:
    for name in vpcli.__all__:
        assert getattr(vpcli, name) is not None, name
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        vpcli.nothing  # type: ignore[attr-defined]  # noqa: B018


def _python_blocks(text: str) -> list[str]:
    """The ```python blocks of a markdown text."""
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_the_examples_of_docs_api_run(tmp_path: Path) -> None:
    """Each ```python block of docs/api.md runs as written, from a folder with sample_data."""
    blocks = _python_blocks(API_DOC.read_text(encoding="utf-8"))
    assert len(blocks) >= 2
    (tmp_path / "sample_data").symlink_to(ROOT / "sample_data")
    for block in blocks:
        done = subprocess.run(
            [sys.executable, "-c", block],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
        assert done.returncode == 0, f"{block}\n{done.stderr}"
        assert done.stdout.strip(), block
    assert (tmp_path / "runs" / "room-every-2" / "analysis.csv").is_file()


def test_a_roi_that_does_not_fit_stops_the_command_before_any_output(tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = CliRunner().invoke(
        app, ["analyze", str(CLIP), "--out", str(out), "--roi", "0,0,400,100", "-q"]
    )
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [
        "vpcli: error: region of interest x=0 y=0 w=400 h=100 does not fit the 320x240 frame"
    ]
    assert not out.exists()


def test_a_later_frame_the_roi_does_not_fit_stops_the_run_there(tmp_path: Path) -> None:
    import cv2

    from tests.conftest import drive_frames

    frames = tmp_path / "frames"
    frames.mkdir()
    for i, img in enumerate([*drive_frames(6), *drive_frames(3, width=64, height=48)]):
        cv2.imwrite(str(frames / f"{i:02d}.png"), img)
    out = tmp_path / "run"
    result = CliRunner().invoke(
        app, ["analyze", str(frames), "--roi", "0,0,200,200", "-o", str(out), "--no-rrd", "-q"]
    )
    assert result.exit_code == 2
    assert "does not fit the 64x48 frame" in result.output
    assert (out / "analysis.csv").read_text().count("\n") == 1 + 5  # the pairs before it
    assert "after 7 frames" in (out / "summary.json").read_text()
