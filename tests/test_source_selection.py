"""--every, --start, --end and --max-frames applied inside the sources: the same frames and
CSV as selecting from every decoded frame, without decoding the frames they drop."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from tests.conftest import drive_frames, write_video
from tests.mcap_fixtures import raw_payload, write_foxglove_protobuf, write_ros2
from vpcli.cli import app
from vpcli.config import PipelineParams
from vpcli.core.pipeline import Pipeline
from vpcli.run import run_analysis
from vpcli.sinks.csv_table import ControlCsvWriter
from vpcli.sources import Frame, FramePicker, FrameSelection, SourceOptions, open_source
from vpcli.sources.images import ImageFolderSource
from vpcli.sources.mcap_log import McapSource
from vpcli.sources.video import GrayConverter

N_FRAMES = 24
MCAP_T0_NS = 1_700_000_000_000_000_000
MCAP_STEP_NS = 100_000_000


def reference_select(frames: Iterator[Frame], selection: FrameSelection) -> Iterator[Frame]:
    """The selection as vpcli applied it before 0.2, to every decoded frame: the oracle."""
    first_ns: int | None = None
    kept = 0
    seen = 0
    start_ns = round(selection.start_s * 1e9)
    end_ns = None if selection.end_s is None else round(selection.end_s * 1e9)
    for frame in frames:
        if first_ns is None:
            first_ns = frame.timestamp_ns
        rel = frame.timestamp_ns - first_ns
        if rel < start_ns:
            continue
        if end_ns is not None and rel > end_ns:
            return
        seen += 1
        if (seen - 1) % selection.every:
            continue
        yield frame
        kept += 1
        if selection.max_frames is not None and kept >= selection.max_frames:
            return


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The same 24 drive frames as a video, an image folder and two MCAP kinds, at 10 Hz."""
    root = tmp_path_factory.mktemp("selection")
    frames = drive_frames(N_FRAMES)
    folder = root / "frames"
    folder.mkdir()
    for i, img in enumerate(frames):
        cv2.imwrite(str(folder / f"{i:04d}.png"), img)
    payloads = [raw_payload(cv2.cvtColor(f, cv2.COLOR_GRAY2RGB), "mono8") for f in frames]
    times = [MCAP_T0_NS + i * MCAP_STEP_NS for i in range(N_FRAMES)]
    return {
        "video": write_video(root / "drive.mp4", frames, fps=10),
        "images": folder,
        "ros2": write_ros2(root / "ros2.mcap", payloads, log_times_ns=times),
        "foxglove": write_foxglove_protobuf(root / "fox.mcap", payloads, log_times_ns=times),
    }


OPTIONS = SourceOptions(fps=10.0)
SELECTIONS = [
    FrameSelection(start_s=0.5, every=3),
    FrameSelection(every=4, max_frames=3),
    FrameSelection(start_s=0.25, end_s=1.55, every=2),
    FrameSelection(start_s=0.0, end_s=0.9),
    FrameSelection(start_s=99.0),
]


def _frames(
    path: Path, picker: FramePicker, options: SourceOptions = OPTIONS
) -> list[tuple[int, int, bytes]]:
    """Read (index, time, pixels) of the frames a picker keeps."""
    with open_source([path], options) as source:
        return [(f.index, f.timestamp_ns, f.image.tobytes()) for f in source.frames(picker)]


def _reference(
    path: Path, selection: FrameSelection, options: SourceOptions = OPTIONS
) -> list[tuple[int, int, bytes]]:
    """Read (index, time, pixels) of every frame, then select them as before."""
    with open_source([path], options) as source:
        chosen = reference_select(iter(source), selection)
        return [(f.index, f.timestamp_ns, f.image.tobytes()) for f in chosen]


@pytest.mark.parametrize("kind", ["video", "images", "ros2", "ros2 header", "foxglove"])
@pytest.mark.parametrize("selection", SELECTIONS, ids=str)
def test_a_source_keeps_the_frames_the_old_selection_kept(
    inputs: dict[str, Path], kind: str, selection: FrameSelection
) -> None:
    name, _, time_base = kind.partition(" ")
    options = SourceOptions(fps=10.0, time_base="header") if time_base else OPTIONS
    got = _frames(inputs[name], FramePicker(selection), options)
    expected = _reference(inputs[name], selection, options)
    assert [g[:2] for g in got] == [e[:2] for e in expected]
    assert got == expected
    if selection.start_s < 10:
        assert got, "the selection keeps some frames"


def _count_calls(monkeypatch: pytest.MonkeyPatch, owner: Any, name: str) -> list[int]:
    """Count the calls of a method (patched on its class)."""
    calls: list[int] = []
    original = getattr(owner, name)

    def counted(*args: Any, **kwargs: Any) -> Any:
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, counted)
    return calls


@pytest.mark.parametrize(
    ("kind", "owner", "method"),
    [
        ("video", GrayConverter, "__call__"),
        ("images", ImageFolderSource, "_read"),
        ("ros2", McapSource, "_fields"),
        ("foxglove", McapSource, "_image"),
    ],
)
def test_the_frames_a_selection_drops_are_not_decoded(
    inputs: dict[str, Path], monkeypatch: pytest.MonkeyPatch, kind: str, owner: Any, method: str
) -> None:
    selection = FrameSelection(start_s=0.5, every=3)
    calls = _count_calls(monkeypatch, owner, method)
    kept = _frames(inputs[kind], FramePicker(selection))
    assert len(kept) == 7  # frames 5, 8, ..., 23
    # the first frame is decoded for the origin of the times, then only the kept ones
    assert len(calls) == len(kept) + 1


def test_the_picker_counts_the_frames_before_an_empty_window(inputs: dict[str, Path]) -> None:
    picker = FramePicker(FrameSelection(start_s=99.0))
    assert _frames(inputs["images"], picker) == []
    assert picker.offered == N_FRAMES
    assert picker.first_ns == 0
    assert picker.last_ns == round((N_FRAMES - 1) * 1e9 / 10)


def test_a_damaged_kept_frame_gives_its_place_to_the_next(tmp_path: Path) -> None:
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, img in enumerate(drive_frames(10, width=64, height=48)):
        cv2.imwrite(str(folder / f"{i:04d}.png"), img)
    (folder / "0003.png").write_bytes(b"not a png")  # frame 3 would be kept by --every 3
    selection = FrameSelection(every=3)
    with ImageFolderSource(folder, fps=10.0) as source:
        got = [f.index for f in source.frames(FramePicker(selection))]
        assert source.stats.undecodable == 1
    with ImageFolderSource(folder, fps=10.0) as source:
        expected = [f.index for f in reference_select(iter(source), selection)]
    assert got == expected == [0, 4, 7]


def _reference_csv(path: Path, selection: FrameSelection, out: Path) -> str:
    """The CSV of the pipeline over the old selection of every decoded frame."""
    with open_source([path], OPTIONS) as source:
        frames = reference_select(iter(source), selection)
        run_analysis(frames, Pipeline(PipelineParams()), [ControlCsvWriter(out)])
    return out.read_text()


@pytest.mark.parametrize("kind", ["video", "images", "ros2"])
def test_analyze_every_3_from_half_a_second_writes_the_old_csv(
    inputs: dict[str, Path], tmp_path: Path, kind: str
) -> None:
    out = tmp_path / "run"
    args = ["analyze", str(inputs[kind]), "--out", str(out), "--every", "3", "--start", "0.5"]
    fps = ["--fps", "10"] if kind == "images" else []
    result = CliRunner().invoke(app, [*args, *fps, "--no-rrd", "--quiet"])
    assert result.exit_code == 0, result.output
    expected = _reference_csv(
        inputs[kind], FrameSelection(start_s=0.5, every=3), tmp_path / "reference.csv"
    )
    got = (out / "analysis.csv").read_text()
    assert got == expected
    assert len(got.splitlines()) == 1 + 6  # header, then 7 frames give 6 pairs
    assert np.all([line.split(",")[0] != "" for line in got.splitlines()[1:]])
