"""``--timestamps FILE``: capture times of image folders from KITTI, TUM and OpenBot tables."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from tests.conftest import REALDATA, drive_frames
from vpcli.cli import app
from vpcli.errors import InputError
from vpcli.sources.timestamps import read_time_table

runner = CliRunner()
OPENBOT = REALDATA / "openbot_track"

KITTI_TIMES = [
    "0.000000e+00",
    "1.037359e-01",
    "2.073381e-01",
    "3.110241e-01",
    "4.146561e-01",
    "5.183011e-01",
    "6.219421e-01",
    "7.255831e-01",
]
TUM_TIMES = [
    "1305031102.175304",
    "1305031102.211214",
    "1305031102.243211",
    "1305031102.275326",
    "1305031102.311267",
    "1305031102.343233",
    "1305031102.375329",
    "1305031102.411258",
]
OPENBOT_TIMES = [1671042468805405321 + 66_000_000 * i + 17 * i for i in range(8)]


def ns_of_seconds(text: str) -> int:
    """Exact nanoseconds of a decimal seconds string (the test's own conversion)."""
    whole, _, frac = f"{float(text):.9f}".partition(".") if "e" in text else text.partition(".")
    return int(whole) * 1_000_000_000 + int((frac + "000000000")[:9])


def write_frames(folder: Path, names: list[str]) -> Path:
    """Write the synthetic drive as images with these names."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, image in zip(names, drive_frames(len(names)), strict=True):
        cv2.imwrite(str(folder / name), image)
    return folder


def analyze(*args: str) -> tuple[int, str, str]:
    """Run vpcli analyze; return exit code, stdout and stderr."""
    result = runner.invoke(app, ["analyze", *args, "-q", "--no-rrd"])
    return result.exit_code, result.stdout, result.stderr


def csv_times(run: Path) -> list[int]:
    """Return the timestamp_ns column of a run's CSV."""
    with (run / "analysis.csv").open(newline="") as f:
        return [int(r["timestamp_ns"]) for r in csv.DictReader(f)]


def mcap_times(run: Path) -> list[int]:
    """Return the log times of the /vp/control messages of a run's MCAP."""
    with (run / "analysis.mcap").open("rb") as f:
        return [m.log_time for _s, _c, m in make_reader(f).iter_messages(topics=["/vp/control"])]


# --- the table reader -------------------------------------------------------------------------


def test_kitti_times_are_seconds_in_frame_order(tmp_path: Path) -> None:
    path = tmp_path / "times.txt"
    path.write_text("\n".join(KITTI_TIMES) + "\n")
    table = read_time_table(path)
    assert table.frames is None
    assert (table.unit, table.unit_rule) == ("s", "detected")
    assert table.times_ns[:3] == [0, 103_735_900, 207_338_100]


def test_tum_rgb_txt_skips_comments_and_keeps_every_digit(tmp_path: Path) -> None:
    path = tmp_path / "rgb.txt"
    lines = ["# color images", "# file: 'rgbd_dataset_freiburg1_xyz.bag'", "# timestamp filename"]
    lines += [f"{t} rgb/{t}.png" for t in TUM_TIMES]
    path.write_text("\n".join(lines) + "\n")
    table = read_time_table(path)
    assert table.frames is not None and table.frames[0] == f"rgb/{TUM_TIMES[0]}.png"
    assert table.unit == "s"
    assert table.times_ns[0] == 1_305_031_102_175_304_000  # exact: no float rounding


def test_openbot_header_states_nanoseconds(tmp_path: Path) -> None:
    path = tmp_path / "rgbFrames.txt"
    rows = [f"{t},{i}" for i, t in enumerate(OPENBOT_TIMES)]
    path.write_text("timestamp[ns],frame\n" + "\n".join(rows) + "\n")
    table = read_time_table(path)
    assert (table.unit, table.unit_rule) == ("ns", "header")
    assert table.times_ns == OPENBOT_TIMES
    assert table.frames == [str(i) for i in range(8)]


@pytest.mark.parametrize(
    ("header", "scale"),
    [("time_s", 10**9), ("t (ms)", 10**6), ("stamp_us", 10**3), ("timestamp[ns]", 1)],
)
def test_a_stated_unit_wins_over_detection(tmp_path: Path, header: str, scale: int) -> None:
    path = tmp_path / "t.csv"
    path.write_text(f"frame,{header}\n0,0\n1,2\n2,4\n")
    table = read_time_table(path)
    assert table.times_ns == [0, 2 * scale, 4 * scale]
    assert table.frames == ["0", "1", "2"]


def test_whole_numbers_without_a_unit_are_nanoseconds(tmp_path: Path) -> None:
    path = tmp_path / "t.txt"
    path.write_text("100 0\n200 1\n")
    assert read_time_table(path).times_ns == [100, 200]


def test_a_bad_time_names_its_line(tmp_path: Path) -> None:
    path = tmp_path / "t.txt"
    path.write_text("0.0 a.png\nsoon b.png\n")
    with pytest.raises(InputError, match=r"line 2: 'soon' is not a time"):
        read_time_table(path)


# --- through vpcli analyze, one test per layout ----------------------------------------------


def test_kitti_layout(tmp_path: Path) -> None:
    seq = tmp_path / "sequences" / "00"
    write_frames(seq / "image_0", [f"{i:06d}.png" for i in range(8)])
    (seq / "times.txt").write_text("\n".join(KITTI_TIMES) + "\n")
    run = tmp_path / "run"
    code, _, err = analyze(
        str(seq / "image_0"), "--timestamps", str(seq / "times.txt"), "-o", str(run)
    )
    assert code == 0, err
    expected = [ns_of_seconds(t) for t in KITTI_TIMES[1:]]
    assert csv_times(run) == expected
    assert mcap_times(run) == expected


def test_tum_layout(tmp_path: Path) -> None:
    seq = tmp_path / "rgbd_dataset_freiburg1_xyz"
    write_frames(seq / "rgb", [f"{t}.png" for t in TUM_TIMES])
    lines = ["# color images", "# timestamp filename"] + [f"{t} rgb/{t}.png" for t in TUM_TIMES]
    (seq / "rgb.txt").write_text("\n".join(lines) + "\n")
    run = tmp_path / "run"
    code, _, err = analyze(str(seq / "rgb"), "--timestamps", str(seq / "rgb.txt"), "-o", str(run))
    assert code == 0, err
    expected = [ns_of_seconds(t) for t in TUM_TIMES[1:]]
    assert csv_times(run) == expected
    assert mcap_times(run) == expected


def test_openbot_layout(tmp_path: Path) -> None:
    data = tmp_path / "data"
    # 0.jpeg ... 7.jpeg, listed in the table in a shuffled order
    write_frames(data / "images", [f"{i}.jpeg" for i in range(8)])
    order = [3, 0, 7, 1, 5, 2, 6, 4]
    rows = [f"{OPENBOT_TIMES[i]},{i}" for i in order]
    (data / "rgbFrames.txt").write_text("timestamp[ns],frame\n" + "\n".join(rows) + "\n")
    run = tmp_path / "run"
    code, _, err = analyze(
        str(data / "images"), "--timestamps", str(data / "rgbFrames.txt"), "-o", str(run)
    )
    assert code == 0, err
    assert csv_times(run) == OPENBOT_TIMES[1:]
    assert mcap_times(run) == OPENBOT_TIMES[1:]


def test_frames_missing_from_the_table_are_named(tmp_path: Path) -> None:
    images = write_frames(tmp_path / "images", [f"{i}.jpeg" for i in range(8)])
    rows = [f"{OPENBOT_TIMES[i]},{i}" for i in (0, 1, 2, 4, 5, 7)]
    table = tmp_path / "rgbFrames.txt"
    table.write_text("timestamp[ns],frame\n" + "\n".join(rows) + "\n")
    code, _, err = analyze(str(images), "--timestamps", str(table), "-o", str(tmp_path / "run"))
    assert code == 1
    assert err == f"vpcli: error: {table} has no time for 2 of 8 images: 3.jpeg, 6.jpeg\n"
    assert not (tmp_path / "run").exists()


def test_two_frames_at_one_time_are_an_error(tmp_path: Path) -> None:
    images = write_frames(tmp_path / "images", [f"{i:06d}.png" for i in range(3)])
    table = tmp_path / "times.txt"
    table.write_text("0.0\n0.1\n0.1\n")
    code, _, err = analyze(str(images), "--timestamps", str(table), "-o", str(tmp_path / "run"))
    assert code == 1
    assert "gives 000001.png and 000002.png the same time" in err


def test_a_missing_table_is_an_input_error(tmp_path: Path) -> None:
    images = write_frames(tmp_path / "images", ["a.png", "b.png"])
    code, _, err = analyze(str(images), "--timestamps", str(tmp_path / "nope.txt"))
    assert code == 1
    assert err == f"vpcli: error: timestamps file not found: {tmp_path / 'nope.txt'}\n"


@pytest.mark.realdata
@pytest.mark.skipif(not OPENBOT.is_dir(), reason="../shared/realdata/openbot_track is absent")
def test_real_openbot_log(tmp_path: Path) -> None:
    run = tmp_path / "run"
    table = OPENBOT / "rgbFrames.txt"
    code, _, err = analyze(
        str(OPENBOT / "images"), "--timestamps", str(table), "--max-frames", "20", "-o", str(run)
    )
    assert code == 0, err
    with table.open(newline="") as f:
        truth = {int(r["frame"]): int(r["timestamp[ns]"]) for r in csv.DictReader(f)}
    with (run / "analysis.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 19
    # frame i is the image i.jpeg: its time is the table's, to the nanosecond
    assert [int(r["timestamp_ns"]) for r in rows] == [truth[i] for i in range(1, 20)]
    assert mcap_times(run) == [truth[i] for i in range(1, 20)]


def test_frames_are_analysed_in_time_order(tmp_path: Path) -> None:
    names = [f"cam_{c}.png" for c in "abcdefgh"]
    images = write_frames(tmp_path / "images", names)
    times = [5, 1, 7, 2, 8, 3, 6, 4]  # name order is not time order
    table = tmp_path / "times.csv"
    table.write_text(
        "file,time_s\n" + "".join(f"{n},{t}\n" for n, t in zip(names, times, strict=True))
    )
    run = tmp_path / "run"
    code, _, err = analyze(str(images), "--timestamps", str(table), "-o", str(run))
    assert code == 0, err
    assert csv_times(run) == [t * 1_000_000_000 for t in range(2, 9)]
