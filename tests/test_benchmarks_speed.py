"""The speed benchmark runs end to end on a tiny clip (no timing is asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import av
import cv2
import numpy as np
import pytest

from tests.conftest import load_script
from vpcli.sources.video import GrayConverter

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "speed.py"


def test_speed_benchmark_writes_its_report(tmp_path: Path) -> None:
    out = tmp_path / "docs"
    args = ["--frames", "12", "--repeats", "1", "--out", str(out), "--workdir", str(tmp_path)]
    args += ["--real-frames", "6"]
    done = subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    text = (out / "benchmarks-speed.md").read_text(encoding="utf-8")
    for needle in (
        "| 1. decode only",
        "| 2. decode + default flow",
        "| 3. vpcli analyze, CSV + MCAP",
        "| 4. vpcli analyze, all outputs",
        "| 5. baseline",
        "3/2",
        "4/5",
        "| clip x10 | 120 |",
        "## Machine",
        "| CPU ms/frame | cores busy |",
        "CPU time per frame: decode + flow",
    ):
        assert needle in text
    # every row has its CPU time per frame: a number, not nan
    decode = next(line for line in text.splitlines() if line.startswith("| 1. decode only"))
    cpu_ms = float(decode.split("|")[4])
    assert cpu_ms > 0.0
    assert "| configuration |" in done.stdout
    chart = cv2.imread(str(out / "benchmarks-speed.png"))
    assert chart is not None and chart.shape[1] > 0
    speed = load_script(SCRIPT, "speed_bench_for_test")
    if speed.REAL_CLIP.is_file():  # the real dashcam's rows and their section
        for needle in ("| 6. real dashcam: decode", "| 7. real dashcam", "## On real footage"):
            assert needle in text
        row = next(line for line in text.splitlines() if line.startswith("| vpcli analyze"))
        assert 0.0 < float(row.split("|")[2]) < 5.0
    else:
        assert "On real footage" not in text


def test_fast_gray_conversion_equals_ffmpeg(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    path = tmp_path / "noise.mp4"
    for color_range in (1, 2):  # limited (MPEG) and full (JPEG) range
        with av.open(str(path), "w") as container:
            stream = container.add_stream("libx264", rate=10)
            stream.width, stream.height = 70, 46  # not multiples of 16: padded line strides
            stream.pix_fmt = "yuv420p"
            stream.codec_context.color_range = color_range
            for _ in range(3):
                image = rng.integers(0, 256, (46, 70, 3), dtype=np.uint8)
                frame = av.VideoFrame.from_ndarray(image, format="bgr24").reformat(format="yuv420p")
                container.mux(stream.encode(frame))
            container.mux(stream.encode(None))
        convert = GrayConverter()
        with av.open(str(path)) as container:
            for frame in container.decode(video=0):
                expected = frame.to_ndarray(format="gray")
                got = convert(frame)
                assert got.dtype == np.uint8 and got.flags.c_contiguous
                np.testing.assert_array_equal(got, expected)
        assert all(table is not None for table in convert._tables.values())  # the fast path ran


def test_batch_section_replaces_only_itself() -> None:
    sys.path.insert(0, str(SCRIPT.parent))
    import speed_batch

    notes = "<!-- notes below are kept when speed.py rewrites this file -->\nnotes\n"
    first = f"{speed_batch.BATCH_BEGIN}\nold figures\n{speed_batch.BATCH_END}\n"
    text = speed_batch.splice("# Speed\n\ncore figures\n\n" + notes, first)
    assert text.index("core figures") < text.index("old figures") < text.index("notes\n")
    assert speed_batch.kept_section(text) == first
    second = f"{speed_batch.BATCH_BEGIN}\nnew figures\n{speed_batch.BATCH_END}\n"
    again = speed_batch.splice(text, second)
    assert "old figures" not in again and again.count("new figures") == 1
    assert again.endswith(notes) and "core figures" in again


def test_ratios_are_also_paired_within_each_repeat() -> None:
    """Each repeat's ratio compares its own two runs; a target needs both estimates."""
    speed = load_script(SCRIPT, "speed_bench_under_test")
    rows = [
        speed.Row("decode", "1. decode only", [700.0, 760.0, 720.0], [2.0, 2.0, 2.0]),
        speed.Row("flow", "2. decode + default flow", [60.0, 80.0, 70.0], [30.0, 28.0, 29.0]),
        speed.Row("csv_mcap", "3. vpcli analyze, CSV + MCAP", [40.0, 55.0, 50.0], [45.0] * 3),
        speed.Row("all", "4. vpcli analyze, all outputs", [39.0, 54.0, 49.0], [46.0] * 3),
        speed.Row("baseline", "5. baseline", [7.0, 8.0, 7.5], [150.0] * 3),
    ]
    paired = speed.paired_ratios(rows)
    assert paired[0] == pytest.approx([40 / 60, 55 / 80, 50 / 70])
    assert paired[2] == pytest.approx([39 / 7, 54 / 8, 49 / 7.5])
    text = speed.report(
        rows, [], frames=12, repeats=3, baseline_frames=None, command="speed.py", started=[]
    )
    # of the medians 50 / 70 = 0.71 is over the target, the paired median 0.69 is not
    assert "| 3/2  analyze CSV+MCAP / decode+flow | 0.71 | 0.69 | 0.67, 0.69, 0.71 |" in text
    line = next(row for row in text.splitlines() if row.startswith("| 3/2"))
    assert line.endswith("| >= 0.7 | NOT met |")
    line = next(row for row in text.splitlines() if row.startswith("| 4/5"))
    assert line.endswith("| >= 5 | met |")
