"""Inputs that gave wrong results without a word (issue 13): each now gives correct results,
a warning, or a one-line error."""

from __future__ import annotations

import csv
import io
import json
import shutil
import struct
import subprocess
import sys
import zlib
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from tests import mcap_fixtures as fx
from tests.conftest import drive_frames, write_video
from vpcli.cli import app
from vpcli.sinks.control_series import COLUMNS
from vpcli.sources import SourceOptions, open_source
from vpcli.sources.image_messages import Scale16, compressed_format, raw_to_gray

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]
MAPS = ROOT / "sample_data" / "maps"


def invoke(*args: str) -> object:
    return runner.invoke(app, list(args))


def error_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("vpcli: error:")]


def one_line_error(code: int, fragment: str, *args: str) -> str:
    result = invoke(*args)
    out = result.output  # type: ignore[attr-defined]
    assert result.exit_code == code, out  # type: ignore[attr-defined]
    assert "Traceback" not in out
    lines = error_lines(out)
    assert len(lines) == 1, out
    assert fragment in lines[0], lines[0]
    return lines[0]


def analyze_ok(*args: str) -> dict[str, object]:
    """Run analyze into the folder given with -o; return its summary."""
    result = invoke("analyze", *args, "--no-rrd", "-q")
    assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
    out = Path(args[args.index("-o") + 1])
    return json.loads((out / "summary.json").read_text())  # type: ignore[no-any-return]


def csv_rows(folder: Path) -> list[dict[str, str]]:
    with (folder / "analysis.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def frames_of(path: Path | list[Path], **options: object) -> list[np.ndarray]:
    source = open_source(path if isinstance(path, list) else [path], SourceOptions(**options))  # type: ignore[arg-type]
    with source:
        return [f.image for f in source]


# --- rotation side data ----------------------------------------------------------------------


def set_display_rotation(path: Path, matrix: tuple[int, ...]) -> Path:
    """Write the tkhd display matrix of an mp4's (first) track, as a phone does."""
    data = bytearray(path.read_bytes())
    at = data.index(b"tkhd")
    offset = at + 4 + (40 if data[at + 4] == 0 else 52)
    data[offset : offset + 36] = struct.pack(">9i", *matrix)
    path.write_bytes(bytes(data))
    return path


CLOCKWISE_90 = (0, 65536, 0, -65536, 0, 0, 0, 0, 1 << 30)
"""The matrix of a phone held upright: stored landscape, shown turned 90 degrees clockwise."""


def write_lossless(path: Path, streams: list[list[np.ndarray]]) -> Path:
    """Write gray frames as lossless H.264 (qp 0), one video stream per list."""
    with av.open(str(path), "w") as container:
        outs = []
        for frames in streams:
            s = container.add_stream("libx264", rate=10)
            s.height, s.width = frames[0].shape
            s.pix_fmt, s.options = "yuv420p", {"qp": "0"}
            outs.append(s)
        for i in range(len(streams[0])):
            for s, frames in zip(outs, streams, strict=True):
                for packet in s.encode(av.VideoFrame.from_ndarray(frames[i], "gray")):
                    container.mux(packet)
        for s in outs:
            for packet in s.encode():
                container.mux(packet)
    return path


@pytest.fixture(scope="module")
def upright_and_rotated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("rotation")
    frames = drive_frames(12)
    upright = write_lossless(root / "upright.mp4", [frames])
    stored = [np.ascontiguousarray(np.rot90(f, 1)) for f in frames]  # turned counterclockwise
    rotated = write_lossless(root / "phone.mp4", [stored])
    set_display_rotation(rotated, CLOCKWISE_90)
    return upright, rotated


def test_display_rotation_is_applied(
    upright_and_rotated: tuple[Path, Path], tmp_path: Path
) -> None:
    upright, rotated = upright_and_rotated
    expected = frames_of(upright)
    got = frames_of(rotated)
    assert got[0].shape == expected[0].shape == (240, 320)
    for a, b in zip(got, expected, strict=True):
        np.testing.assert_array_equal(a, b)
    a = analyze_ok(str(upright), "-o", str(tmp_path / "a"))
    b = analyze_ok(str(rotated), "-o", str(tmp_path / "b"))
    assert csv_rows(tmp_path / "a") == csv_rows(tmp_path / "b")
    assert a["mean_rotation_rad"] == b["mean_rotation_rad"]
    analyze_ok(str(rotated), "-o", str(tmp_path / "c"), "--ignore-rotation")
    assert csv_rows(tmp_path / "c") != csv_rows(tmp_path / "a")


def test_ignore_rotation_analyses_frames_as_stored(
    upright_and_rotated: tuple[Path, Path], tmp_path: Path
) -> None:
    _, rotated = upright_and_rotated
    assert frames_of(rotated, rotation=False)[0].shape == (320, 240)
    summary = analyze_ok(str(rotated), "-o", str(tmp_path / "c"), "--ignore-rotation")
    assert any("--ignore-rotation" in w for w in summary["warnings"])  # type: ignore[attr-defined]


def test_info_shows_the_rotation(upright_and_rotated: tuple[Path, Path]) -> None:
    result = invoke("info", str(upright_and_rotated[1]), "--json")
    assert json.loads(result.output)["rotation_deg"] == -90  # type: ignore[attr-defined]
    text = invoke("info", str(upright_and_rotated[1])).output  # type: ignore[attr-defined]
    assert "rotation    90 degrees clockwise for display" in text


# --- several video streams --------------------------------------------------------------------


@pytest.fixture(scope="module")
def two_streams(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A file whose stream 0 is black and stream 1 the drive; and the drive alone."""
    root = tmp_path_factory.mktemp("streams")
    frames = drive_frames(10)
    black = [np.zeros_like(f) for f in frames]
    return write_lossless(root / "two.mkv", [black, frames]), write_lossless(
        root / "one.mkv", [frames]
    )


def test_several_video_streams_need_a_choice(
    two_streams: tuple[Path, Path], tmp_path: Path
) -> None:
    both, drive_only = two_streams
    line = one_line_error(
        2,
        "2 video streams; choose one with --stream",
        "analyze",
        str(both),
        "-o",
        str(tmp_path / "x"),
    )
    assert "0: h264 320x240" in line and "1: h264 320x240" in line
    one_line_error(
        2, "--stream 2 is not in", "analyze", str(both), "--stream", "2", "-o", str(tmp_path / "x")
    )
    analyze_ok(str(both), "--stream", "1", "-o", str(tmp_path / "one"))
    analyze_ok(str(both), "--stream", "0", "-o", str(tmp_path / "zero"))
    analyze_ok(str(drive_only), "-o", str(tmp_path / "ref"))
    assert csv_rows(tmp_path / "one") == csv_rows(tmp_path / "ref")
    assert csv_rows(tmp_path / "zero") != csv_rows(tmp_path / "ref")
    assert frames_of(both, stream=0)[3].max() == 0
    np.testing.assert_array_equal(frames_of(both, stream=1)[3], frames_of(drive_only)[3])


def test_info_lists_every_video_stream(two_streams: tuple[Path, Path]) -> None:
    data = json.loads(invoke("info", str(two_streams[0]), "--json").output)  # type: ignore[attr-defined]
    assert [s["stream"] for s in data["video_streams"]] == [0, 1]
    assert "2 video streams" in invoke("info", str(two_streams[0])).output  # type: ignore[attr-defined]


def test_stream_option_is_for_videos_only(image_folder: Path, tmp_path: Path) -> None:
    one_line_error(
        2,
        "--stream applies to video files only",
        "analyze",
        str(image_folder),
        "--stream",
        "1",
        "-o",
        str(tmp_path / "x"),
    )


# --- deep images: 10, 12 and 16 bits -----------------------------------------------------------


def with_sbit(png: bytes, bits: int) -> bytes:
    """Insert an sBIT chunk (significant bits) after a gray PNG's IHDR."""
    body = b"sBIT" + bytes([bits])
    chunk = struct.pack(">I", 1) + body + struct.pack(">I", zlib.crc32(body))
    end_of_ihdr = 8 + 8 + 13 + 4
    return png[:end_of_ihdr] + chunk + png[end_of_ihdr:]


@pytest.mark.parametrize(
    ("bits", "suffix", "declare"),
    [(10, ".png", False), (12, ".png", True), (10, ".pgm", True), (12, ".pgm", False)],
)
def test_deep_images_keep_their_gray_levels(
    bits: int, suffix: str, declare: bool, tmp_path: Path
) -> None:
    folder = tmp_path / "deep"
    folder.mkdir()
    frames = drive_frames(3)
    for i, img in enumerate(frames):
        deep = img.astype(np.uint16) << (bits - 8)
        deep |= np.uint16((1 << (bits - 8)) - 1) & np.uint16(i)  # low bits vary too
        ok, buf = cv2.imencode(suffix, deep)
        assert ok
        data = buf.tobytes()
        if declare and suffix == ".png":
            data = with_sbit(data, bits)
        if not declare and suffix == ".pgm":  # maxval 65535, as OpenCV writes: no depth declared
            assert b"65535" in data[:20]
        (folder / f"{i:03d}{suffix}").write_bytes(data)
    if declare and suffix == ".pgm":  # rewrite the maxval to the declared depth
        for p in folder.iterdir():
            raw = p.read_bytes().replace(b"65535", str((1 << bits) - 1).encode(), 1)
            p.write_bytes(raw)
    got = frames_of(folder)
    for img, want in zip(got, frames, strict=True):
        assert len(np.unique(img)) > 200
        np.testing.assert_array_equal(img, want)


def test_a_hot_pixel_does_not_crush_a_10_bit_image(tmp_path: Path) -> None:
    img = drive_frames(1)[0]
    deep = img.astype(np.uint16) << 2
    deep[0, 0] = 65535
    cv2.imwrite(str(tmp_path / "0.png"), deep)
    (got,) = frames_of(tmp_path / "0.png")
    assert len(np.unique(got)) > 200
    np.testing.assert_array_equal(got[1:], img[1:])


def test_float_images_are_refused_with_their_reason(tmp_path: Path) -> None:
    folder = tmp_path / "float"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(
            str(folder / f"{i}.tiff"), np.random.default_rng(i).random((48, 64)).astype(np.float32)
        )
    out = tmp_path / "o"
    proc = subprocess.run(
        [sys.executable, "-m", "vpcli", "analyze", str(folder), "-o", str(out), "--no-rrd", "-q"],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.splitlines() == [
        "vpcli: error: no frame could be decoded: float32 samples are not supported "
        "(8- or 16-bit integer images) (3 skipped)"
    ]
    assert json.loads((out / "summary.json").read_text())["error"].startswith("no frame")


# --- mono16 scaling ----------------------------------------------------------------------------


def mono16(img: np.ndarray) -> bytes:
    return img.astype("<u2").tobytes()


def test_a_black_first_frame_does_not_saturate_the_rest() -> None:
    scale = Scale16()
    img = drive_frames(1)[0]
    ten = img.astype(np.uint16) << 2
    h, w = img.shape
    kw = {"width": w, "height": h, "step": 0, "encoding": "mono16", "scale16": scale}
    raw_to_gray(mono16(np.zeros_like(ten)), **kw)  # type: ignore[arg-type]
    got = raw_to_gray(mono16(ten), **kw)  # type: ignore[arg-type]
    np.testing.assert_array_equal(got, img)
    assert scale.changes == 1


def test_a_hot_pixel_in_frame_0_does_not_reduce_a_10_bit_log() -> None:
    scale = Scale16()
    img = drive_frames(1)[0]
    ten = img.astype(np.uint16) << 2
    hot = ten.copy()
    hot[5, 5] = 65535
    h, w = img.shape
    kw = {"width": w, "height": h, "step": 0, "encoding": "mono16", "scale16": scale}
    raw_to_gray(mono16(hot), **kw)  # type: ignore[arg-type]
    got = raw_to_gray(mono16(ten), **kw)  # type: ignore[arg-type]
    assert scale.shift == 2
    np.testing.assert_array_equal(got, img)


def test_mono16_log_with_a_black_first_frame_is_analysed(tmp_path: Path) -> None:
    frames = drive_frames(8, width=160, height=120)
    payloads = [
        fx.Payload(
            data=mono16((f.astype(np.uint16) << 2) * (i > 0)),
            width=160,
            height=120,
            step=320,
            encoding="mono16",
        )
        for i, f in enumerate(frames)
    ]
    log = fx.write_ros2(tmp_path / "m.mcap", payloads)
    got = frames_of(log)
    for img, want in zip(got[1:], frames[1:], strict=True):
        np.testing.assert_array_equal(img, want)  # not saturated by the black frame 0
    summary = analyze_ok(str(log), "-o", str(tmp_path / "o"))
    assert any("scaling of /camera/image grew 1 times" in w for w in summary["warnings"])  # type: ignore[attr-defined]
    rows = csv_rows(tmp_path / "o")
    assert sum(r["status"] == "ok" for r in rows) >= 5


# --- Foxglove MIME formats ----------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["image/jpeg", "image/png", "image/webp", "IMAGE/JPEG"])
def test_mime_style_formats(fmt: str, tmp_path: Path) -> None:
    assert compressed_format(fmt) == fmt.lower().removeprefix("image/")
    images = [fx.scene(i) for i in range(3)]
    ext = fmt.lower().removeprefix("image/")
    payloads = [fx.Payload(data=fx.compressed_payload(im, ext).data, fmt=fmt) for im in images]
    log = fx.write_foxglove_protobuf(tmp_path / "c.mcap", payloads)
    assert len(frames_of(log)) == 3


# --- message order in unindexed and truncated logs ---------------------------------------------


def unindexed_log(path: Path, log_times: list[int]) -> Path:
    """Foxglove JSON images without summary or index, in the given log-time order."""
    from mcap.writer import CompressionType, IndexType, Writer

    with path.open("wb") as f:
        w = Writer(
            f, chunk_size=4096, compression=CompressionType.NONE, index_types=IndexType.NONE,
            repeat_channels=False, repeat_schemas=False, use_statistics=False,
            use_summary_offsets=False,
        )  # fmt: skip
        w.start(profile="", library="test")
        sid = w.register_schema(
            "foxglove.RawImage", "jsonschema", json.dumps(fx.FOXGLOVE_RAW_JSON_SCHEMA).encode()
        )
        cid = w.register_channel("/cam", "json", sid)
        import base64

        for t in log_times:
            img = fx.gray_of(fx.scene(t // 1_000_000))
            doc = {
                "timestamp": {"sec": 0, "nsec": t},
                "frame_id": "c",
                "width": 64,
                "height": 48,
                "encoding": "mono8",
                "step": 64,
                "data": base64.b64encode(img.tobytes()).decode(),
            }
            w.add_message(cid, log_time=t, publish_time=t, data=json.dumps(doc).encode())
        w.finish()
    return path


def test_slightly_out_of_order_unindexed_log_keeps_every_frame(tmp_path: Path) -> None:
    order = [0, 1, 2, 3, 5, 4, 6, 7, 9, 8, 10, 11]
    log = unindexed_log(tmp_path / "u.mcap", [1_000_000 + i * 1_000_000 for i in order])
    summary = analyze_ok(str(log), "-o", str(tmp_path / "o"))
    assert summary["stamps_out_of_order"] == 0
    assert [int(r["frame"]) for r in csv_rows(tmp_path / "o")] == list(range(1, 12))
    stamps = [int(r["timestamp_ns"]) for r in csv_rows(tmp_path / "o")]
    assert stamps == sorted(stamps)
    fx.truncate(log, 0.8, tmp_path / "cut.mcap")
    cut = analyze_ok(str(tmp_path / "cut.mcap"), "-o", str(tmp_path / "c"))
    assert cut["stamps_out_of_order"] == 0 and cut["frames_read"] >= 6


def test_messages_beyond_the_window_are_still_counted(tmp_path: Path) -> None:
    order = [*range(1, 40), 0]  # message 0 arrives 39 messages late: beyond the window
    log = unindexed_log(tmp_path / "late.mcap", [1_000_000 + i * 1_000_000 for i in order])
    summary = analyze_ok(str(log), "-o", str(tmp_path / "o"))
    assert summary["stamps_out_of_order"] == 1


# --- paths with brackets, MCAP by magic, shell-expanded globs ---------------------------------


def test_paths_with_brackets_are_paths(
    drive_video: Path, image_folder: Path, tmp_path: Path
) -> None:
    clip = tmp_path / "clip[1].mp4"
    shutil.copy(drive_video, clip)
    folder = tmp_path / "run[2]"
    shutil.copytree(image_folder, folder)
    log = fx.write_ros2(
        tmp_path / "log[1].mcap", [fx.raw_payload(fx.scene(i), "mono8") for i in range(4)]
    )
    for source, name in ((clip, "a"), (folder, "b"), (log, "c")):
        assert analyze_ok(str(source), "-o", str(tmp_path / name))["frames_read"] >= 4
    assert invoke("info", str(folder)).exit_code == 0  # type: ignore[attr-defined]
    pattern = str(image_folder / "*.png")  # a glob that does not exist as a path is a glob
    assert analyze_ok(pattern, "-o", str(tmp_path / "d"))["frames_read"] == len(
        list(image_folder.glob("*.png"))
    )


def test_mcap_without_its_extension_is_recognised(tmp_path: Path) -> None:
    log = fx.write_ros2(
        tmp_path / "log.bin", [fx.raw_payload(fx.scene(i), "mono8") for i in range(4)]
    )
    assert analyze_ok(str(log), "-o", str(tmp_path / "o"))["frames_read"] == 4
    assert json.loads(invoke("info", str(log), "--json").output)["kind"] == "mcap"  # type: ignore[attr-defined]


def test_a_shell_expanded_glob_is_accepted(image_folder: Path, tmp_path: Path) -> None:
    files = sorted(str(p) for p in image_folder.glob("*.png"))
    summary = analyze_ok(*files, "-o", str(tmp_path / "o"))
    assert summary["frames_read"] == len(files)
    one_line_error(
        2,
        "quote a glob",
        "analyze",
        files[0],
        str(ROOT / "pyproject.toml"),
        "-o",
        str(tmp_path / "x"),
    )


# --- nothing decodable ------------------------------------------------------------------------


def test_jpeg_log_with_an_unknown_format_name(tmp_path: Path) -> None:
    payloads = [
        fx.Payload(data=fx.compressed_payload(fx.scene(i)).data, fmt="mjpg-custom")
        for i in range(4)
    ]
    log = fx.write_ros2(tmp_path / "j.mcap", payloads)
    one_line_error(
        1,
        "no frame could be decoded: compressed format 'mjpg-custom' is not supported",
        "analyze",
        str(log),
        "-o",
        str(tmp_path / "o"),
        "-q",
    )


def test_32fc1_log(tmp_path: Path) -> None:
    img = np.zeros((8, 8), np.float32)
    payloads = [fx.Payload(data=img.tobytes(), width=8, height=8, step=32, encoding="32FC1")] * 3
    log = fx.write_ros2(tmp_path / "f.mcap", payloads)
    one_line_error(
        1,
        "no frame could be decoded: raw encoding '32FC1' is not supported",
        "analyze",
        str(log),
        "-o",
        str(tmp_path / "o"),
        "-q",
    )


def test_video_renamed_png(drive_video: Path, tmp_path: Path) -> None:
    fake = tmp_path / "frame.png"
    shutil.copy(drive_video, fake)
    one_line_error(
        1, "no frame could be decoded:", "analyze", str(fake), "-o", str(tmp_path / "o"), "-q"
    )


def test_start_beyond_the_end(drive_video: Path, tmp_path: Path) -> None:
    one_line_error(
        1,
        "--start 100 s is beyond the end of the input (12 frames, the last at 1.100 s)",
        "analyze",
        str(drive_video),
        "--start",
        "100",
        "-o",
        str(tmp_path / "o"),
        "-q",
    )


# --- foreign /vp/control messages --------------------------------------------------------------


def foreign_control_log(path: Path, rows: list[object]) -> Path:
    from mcap.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="other-tool")
        sid = w.register_schema("vpcli.Control", "jsonschema", b"{}")
        cid = w.register_channel("/vp/control", "json", sid)
        for i, row in enumerate(rows):
            data = row if isinstance(row, bytes) else json.dumps(row).encode()
            w.add_message(cid, log_time=i, publish_time=i, data=data)
        w.finish()
    return path


GOOD = {
    "frame": 1,
    "timestamp_ns": 10,
    "force_x": 0.5,
    "force_y": -0.25,
    "theta_rad": 0.1,
    "translation_m": 0.05,
    "rotation_rad": -0.002,
    "plane_fraction": 0.7,
    "status": "ok",
}


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"status": 'ok,1\n=HYPERLINK("x")'}, "status = "),
        ({"frame": "7,8"}, "frame = '7,8' is not an integer"),
        ({"force_x": "nan"}, "force_x = 'nan' is not a number"),
        ({"camera_pitch_rad": "0.1,2"}, "camera_pitch_rad = '0.1,2' is not a number"),
        ({"timestamp_ns": 1.5}, "timestamp_ns = 1.5 is not an integer"),
        ({"frame": True}, "frame = True is not an integer"),
    ],
)
def test_foreign_control_messages_are_validated(
    change: dict[str, object], fragment: str, tmp_path: Path
) -> None:
    log = foreign_control_log(tmp_path / "f.mcap", [GOOD, {**GOOD, **change}])
    line = one_line_error(1, fragment, "export", str(log))
    assert "/vp/control message 1 is not a vpcli.Control message" in line


def test_nan_in_json_is_refused(tmp_path: Path) -> None:
    raw = json.dumps(GOOD).replace("0.5", "NaN").encode()
    log = foreign_control_log(tmp_path / "n.mcap", [raw])
    one_line_error(1, "force_x = nan is not a finite number", "export", str(log))
    log = foreign_control_log(tmp_path / "l.mcap", [[1, 2]])
    one_line_error(1, "a list, not an object", "export", str(log))


def test_valid_foreign_control_messages_export_as_whole_rows(tmp_path: Path) -> None:
    nulls = dict.fromkeys(("ground_normal_x", "ground_normal_y", "ground_normal_z"))
    second = {**GOOD, "frame": 2, "status": "no_plane", **nulls, "camera_pitch_rad": 0.25}
    log = foreign_control_log(tmp_path / "ok.mcap", [GOOD, second])
    result = invoke("export", str(log))
    assert result.exit_code == 0  # type: ignore[attr-defined]
    rows = list(csv.reader(io.StringIO(result.output)))  # type: ignore[attr-defined]
    n = len(COLUMNS)
    assert [len(r) for r in rows] == [n, n, n]
    assert rows[2][COLUMNS.index("status")] == "no_plane" and rows[1][3] == "-0.25"
    assert rows[2][-4:] == ["", "", "", "0.25"]


def test_csv_fields_are_quoted_and_neutralised() -> None:
    from vpcli.sinks.csv_table import format_row

    line = format_row({**GOOD, "status": '=cmd|",x'})
    (row,) = list(csv.reader(io.StringIO(line)))
    assert len(row) == len(COLUMNS)
    assert row[COLUMNS.index("status")] == "'=cmd|\",x"
    assert row[3] == "-0.25"  # numbers are not text: their sign stays
    assert format_row(GOOD) == "1,10,0.5,-0.25,0.1,0.05,-0.002,0.7,ok,,,,\n"
    assert format_row({**GOOD, "camera_pitch_rad": 0.25}).endswith(",ok,,,,0.25\n")


# --- smaller ones ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("option", "value"), [("--topic", "/cam"), ("--time", "header"), ("--time", "log")]
)
def test_log_options_for_a_video_are_refused(
    option: str, value: str, drive_video: Path, tmp_path: Path
) -> None:
    one_line_error(
        2,
        f"{option} applies to MCAP logs only",
        "analyze",
        str(drive_video),
        option,
        value,
        "-o",
        str(tmp_path / "o"),
    )


def test_fps_for_a_video_is_refused(drive_video: Path, tmp_path: Path) -> None:
    one_line_error(
        2,
        "--fps applies to image folders only",
        "analyze",
        str(drive_video),
        "--fps",
        "5",
        "-o",
        str(tmp_path / "o"),
    )


def test_alternating_image_sizes_warn(tmp_path: Path) -> None:
    folder = tmp_path / "alt"
    folder.mkdir()
    for i, img in enumerate(drive_frames(6)):
        if i % 2:
            img = cv2.resize(img, (160, 120))
        cv2.imwrite(str(folder / f"{i:02d}.png"), img)
    summary = analyze_ok(str(folder), "-o", str(tmp_path / "o"))
    assert summary["frames_analysed"] == 0
    assert any("frame size changed 5 times in 6 frames" in w for w in summary["warnings"])  # type: ignore[attr-defined]


def test_multi_page_tiff_warns(tmp_path: Path) -> None:
    folder = tmp_path / "tiff"
    folder.mkdir()
    frames = drive_frames(4)
    for i in range(3):
        ok = cv2.imwritemulti(str(folder / f"{i}.tiff"), [frames[i], frames[i + 1]])
        assert ok
    summary = analyze_ok(str(folder), "-o", str(tmp_path / "o"))
    assert summary["frames_read"] == 3
    assert any("3 multi-page TIFF files" in w for w in summary["warnings"])  # type: ignore[attr-defined]
    cv2.imwrite(str(folder / "single.tiff"), frames[0])
    from vpcli.sources.images import _tiff_pages

    assert _tiff_pages(np.fromfile(folder / "single.tiff", np.uint8)) == 1


def test_negative_mkv_timestamps_keep_every_frame(tmp_path: Path) -> None:
    path = tmp_path / "neg.mkv"
    frames = drive_frames(20)
    with av.open(str(path), "w", container_options={"avoid_negative_ts": "disabled"}) as c:
        s = c.add_stream("libx264", rate=10)
        s.width, s.height, s.pix_fmt = 320, 240, "yuv420p"
        s.codec_context.time_base = Fraction(1, 10)
        for i, img in enumerate(frames):
            f = av.VideoFrame.from_ndarray(cv2.cvtColor(img, cv2.COLOR_GRAY2RGB), "rgb24")
            f.pts, f.time_base = i - 5, Fraction(1, 10)
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    summary = analyze_ok(str(path), "-o", str(tmp_path / "o"))
    rows = csv_rows(tmp_path / "o")
    assert summary["frames_read"] == 20 and len(rows) == 19
    stamps = [int(r["timestamp_ns"]) for r in rows]
    assert np.allclose(np.diff(stamps), 100_000_000, atol=1_000_000)
    assert any("had no timestamp" in w for w in summary["warnings"])  # type: ignore[attr-defined]


def test_one_topic_with_two_types_in_a_split_log(tmp_path: Path) -> None:
    a = fx.write_ros2(tmp_path / "a.mcap", [fx.raw_payload(fx.scene(i), "mono8") for i in range(4)])
    from mcap_ros2.writer import Writer as Ros2Writer

    b = tmp_path / "b.mcap"
    with b.open("wb") as f:
        w = Ros2Writer(f)
        schema = w.register_msgdef("std_msgs/msg/String", "string data")
        for i in range(5):
            t = 1_800_000_000_000_000_000 + i
            w.write_message("/camera/image", schema, {"data": "x"}, log_time=t, publish_time=t)
        w.finish()
    summary = analyze_ok(str(a), str(b), "-o", str(tmp_path / "o"))
    assert summary["frames_read"] == 4 and summary["frames_undecodable"] == 0
    warnings = " ".join(summary["warnings"])  # type: ignore[arg-type]
    assert "carries 2 message types" in warnings and "5 messages on /camera/image" in warnings


def test_robot_radius_larger_than_the_map(tmp_path: Path) -> None:
    one_line_error(
        2,
        "sim.robot_radius_m = 100.0 m (--robot-radius) does not fit in the map",
        "simulate",
        str(MAPS / "room.png"),
        "--robot-radius",
        "100",
        "-o",
        str(tmp_path / "o"),
    )


def test_transparent_map_background_is_floor(tmp_path: Path) -> None:
    from vpcli.sim.maps import load_map

    gray = cv2.imread(str(MAPS / "room.png"), cv2.IMREAD_GRAYSCALE)
    alpha = np.where(gray > 128, 0, 255).astype(np.uint8)  # floor transparent, walls opaque black
    rgba = np.dstack([np.zeros_like(gray)] * 3 + [alpha])
    cv2.imwrite(str(tmp_path / "t.png"), rgba)
    shutil.copy(MAPS / "room.toml", tmp_path / "t.toml")
    want = load_map(MAPS / "room.png").occupied
    got = load_map(tmp_path / "t.png").occupied
    assert got.mean() < 0.5
    assert (got == want).mean() > 0.99


def test_map_sidecar_with_a_byte_order_mark(tmp_path: Path) -> None:
    from vpcli.sim.maps import load_map

    shutil.copy(MAPS / "room.png", tmp_path / "r.png")
    text = (MAPS / "room.toml").read_text(encoding="utf-8")
    (tmp_path / "r.toml").write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert (
        load_map(tmp_path / "r.png").metres_per_pixel
        == load_map(MAPS / "room.png").metres_per_pixel
    )


def test_truth_of_another_aspect_ratio_warns(tmp_path: Path) -> None:
    sim = tmp_path / "run"
    assert (
        invoke(
            "simulate", str(MAPS / "room.png"), "--steps", "6", "--out", str(sim), "--no-rrd", "-q"
        ).exit_code
        == 0
    )  # type: ignore[attr-defined]
    assert (
        invoke(
            "analyze", str(sim / "camera.mp4"), "--layers", "--no-rrd", "-q", "-o", str(sim / "an")
        ).exit_code
        == 0
    )  # type: ignore[attr-defined]
    masks = sim / "masks"
    for p in masks.glob("*.png"):
        cv2.imwrite(
            str(p),
            cv2.resize(
                cv2.imread(str(p), cv2.IMREAD_GRAYSCALE),
                (320, 320),
                interpolation=cv2.INTER_NEAREST,
            ),
        )
    result = invoke("evaluate", str(sim / "an"), "--truth", str(masks), "--json")
    report = json.loads(result.output)  # type: ignore[attr-defined]
    assert len(report["warnings"]) == 1 and "another aspect ratio" in report["warnings"][0]
    assert "320x320" in report["warnings"][0]


@pytest.mark.parametrize("declare", [False, True])
def test_a_16_bit_png_in_a_compressed_image_keeps_its_gray_levels(
    declare: bool, tmp_path: Path
) -> None:
    frames = [fx.gray_of(fx.scene(i)) for i in range(3)]
    payloads = []
    for img in frames:
        ok, buf = cv2.imencode(".png", img.astype(np.uint16) << 4)  # 12-bit data
        assert ok
        data = with_sbit(buf.tobytes(), 12) if declare else buf.tobytes()
        payloads.append(fx.Payload(data=data, fmt="png"))
    log = fx.write_ros2(tmp_path / "p16.mcap", payloads)
    for got, want in zip(frames_of(log), frames, strict=True):
        np.testing.assert_array_equal(got, want)


def test_opencv_messages_do_not_reach_stderr(tmp_path: Path) -> None:
    folder = tmp_path / "mixed"
    folder.mkdir()
    for i, img in enumerate(drive_frames(3)):
        cv2.imwrite(str(folder / f"{i}.png"), img)
    ok, tif = cv2.imencode(".tiff", drive_frames(1)[0])
    assert ok
    (folder / "3.tiff").write_bytes(tif.tobytes()[:300])  # libtiff complains through OpenCV
    cmd = [sys.executable, "-m", "vpcli", "analyze", str(folder), "-o", str(tmp_path / "o")]
    proc = subprocess.run(
        [*cmd, "--no-rrd", "-q"], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["frames_undecodable"] == 1
    assert any("3.tiff" in w for w in summary["warnings"])


def test_reorder_window_is_bounded_by_count_and_bytes() -> None:
    from mcap.records import Channel, Message

    from vpcli.sources.mcap_log import _Item, reorder

    channel = Channel(id=1, topic="/c", message_encoding="json", metadata={}, schema_id=0)

    def item(t: int, size: int = 10) -> _Item:
        message = Message(channel_id=1, sequence=0, log_time=t, publish_time=t, data=b"x" * size)
        return _Item(t, 0, t, channel, None, message)

    times = [2, 1, 4, 3, 0]
    assert [i.log_time for i in reorder(iter(map(item, times)), 8, 1000)] == [0, 1, 2, 3, 4]
    # two waiting: 0 comes too late and stays out of order (the source then skips it)
    assert [i.log_time for i in reorder(iter(map(item, times)), 2, 1000)] == [1, 2, 0, 3, 4]
    # by bytes: at most 25 bytes held, so again only two 10-byte messages wait
    assert [i.log_time for i in reorder(iter(map(item, times)), 8, 25)] == [1, 2, 0, 3, 4]


def test_frame_clock_places_frames_without_stamps() -> None:
    from vpcli.sources.video import _FrameClock

    clock = _FrameClock(interval_ns=100)
    held = [(0, np.zeros(1, np.uint8)), (1, np.zeros(1, np.uint8))]
    placed = clock.place(held, 50)  # two frames before a first stamp of 50 ns: -150, -50
    assert [t for _, _, t in placed] == [0, 100]  # shifted by +150 so the first is at 0
    assert clock.offset_ns == 150
    assert clock.time(50) == 200
    assert clock.time(None) == 300  # a frame without a stamp: one interval later
    assert clock.time(450) == 600
    assert clock.invented == 3
    assert [t for _, _, t in _FrameClock(100).place(held, None)] == [0, 100]


def test_a_rotation_that_is_not_a_quarter_turn_is_not_applied(tmp_path: Path) -> None:
    clip = write_video(tmp_path / "tilt.mp4", drive_frames(4))
    c = 46341  # cos 45 degrees in 16.16 fixed point
    set_display_rotation(clip, (c, c, 0, -c, c, 0, 0, 0, 1 << 30))
    summary = analyze_ok(str(clip), "-o", str(tmp_path / "o"))
    assert frames_of(clip)[0].shape == (240, 320)
    assert any("not a multiple of 90" in w for w in summary["warnings"])  # type: ignore[attr-defined]


def test_config_with_a_byte_order_mark(drive_video: Path, tmp_path: Path) -> None:
    config = tmp_path / "p.toml"
    config.write_bytes(b"\xef\xbb\xbf[flow]\nmethod = 'farneback'\n")
    analyze_ok(str(drive_video), "-c", str(config), "-o", str(tmp_path / "o"))
