"""Bad input, faults and interruptions: exit codes, one-line messages, valid partial outputs."""

from __future__ import annotations

import csv
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from tests.conftest import drive_frames, write_video
from vpcli.cli import app
from vpcli.sinks.control_series import COLUMNS

runner = CliRunner()


def invoke(*args: str) -> object:
    return runner.invoke(app, list(args))


def error_lines(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith("vpcli: error:")]


def assert_one_line_error(result: object, code: int, fragment: str) -> None:
    assert result.exit_code == code, result.output  # type: ignore[attr-defined]
    out = result.output  # type: ignore[attr-defined]
    assert "Traceback" not in out
    lines = error_lines(out)
    assert len(lines) == 1, out
    assert fragment in lines[0]


def assert_valid_outputs(folder: Path, *, rrd: bool = True) -> list[dict[str, str]]:
    """Every output file opens with its reader; return the CSV rows."""
    assert not list(folder.glob("*.part")), list(folder.iterdir())
    text = (folder / "analysis.csv").read_text()
    assert text.endswith("\n")
    rows = list(csv.DictReader(text.splitlines()))
    for row in rows:
        assert tuple(row) == COLUMNS and None not in row.values()
    from mcap.reader import make_reader

    with (folder / "analysis.mcap").open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        messages = list(reader.iter_messages(topics=["/vp/control"]))
    assert len(messages) == len(rows)
    if rrd:
        rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
        verify = subprocess.run(
            [rerun, "rrd", "verify", str(folder / "analysis.rrd")], capture_output=True, timeout=120
        )
        assert verify.returncode == 0, verify.stderr
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["frames_analysed"] == len(rows)
    return rows


# --- videos ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def videos(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bad")
    frames = drive_frames(30)
    plain = write_video(root / "plain.mp4", frames)
    fast = write_video(root / "fast.mp4", frames, faststart=True)
    data = plain.read_bytes()
    (root / "half.mp4").write_bytes(data[: len(data) // 2])
    fdata = fast.read_bytes()
    (root / "cut.mp4").write_bytes(fdata[: len(fdata) * 3 // 4])
    garbage = bytearray(data)
    mid = len(data) // 2
    garbage[mid : mid + 3000] = np.random.default_rng(1).integers(0, 256, 3000, np.uint8).tobytes()
    (root / "garbage.mp4").write_bytes(bytes(garbage))
    (root / "empty.mp4").write_bytes(b"")
    (root / "notes.mp4").write_text("not a video at all\n")
    write_video(root / "one.mp4", frames[:1])
    write_video(root / "black.mp4", [np.zeros((240, 320), np.uint8)] * 6)
    write_video(root / "odd.mp4", [f[:98, :130] for f in frames[:6]])
    return {p.stem: p for p in root.iterdir()}


@pytest.mark.parametrize(
    ("name", "fragment"),
    [
        ("empty", "is empty"),
        ("notes", "not a video FFmpeg can read"),
        ("half", "not a video FFmpeg can read"),
    ],
)
def test_unreadable_videos_fail_with_one_line(
    name: str, fragment: str, videos: dict[str, Path], tmp_path: Path
) -> None:
    result = invoke("analyze", str(videos[name]), "-o", str(tmp_path / "o"))
    assert_one_line_error(result, 1, fragment)
    assert not (tmp_path / "o").exists()


def test_missing_path(tmp_path: Path) -> None:
    assert_one_line_error(invoke("analyze", str(tmp_path / "nope.mp4")), 1, "input not found")


def test_folder_without_images(tmp_path: Path) -> None:
    (tmp_path / "readme.txt").write_text("hi")
    assert_one_line_error(invoke("analyze", str(tmp_path)), 1, "no images")


def test_cut_video_is_analysed_up_to_the_cut(videos: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "o"
    result = invoke("analyze", str(videos["cut"]), "-o", str(out))
    assert result.exit_code == 0, result.output
    assert "looks truncated" in result.output
    rows = assert_valid_outputs(out)
    assert 5 <= len(rows) < 29
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_undecodable"] + summary["frames_read"] >= len(rows) + 1


def test_cut_video_strict_stops_with_an_error(videos: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "o"
    result = invoke("analyze", str(videos["cut"]), "-o", str(out), "--strict")
    assert_one_line_error(result, 1, "truncated")
    rows = assert_valid_outputs(out)
    assert len(rows) >= 5
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped_early"] is True
    assert "truncated" in summary["stop_reason"]


def test_garbage_in_the_middle_is_survived(videos: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "o"
    result = invoke("analyze", str(videos["garbage"]), "-o", str(out))
    assert result.exit_code == 0, result.output
    rows = assert_valid_outputs(out)
    assert len(rows) >= 10


def test_one_frame_video_gives_empty_but_valid_outputs(
    videos: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "o"
    result = invoke("analyze", str(videos["one"]), "-o", str(out))
    assert result.exit_code == 0, result.output
    assert assert_valid_outputs(out) == []


def test_all_black_video_has_a_status_not_nan(videos: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "o"
    assert invoke("analyze", str(videos["black"]), "-o", str(out)).exit_code == 0
    rows = assert_valid_outputs(out)
    assert len(rows) == 5
    assert {r["status"] for r in rows} <= {"no_motion", "no_plane"}
    assert all("nan" not in ",".join(r.values()).lower() for r in rows)


def test_unusual_frame_size(videos: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "o"
    result = invoke("analyze", str(videos["odd"]), "-o", str(out))
    assert result.exit_code == 0, result.output
    assert len(assert_valid_outputs(out)) == 5


def test_odd_frame_size(tmp_path: Path) -> None:
    folder = tmp_path / "odd"
    folder.mkdir()
    for i, img in enumerate(drive_frames(5)):
        # the bottom-left corner: odd sizes, and the floor in front of the robot in view
        cv2.imwrite(str(folder / f"{i}.png"), img[-97:, :131])
    out = tmp_path / "o"
    result = invoke("analyze", str(folder), "-o", str(out))
    assert result.exit_code == 0, result.output
    rows = assert_valid_outputs(out)
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)


@pytest.mark.parametrize("size", [(1, 1), (1, 40), (7, 7), (9, 13)])
def test_tiny_frames(size: tuple[int, int], tmp_path: Path) -> None:
    folder = tmp_path / "tiny"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(4):
        cv2.imwrite(str(folder / f"{i}.png"), rng.integers(0, 255, size, np.uint8))
    out = tmp_path / "o"
    result = invoke("analyze", str(folder), "-o", str(out))
    assert result.exit_code == 0, result.output
    rows = assert_valid_outputs(out)
    assert len(rows) <= 3


def test_changing_resolution_restarts_the_pair(tmp_path: Path) -> None:
    folder = tmp_path / "frames"
    folder.mkdir()
    frames = drive_frames(8)
    for i, img in enumerate(frames):
        cv2.imwrite(str(folder / f"{i:02d}.png"), img if i < 4 else img[:200, :300])
    out = tmp_path / "o"
    result = invoke("analyze", str(folder), "-o", str(out))
    assert result.exit_code == 0, result.output
    rows = assert_valid_outputs(out)
    assert [int(r["frame"]) for r in rows] == [1, 2, 3, 5, 6, 7]


def test_unreadable_image_is_skipped_or_strict(tmp_path: Path) -> None:
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, img in enumerate(drive_frames(5)):
        cv2.imwrite(str(folder / f"{i}.png"), img)
    (folder / "2.png").write_bytes(b"\x89PNG broken")
    out = tmp_path / "o"
    result = invoke("analyze", str(folder), "-o", str(out))
    assert result.exit_code == 0
    assert "1 undecodable" in result.output
    strict = invoke("analyze", str(folder), "-o", str(tmp_path / "s"), "--strict")
    assert_one_line_error(strict, 1, "2.png")


# --- options and config --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--sigma", "-1"], "field.sigma_px"),
        (["--tolerance", "0"], "plane.tolerance_px"),
        (["--min-plane", "1.5"], "plane.min_fraction"),
        (["--scale", "0"], "frames.scale"),
        (["--roi", "0,0,5000,5000"], "does not fit"),
        (["--roi", "a,b,c,d"], "--roi"),
        (["--start", "5", "--end", "1"], "--end"),
        (["--max-frames", "0"], "--max-frames"),
        (["--fps", "0"], "--fps"),
    ],
)
def test_out_of_range_options(
    args: list[str], fragment: str, drive_video: Path, image_folder: Path, tmp_path: Path
) -> None:
    source = image_folder if "--fps" in args else drive_video
    result = invoke("analyze", str(source), "-o", str(tmp_path / "o"), *args)
    assert_one_line_error(result, 2, fragment)  # every bad option value is a usage error


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("[flow\nmethod=", "invalid TOML"),
        ("[flow]\nmethod = 'horn'\n", "flow.method"),
        ("[plane]\ntolerance_px = 'wide'\n", "must be a finite number"),
        ("[nonsense]\na = 1\n", "unknown section"),
        ("flow = 3\n", "must be a table"),
    ],
)
def test_bad_config(text: str, fragment: str, drive_video: Path, tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    config.write_text(text)
    result = invoke("analyze", str(drive_video), "-c", str(config), "-o", str(tmp_path / "o"))
    assert_one_line_error(result, 2, fragment)


def test_missing_config(drive_video: Path, tmp_path: Path) -> None:
    result = invoke("analyze", str(drive_video), "-c", str(tmp_path / "none.toml"))
    assert_one_line_error(result, 2, "config file not found")


def test_unknown_flow_back_end_and_command(drive_video: Path) -> None:
    assert invoke("analyze", str(drive_video), "--flow", "horn").exit_code == 2
    assert invoke("analyse-everything").exit_code == 2


# --- outputs -------------------------------------------------------------------------------


def test_output_under_a_file_is_refused(drive_video: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    result = invoke("analyze", str(drive_video), "-o", str(blocker / "out"))
    assert_one_line_error(result, 1, "cannot write")
    result = invoke("analyze", str(drive_video), "-o", str(blocker))
    assert_one_line_error(result, 1, "not a folder")


def test_unwritable_output_folder(drive_video: Path) -> None:
    result = invoke("analyze", str(drive_video), "-o", "/proc/vpcli-cannot-write-here")
    assert_one_line_error(result, 1, "cannot write")


def test_export_to_a_full_disk(drive_video: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    assert invoke("analyze", str(drive_video), "-o", str(out), "--no-rrd").exit_code == 0
    result = invoke("export", str(out), "-o", "/dev/full")
    assert_one_line_error(result, 1, "No space left on device")


def test_analyze_on_a_full_disk(drive_video: Path, tmp_path: Path) -> None:
    # RLIMIT_FSIZE makes writes past 20 kB fail with EFBIG, as a full disk fails them.
    out = tmp_path / "o"

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    proc = subprocess.run(
        [sys.executable, "-m", "vpcli", "analyze", str(drive_video), "-o", str(out), "-q"],
        capture_output=True,
        text=True,
        preexec_fn=limit,
        timeout=120,
    )
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(error_lines(proc.stderr)) == 1
    assert "cannot write" in proc.stderr


def test_export_of_something_else(tmp_path: Path, drive_video: Path) -> None:
    assert_one_line_error(invoke("export", str(drive_video)), 1, "not a readable vpcli")
    assert_one_line_error(invoke("export", str(tmp_path)), 1, "no analysis.mcap")


# --- interruptions ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def long_video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    frames = drive_frames(40, width=320, height=240)
    return write_video(tmp_path_factory.mktemp("long") / "long.mp4", frames * 10)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_finalises_every_output(
    sig: signal.Signals, code: int, long_video: Path, tmp_path: Path
) -> None:
    out = tmp_path / "o"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "vpcli", "analyze", str(long_video), "-o", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    part = out / "analysis.csv.part"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if part.exists() and part.read_text().count("\n") > 5:
            break
        time.sleep(0.05)
    else:
        proc.kill()
        pytest.fail("analysis never started writing rows")
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr
    assert len(error_lines(stderr)) == 1
    rows = assert_valid_outputs(out)
    assert 5 <= len(rows) < 399
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped_early"] is True
    assert ("SIGINT" if sig == signal.SIGINT else "SIGTERM") in summary["stop_reason"]
    assert "stopped early" in stdout


# --- MCAP logs through the CLI ----------------------------------------------------------------


def _drive_log(path: Path, n: int = 30, *, chunk_size: int = 16 * 1024) -> Path:
    from mcap.writer import CompressionType

    from tests import mcap_fixtures as fx

    frames = [cv2.cvtColor(f, cv2.COLOR_GRAY2RGB) for f in drive_frames(n, width=160, height=120)]
    return fx.write_ros2(
        path,
        [fx.raw_payload(f, "rgb8") for f in frames],
        chunk_size=chunk_size,
        compression=CompressionType.NONE,
    )


def test_truncated_mcap_is_analysed_to_the_last_chunk(tmp_path: Path) -> None:
    from tests import mcap_fixtures as fx

    cut = fx.truncate(_drive_log(tmp_path / "drive.mcap"), 0.6)
    out = tmp_path / "o"
    result = invoke("analyze", str(cut), "-o", str(out))
    assert result.exit_code == 0, result.output
    assert "truncated" in result.output
    rows = assert_valid_outputs(out)
    assert 5 <= len(rows) < 29


def test_mcap_with_a_corrupted_chunk_crc(tmp_path: Path) -> None:
    log = _drive_log(tmp_path / "crc.mcap", chunk_size=8 * 1024)
    data = bytearray(log.read_bytes())
    data[len(data) * 2 // 3] ^= 0xFF
    log.write_bytes(bytes(data))
    out = tmp_path / "o"
    result = invoke("analyze", str(log), "-o", str(out))
    assert result.exit_code == 0, result.output
    assert "CRC" in result.output
    assert len(assert_valid_outputs(out)) >= 5
    strict = invoke("analyze", str(log), "-o", str(tmp_path / "s"), "--strict")
    assert strict.exit_code == 1
    assert len(error_lines(strict.output)) == 1 and "Traceback" not in strict.output
    assert_valid_outputs(tmp_path / "s")


def test_mcap_image_shorter_than_declared(tmp_path: Path) -> None:
    from tests import mcap_fixtures as fx

    frames = [cv2.cvtColor(f, cv2.COLOR_GRAY2RGB) for f in drive_frames(6, width=160, height=120)]
    payloads = [fx.raw_payload(f, "rgb8") for f in frames]
    payloads[3] = fx.Payload(data=b"\x00" * 100, width=160, height=120, step=480, encoding="rgb8")
    out = tmp_path / "o"
    result = invoke(
        "analyze", str(fx.write_ros2(tmp_path / "short.mcap", payloads)), "-o", str(out)
    )
    assert result.exit_code == 0, result.output
    assert "1 undecodable" in result.output
    rows = assert_valid_outputs(out)
    # the pair spans the skipped frame: 2 -> 4
    assert [int(r["frame"]) for r in rows] == [1, 2, 4, 5]


def test_mcap_without_images_lists_its_topics(tmp_path: Path) -> None:
    from tests import mcap_fixtures as fx

    log = fx.write_no_images(tmp_path / "chatter.mcap")
    result = invoke("analyze", str(log), "-o", str(tmp_path / "o"))
    assert_one_line_error(result, 1, "no image topic")
    assert not (tmp_path / "o").exists()


# --- no traceback without --debug (issue 13) --------------------------------------------------


@pytest.mark.parametrize("option", ["--start", "--end", "--fps"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e300", "1e-300", "1e-10"])
def test_time_options_must_be_finite_and_bounded(
    option: str, value: str, image_folder: Path, tmp_path: Path
) -> None:
    if option != "--fps" and value in ("1e-300", "1e-10"):
        return  # tiny start and end times are fine
    out = tmp_path / "o"
    result = invoke("analyze", str(image_folder), "-o", str(out), f"{option}={value}")
    assert_one_line_error(result, 2, option)
    assert not out.exists()  # refused before anything was written


def _log_with_times(path: Path, *, log_times: list[int], stamps: list[int]) -> Path:
    from tests import mcap_fixtures as fx

    frames = [cv2.cvtColor(f, cv2.COLOR_GRAY2RGB) for f in drive_frames(6, width=96, height=64)]
    payloads = [fx.raw_payload(f, "rgb8") for f in frames]
    return fx.write_ros2(path, payloads, log_times_ns=log_times, stamps_ns=stamps)


def test_log_times_near_2_64_are_skipped_with_their_reason(tmp_path: Path) -> None:
    near = 2**64 - 10**9
    times = [10**18 + i * 10**8 for i in range(4)] + [near, near + 10**8]
    stamps = [10**18 + i * 10**8 for i in range(6)]  # ROS 2 stamps have int32 seconds
    log = _log_with_times(tmp_path / "far.mcap", log_times=times, stamps=stamps)
    result = invoke("analyze", str(log), "-o", str(tmp_path / "o"))
    assert result.exit_code == 0, result.output
    assert "2 undecodable" in result.output and "outside 0 .. 2^63-1 ns" in result.output
    assert len(assert_valid_outputs(tmp_path / "o")) == 3


def test_negative_header_stamps_with_time_header(tmp_path: Path) -> None:
    times = [10**18 + i * 10**8 for i in range(6)]
    stamps = [-(10**9) - 10**8 * (6 - i) for i in range(3)] + [10**9 * i for i in range(1, 4)]
    log = _log_with_times(tmp_path / "neg.mcap", log_times=times, stamps=stamps)
    result = invoke("analyze", str(log), "-o", str(tmp_path / "o"), "--time", "header")
    assert result.exit_code == 0, result.output
    assert "3 undecodable" in result.output and "header stamp -" in result.output
    assert len(assert_valid_outputs(tmp_path / "o")) == 2


@pytest.fixture(scope="module")
def analysed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished run folder of a small video."""
    root = tmp_path_factory.mktemp("analysed")
    video = write_video(root / "v.mp4", drive_frames(6, width=96, height=64))
    result = invoke("analyze", str(video), "-o", str(root / "run"), "-q", "--no-rrd")
    assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
    return root / "run"


@pytest.mark.parametrize(
    ("redirect", "reason"),
    [("> /dev/full", "No space left on device"), (">&-", "it is closed")],
)
@pytest.mark.parametrize("command", ["export", "info"])
def test_standard_output_failures_are_output_errors(
    command: str, redirect: str, reason: str, analysed: Path
) -> None:
    target = analysed if command == "export" else analysed / "analysis.mcap"
    shell = f"{sys.executable} -m vpcli {command} {target} {redirect}"
    result = subprocess.run(["sh", "-c", shell], capture_output=True, text=True, timeout=120)
    assert result.returncode == 1, result.stderr
    assert result.stderr == f"vpcli: error: cannot write to standard output: {reason}\n"


def test_a_closed_pipe_stays_quiet(analysed: Path) -> None:
    shell = f"{sys.executable} -m vpcli export {analysed} | head -c 10 > /dev/null"
    result = subprocess.run(["sh", "-c", shell], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stderr == ""


def test_a_bug_is_one_line_without_debug(analysed: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import vpcli.readers as readers  # export imports its reader when it runs

    def boom(_path: Path) -> list[dict[str, object]]:
        raise RuntimeError("boom")

    monkeypatch.setattr(readers, "read_control_rows", boom)
    result = invoke("export", str(analysed))
    assert_one_line_error(result, 1, "internal error: RuntimeError: boom (a bug in vpcli")
    monkeypatch.setenv("VPCLI_DEBUG", "1")
    result = invoke("export", str(analysed))
    assert isinstance(result.exception, RuntimeError)  # type: ignore[attr-defined]
