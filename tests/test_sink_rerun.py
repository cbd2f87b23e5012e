"""Tests of the Rerun sink: finalised files, read-back, determinism, interrupted runs."""

from __future__ import annotations

import dataclasses
import math
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pytest
import rerun.chunk

from vpcli.config import FieldParams, PipelineParams
from vpcli.core import FrameResult, MotionCommand, Pipeline, Status
from vpcli.errors import OutputError
from vpcli.sinks import rerun_rrd
from vpcli.sinks.rerun_rrd import RerunSink

FRAME_NS = 33_333_333
START_NS = 1_000_000_000


def textured_frames(width: int, height: int, count: int, seed: int = 0) -> Iterator[np.ndarray]:
    """Yield gray frames of a floor texture moving down with a fixed textured box on it."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, (height // 4 + 2, width // 4 + 2), dtype=np.uint8)
    floor = cv2.resize(coarse, (width * 2, height * 2), interpolation=cv2.INTER_CUBIC)
    box = cv2.resize(
        rng.integers(0, 256, (8, 8), dtype=np.uint8),
        (width // 4, height // 2),
        interpolation=cv2.INTER_NEAREST,
    )
    for i in range(count):
        shift = np.array([[1, 0, -width / 2], [0, 1, -height / 2 + 1.5 * i]], np.float32)
        frame = cv2.warpAffine(floor, shift, (width, height), flags=cv2.INTER_LINEAR)
        frame[height // 4 : height // 4 + box.shape[0], width // 8 : width // 8 + box.shape[1]] = (
            box
        )
        yield frame


def analyse(width: int, height: int, count: int) -> list[FrameResult]:
    """Run the pipeline with layers on the synthetic sequence."""
    pipeline = Pipeline(PipelineParams(), layers=True)
    results = []
    for i, frame in enumerate(textured_frames(width, height, count)):
        result = pipeline.step(frame, frame_index=i, timestamp_ns=START_NS + i * FRAME_NS)
        if result is not None:
            results.append(result)
    return results


@pytest.fixture(scope="module")
def results() -> list[FrameResult]:
    """Five analysed frame pairs of a 160x120 sequence, the last one marked as failed."""
    out = analyse(160, 120, 6)
    assert len(out) == 5
    assert all(r.layers is not None for r in out)
    nan = float("nan")
    out[-1] = dataclasses.replace(
        out[-1], status=Status.NO_PLANE, command=MotionCommand(nan, nan, nan, nan, nan)
    )
    return out


def rerun_exe() -> str:
    """Return the rerun CLI next to the interpreter or on PATH; skip when absent."""
    beside = Path(sys.executable).with_name("rerun")
    if beside.exists():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        pytest.skip("the rerun CLI is not installed")
    return found


def rrd(*args: str | Path) -> subprocess.CompletedProcess[str]:
    """Run ``rerun rrd ARGS`` and return the completed process."""
    return subprocess.run(
        [rerun_exe(), "rrd", *map(str, args)], capture_output=True, text=True, timeout=120
    )


def write(path: Path, results: list[FrameResult], **kwargs: object) -> Path:
    """Write results to a recording and return its path."""
    params = kwargs.pop("params", PipelineParams())
    assert isinstance(params, PipelineParams)
    with RerunSink(path, recording_name="test", params=params, **kwargs) as sink:  # type: ignore[arg-type]
        for result in results:
            sink.write(result)
    return path


def temporal_chunks(path: Path) -> dict[str, list[pa.RecordBatch]]:
    """Return the record batches of the non-static chunks of a recording, by entity path."""
    by_entity: dict[str, list[pa.RecordBatch]] = {}
    for chunk in rerun.chunk.RrdReader(path).stream().to_chunks():
        if not chunk.is_static:
            by_entity.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return by_entity


def column(batches: list[pa.RecordBatch], name: str) -> list[Any]:
    """Return one column of those record batches that have it, as a Python list."""
    values: list[Any] = []
    for batch in batches:
        if name in batch.schema.names:
            values.extend(batch.column(name).to_pylist())
    return values


def test_file_is_finalised_and_verifies(tmp_path: Path, results: list[FrameResult]) -> None:
    """The file exists under its final name, no .part remains, and it verifies."""
    path = write(tmp_path / "analysis.rrd", results)
    assert path.is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["analysis.rrd"]
    proc = rrd("verify", path)
    assert proc.returncode == 0, proc.stderr


def test_entities_and_frames_read_back(tmp_path: Path, results: list[FrameResult]) -> None:
    """Every per-frame entity has one row per frame on the frame and time timelines."""
    path = write(tmp_path / "analysis.rrd", results)
    chunks = temporal_chunks(path)
    per_frame = [
        rerun_rrd.ENTITY_IMAGE,
        rerun_rrd.ENTITY_PLANE,
        rerun_rrd.ENTITY_FORCE,
        rerun_rrd.ENTITY_GRADIENT,
        rerun_rrd.ENTITY_POTENTIAL,
        rerun_rrd.ENTITY_PLANAR_FLOW,
        rerun_rrd.ENTITY_FORCE_X,
        rerun_rrd.ENTITY_FORCE_Y,
        rerun_rrd.ENTITY_THETA,
        rerun_rrd.ENTITY_TRANSLATION,
        rerun_rrd.ENTITY_ROTATION,
        rerun_rrd.ENTITY_PLANE_FRACTION,
    ]
    expected_frames = [r.frame_index for r in results]
    for entity in per_frame:
        batches = chunks.get("/" + entity)
        assert batches, f"{entity} missing; found {sorted(chunks)}"
        assert sorted(column(batches, rerun_rrd.TIMELINE_FRAME)) == expected_frames, entity
        times = [
            v
            for b in batches
            for v in b.column(rerun_rrd.TIMELINE_TIME).cast(pa.int64()).to_pylist()
        ]
        assert sorted(times) == [r.timestamp_ns for r in results], entity


def test_field_origins_logged_once(tmp_path: Path, results: list[FrameResult]) -> None:
    """Arrow origins of the fields are logged with the first frame only."""
    path = write(tmp_path / "analysis.rrd", results)
    batches = temporal_chunks(path)["/" + rerun_rrd.ENTITY_POTENTIAL]
    origins = [v for v in column(batches, "Arrows2D:origins") if v is not None]
    assert len(origins) == 1
    first = results[0].layers
    assert first is not None
    assert len(origins[0]) == len(first.grid_x_px)


def test_frames_without_a_command_are_gaps_in_the_plots(
    tmp_path: Path, results: list[FrameResult]
) -> None:
    """A frame whose status is not ok clears the command series (a gap), never plots 0."""
    path = write(tmp_path / "analysis.rrd", results)
    chunks = temporal_chunks(path)
    last = results[-1].frame_index
    command_series = (
        rerun_rrd.ENTITY_FORCE_X,
        rerun_rrd.ENTITY_FORCE_Y,
        rerun_rrd.ENTITY_THETA,
        rerun_rrd.ENTITY_TRANSLATION,
        rerun_rrd.ENTITY_ROTATION,
    )
    for entity in command_series:
        batches = chunks["/" + entity]
        values: dict[int, Any] = {}
        cleared: list[int] = []
        for batch in batches:
            frames = batch.column(rerun_rrd.TIMELINE_FRAME).to_pylist()
            if "Scalars:scalars" in batch.schema.names:
                values.update(zip(frames, batch.column("Scalars:scalars").to_pylist(), strict=True))
            if "Clear:is_recursive" in batch.schema.names:
                cleared.extend(frames)
        assert cleared == [last], entity
        assert last not in values, entity
        assert sorted(values) == [r.frame_index for r in results[:-1]], entity
        assert all(math.isfinite(v[0]) for v in values.values())
    fractions = column(chunks["/" + rerun_rrd.ENTITY_PLANE_FRACTION], "Scalars:scalars")
    assert len(fractions) == len(results)  # the plane fraction is plotted in every frame
    for entity in (rerun_rrd.ENTITY_IMAGE, rerun_rrd.ENTITY_PLANE):
        assert last in column(chunks["/" + entity], rerun_rrd.TIMELINE_FRAME)


def test_identical_runs_compare_equal(tmp_path: Path, results: list[FrameResult]) -> None:
    """Two runs on the same input give recordings rerun finds equal; other data differs."""
    a = write(tmp_path / "a.rrd", results)
    b = write(tmp_path / "b.rrd", results)
    proc = rrd("compare", a, b)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    c = write(tmp_path / "c.rrd", results[:-1])
    assert rrd("compare", a, c).returncode != 0


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_interrupted_run_leaves_verified_file(
    tmp_path: Path, results: list[FrameResult], error: type[BaseException]
) -> None:
    """An exception inside the with block still finalises and renames the file."""
    path = tmp_path / "analysis.rrd"
    with (
        pytest.raises(error),
        RerunSink(path, recording_name="test", params=PipelineParams()) as sink,
    ):
        sink.write(results[0])
        sink.write(results[1])
        raise error
    assert sorted(p.name for p in tmp_path.iterdir()) == ["analysis.rrd"]
    proc = rrd("verify", path)
    assert proc.returncode == 0, proc.stderr
    frames = column(temporal_chunks(path)["/" + rerun_rrd.ENTITY_IMAGE], "frame")
    assert sorted(frames) == [results[0].frame_index, results[1].frame_index]


def test_close_is_idempotent_and_write_after_close_fails(
    tmp_path: Path, results: list[FrameResult]
) -> None:
    """close() twice is harmless; writing to a closed sink is an OutputError."""
    sink = RerunSink(tmp_path / "x.rrd", recording_name="test", params=PipelineParams())
    sink.write(results[0])
    sink.close()
    sink.close()
    with pytest.raises(OutputError):
        sink.write(results[1])
    assert rrd("verify", tmp_path / "x.rrd").returncode == 0


def test_unwritable_path_is_output_error(tmp_path: Path) -> None:
    """A missing folder gives OutputError naming the path."""
    path = tmp_path / "missing" / "analysis.rrd"
    with pytest.raises(OutputError, match=r"cannot write .*analysis\.rrd"):
        RerunSink(path, recording_name="test", params=PipelineParams())


def test_extra_entities_at_the_set_time(tmp_path: Path, results: list[FrameResult]) -> None:
    """The recording stream takes a caller's own entities at the set time."""
    import rerun as rr

    path = tmp_path / "sim.rrd"
    with RerunSink(path, recording_name="sim", params=PipelineParams()) as sink:
        for result in results[:2]:
            sink.write(result)
            sink.set_time(result.frame_index, result.timestamp_ns)
            sink.recording.log("map/robot", rr.Points2D([[1.0, 2.0]]))
    assert rrd("verify", path).returncode == 0
    frames = column(temporal_chunks(path)["/map/robot"], "frame")
    assert sorted(frames) == [r.frame_index for r in results[:2]]


@pytest.mark.parametrize(("grid_step_px", "drawn_px"), [(24, [24.0, -12.0]), (16, [16.0, -8.0])])
def test_field_arrow_scale_follows_grid_step(
    tmp_path: Path, results: list[FrameResult], grid_step_px: int, drawn_px: list[float]
) -> None:
    """A field vector of 8 units is drawn one grid step long, whatever the grid's step."""
    layers = results[0].layers
    assert layers is not None
    gradient = np.tile(np.array([8.0, -4.0], np.float32), (len(layers.gradient), 1))
    result = dataclasses.replace(results[0], layers=dataclasses.replace(layers, gradient=gradient))
    params = dataclasses.replace(PipelineParams(), field=FieldParams(grid_step_px=grid_step_px))
    path = write(tmp_path / "s.rrd", [result], params=params)
    batches = temporal_chunks(path)["/" + rerun_rrd.ENTITY_GRADIENT]
    (logged,) = column(batches, "Arrows2D:vectors")
    assert len(logged) > 0
    np.testing.assert_array_equal(np.array(logged), np.tile(drawn_px, (len(logged), 1)))


def test_force_arrow_stays_inside_the_image(tmp_path: Path, results: list[FrameResult]) -> None:
    """Small forces are drawn linearly; a huge force is shortened to stay in the image."""
    from vpcli.sinks.display import FORCE_ARROW_FRACTION_PER_UNIT, FORCE_ARROW_MAX_FRACTION

    small = dataclasses.replace(
        results[0], command=dataclasses.replace(results[0].command, force_x=2.0, force_y=-3.0)
    )
    huge = dataclasses.replace(
        results[1], command=dataclasses.replace(results[1].command, force_x=300.0, force_y=-400.0)
    )
    path = write(tmp_path / "f.rrd", [small, huge])
    batches = temporal_chunks(path)["/" + rerun_rrd.ENTITY_FORCE]
    vectors = column(batches, "Arrows2D:vectors")
    origins = column(batches, "Arrows2D:origins")
    assert results[0].layers is not None
    h, w = results[0].layers.image.shape
    per_unit = FORCE_ARROW_FRACTION_PER_UNIT * min(h, w)
    np.testing.assert_allclose(vectors[0][0], [2.0 * per_unit, -3.0 * per_unit], atol=0.25)
    dx, dy = vectors[1][0]
    assert math.hypot(dx, dy) == pytest.approx(FORCE_ARROW_MAX_FRACTION * min(h, w), abs=0.25)
    assert math.atan2(dy, dx) == pytest.approx(math.atan2(-400.0, 300.0), abs=0.01)
    for (ox, oy), (vx, vy) in zip((o[0] for o in origins), (v[0] for v in vectors), strict=True):
        assert 0 <= ox + vx <= w and 0 <= oy + vy <= h


def test_images_every_n_frames_plots_every_frame(
    tmp_path: Path, results: list[FrameResult]
) -> None:
    """images_every=2 logs image, plane and fields on every 2nd frame; plots on all."""
    path = write(tmp_path / "n.rrd", results, images_every=2)
    chunks = temporal_chunks(path)
    every = [r.frame_index for r in results]
    for entity in (rerun_rrd.ENTITY_IMAGE, rerun_rrd.ENTITY_PLANE, rerun_rrd.ENTITY_POTENTIAL):
        assert sorted(column(chunks["/" + entity], "frame")) == every[::2], entity
    for entity in (rerun_rrd.ENTITY_PLANE_FRACTION, rerun_rrd.ENTITY_FORCE):
        assert sorted(column(chunks["/" + entity], "frame")) == every, entity
    with pytest.raises(ValueError, match="images_every"):
        RerunSink(tmp_path / "bad.rrd", recording_name="x", params=PipelineParams(), images_every=0)


def test_plane_png_colours_the_plane_and_the_obstacles(results: list[FrameResult]) -> None:
    """The plane PNG decodes to PLANE_RGBA on plane pixels and OBSTACLE_RGBA elsewhere."""
    import io

    from PIL import Image

    layers = results[0].layers
    assert layers is not None
    plane = layers.dominant_plane
    assert 0 < (plane > 0).mean() < 1
    rgba = np.array(Image.open(io.BytesIO(rerun_rrd.plane_png(plane))).convert("RGBA"))
    assert rgba.shape == (*plane.shape, 4)
    assert (rgba[plane > 0] == rerun_rrd.PLANE_RGBA).all()
    assert (rgba[plane == 0] == rerun_rrd.OBSTACLE_RGBA).all()


def test_bytes_per_frame_at_default_size(tmp_path: Path) -> None:
    """A 640x480 input (processed at 320x240) stays well under 40 kB per frame."""
    results = analyse(640, 480, 11)
    path = write(tmp_path / "big.rrd", results)
    assert path.stat().st_size / len(results) < 40_000


def blueprint_views(path: Path) -> list[tuple[str, str]]:
    """Return (view class, space origin) of every view in the recording's blueprint."""
    reader = rerun.chunk.RrdReader(path)
    (store,) = reader.blueprints()
    views: list[tuple[str, str]] = []
    for chunk in reader.stream(store=store).to_chunks():
        batch = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in batch.schema.names:
            kinds = batch.column("ViewBlueprint:class_identifier").to_pylist()
            origins = batch.column("ViewBlueprint:space_origin").to_pylist()
            views.extend((k[0], o[0]) for k, o in zip(kinds, origins, strict=True))
    return sorted(views)


@pytest.mark.parametrize("extra", [False, True])
def test_blueprint_is_sent(tmp_path: Path, results: list[FrameResult], extra: bool) -> None:
    """The blueprint has the camera and field views, five plots, and the caller's views."""
    import rerun.blueprint as rrb

    views_in = [rrb.Spatial2DView(name="extra", origin="extra")] if extra else []
    path = write(tmp_path / "bp.rrd", results[:1], views=views_in)
    views = blueprint_views(path)
    assert sum(kind == "TimeSeries" for kind, _ in views) == 5
    assert ("2D", rerun_rrd.ENTITY_CAMERA) in views
    assert ("2D", "/") in views
    assert (("2D", "extra") in views) is extra
    assert len(views) == 7 + extra


def test_analyze_rrd_images_every(drive_video: Path, tmp_path: Path) -> None:
    """``vpcli analyze --rrd-images-every 3`` logs every 3rd image and every plot point."""
    from typer.testing import CliRunner

    from vpcli.cli import app

    out = tmp_path / "run"
    result = CliRunner().invoke(
        app, ["analyze", str(drive_video), "-o", str(out), "--rrd-images-every", "3"]
    )
    assert result.exit_code == 0, result.output
    chunks = temporal_chunks(out / "analysis.rrd")
    frames = list(range(1, 12))
    assert sorted(column(chunks["/" + rerun_rrd.ENTITY_IMAGE], "frame")) == frames[::3]
    assert sorted(column(chunks["/" + rerun_rrd.ENTITY_PLANE_FRACTION], "frame")) == frames


def test_camera_and_field_views_are_framed_on_the_image(
    tmp_path: Path, results: list[FrameResult]
) -> None:
    """The two image views get visual bounds of the processed image: arrows cannot shrink it."""
    path = write(tmp_path / "bounds.rrd", results)
    reader = rerun.chunk.RrdReader(path)
    (store,) = reader.blueprints()
    bounds = []
    for chunk in reader.stream(store=store).to_chunks():
        batch = chunk.to_record_batch()
        if "VisualBounds2D:range" in batch.schema.names:
            bounds.extend(v[0] for v in batch.column("VisualBounds2D:range").to_pylist())
    assert results[0].layers is not None
    h, w = results[0].layers.image.shape
    assert bounds == [{"x_range": [0.0, float(w)], "y_range": [0.0, float(h)]}] * 2
