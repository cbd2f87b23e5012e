"""Results are never lost or overwritten: the run-folder lock, inputs that are never written,
and simulate's stop handling under SIGINT, SIGTERM and SIGHUP."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.conftest import drive_frames, write_video
from vpcli.cli import app
from vpcli.files import LOCK_NAME, FolderLock

runner = CliRunner()
MAPS = Path(__file__).resolve().parents[1] / "sample_data" / "maps"
ROOT = Path(__file__).resolve().parents[1]


def error_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("vpcli: error:")]


def one_line_error(code: int, fragment: str, *args: str) -> None:
    result = runner.invoke(app, list(args))
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    lines = error_lines(result.output)
    assert len(lines) == 1, result.output
    assert fragment in lines[0], lines[0]


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_video(tmp_path_factory.mktemp("clip") / "clip.mp4", drive_frames(40) * 4)


# --- the run-folder lock -----------------------------------------------------------------


def test_a_second_run_into_a_locked_folder_refuses_even_with_force(
    drive_video: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    out.mkdir()
    first_part = out / "analysis.csv.part"
    first_part.write_text("frame\n1\n")
    with FolderLock(out):
        one_line_error(
            1,
            "in use by another vpcli run",
            "analyze",
            str(drive_video),
            "-o",
            str(out),
            "--force",
            "-q",
        )
        assert first_part.read_text() == "frame\n1\n"  # the first run's file is untouched
        assert not (out / "analysis.csv").exists()
    assert not (out / LOCK_NAME).exists()
    result = runner.invoke(app, ["analyze", str(drive_video), "-o", str(out), "--force", "-q"])
    assert result.exit_code == 0, result.output
    assert not (out / LOCK_NAME).exists()
    assert not first_part.exists()  # stale once nobody holds the lock


def test_simulate_holds_the_lock_too(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    out.mkdir()
    with FolderLock(out):
        one_line_error(
            1,
            "in use by another vpcli run",
            "simulate",
            str(MAPS / "room.png"),
            "-o",
            str(out),
            "--force",
            "-q",
        )
    assert list(out.iterdir()) == []


def test_the_lock_names_the_holding_process(tmp_path: Path) -> None:
    with FolderLock(tmp_path), pytest.raises(Exception, match=f"process {os.getpid()}"):
        FolderLock(tmp_path).__enter__()


def _csv_rows(path: Path) -> int:
    with path.open(newline="") as f:
        return sum(1 for _ in csv.DictReader(f))


def test_concurrent_runs_into_one_folder(clip: Path, tmp_path: Path) -> None:
    """The interleaving of the issue: a second --force run while the first writes."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "vpcli", "analyze", str(clip), "-o", str(out), "--no-rrd", "-q"]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    part = out / "analysis.csv.part"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (part.exists() and part.read_text().count("\n") > 3):
        time.sleep(0.02)
    first.send_signal(signal.SIGSTOP)  # hold the first run mid-write, deterministically
    try:
        second = subprocess.run([*cmd, "--force"], capture_output=True, text=True, timeout=60)
    finally:
        first.send_signal(signal.SIGCONT)
    _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    assert second.returncode == 1, second.stderr
    assert len(error_lines(second.stderr)) == 1
    assert "in use by another vpcli run" in second.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert _csv_rows(out / "analysis.csv") == summary["frames_analysed"] == 159
    from mcap.reader import make_reader

    with (out / "analysis.mcap").open("rb") as f:
        assert len(list(make_reader(f).iter_messages(topics=["/vp/control"]))) == 159
    assert not list(out.glob("*.part")) and not (out / LOCK_NAME).exists()


# --- no command writes onto a file it reads ------------------------------------------------


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("safety")
    sim = root / "run"
    args = ["simulate", str(MAPS / "room.png"), "--steps", "8", "--out", str(sim), "--no-rrd", "-q"]
    assert runner.invoke(app, args).exit_code == 0
    args = ["analyze", str(sim / "camera.mp4"), "--layers", "--no-rrd", "-q", "-o", str(sim / "an")]
    assert runner.invoke(app, args).exit_code == 0
    return sim


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


@pytest.mark.parametrize(
    ("option", "target"),
    [
        ("--csv", "an/analysis.csv"),
        ("--csv", "an/analysis.mcap"),
        ("--plot", "an/analysis.mcap"),
        ("--plot", "an/summary.json"),
        ("--csv", "masks/index.csv"),
        ("--plot", "masks/000003.png"),
        ("--plot", "masks/new.png"),
    ],
)
def test_evaluate_never_writes_its_inputs(sim_run: Path, option: str, target: str) -> None:
    before = _snapshot(sim_run)
    one_line_error(
        2,
        "choose",
        "evaluate",
        str(sim_run / "an"),
        "--truth",
        str(sim_run / "masks"),
        option,
        str(sim_run / target),
    )
    assert _snapshot(sim_run) == before


def test_evaluate_csv_and_plot_must_differ(sim_run: Path, tmp_path: Path) -> None:
    same = str(tmp_path / "x.out")
    one_line_error(
        2,
        "name one file",
        "evaluate",
        str(sim_run / "an"),
        "--truth",
        str(sim_run / "masks"),
        "--csv",
        same,
        "--plot",
        same,
    )


def test_evaluate_never_writes_a_mask_named_in_the_index(sim_run: Path, tmp_path: Path) -> None:
    truth = tmp_path / "truth"
    truth.mkdir()
    outside = tmp_path / "mask3.png"
    shutil.copy(sim_run / "masks" / "000003.png", outside)
    (truth / "index.csv").write_text("frame_index,file\n3,../mask3.png\n")
    before = outside.read_bytes()
    one_line_error(
        2,
        "input of this command",
        "evaluate",
        str(sim_run / "an"),
        "--truth",
        str(truth),
        "--plot",
        str(outside),
    )
    assert outside.read_bytes() == before


@pytest.mark.parametrize("name", ["analysis.mcap", "analysis.csv", "params.toml"])
def test_export_never_writes_its_input_even_with_force(sim_run: Path, name: str) -> None:
    before = _snapshot(sim_run / "an")
    one_line_error(
        2,
        "input of this command",
        "export",
        str(sim_run / "an"),
        "-o",
        str(sim_run / "an" / name),
        "--force",
    )
    assert _snapshot(sim_run / "an") == before


def test_export_through_a_link_to_its_input_is_refused(sim_run: Path, tmp_path: Path) -> None:
    link = tmp_path / "link.csv"
    link.symlink_to(sim_run / "an" / "analysis.mcap")
    before = (sim_run / "an" / "analysis.mcap").read_bytes()
    one_line_error(
        2, "input of this command", "export", str(sim_run / "an"), "-o", str(link), "--force"
    )
    assert (sim_run / "an" / "analysis.mcap").read_bytes() == before


def test_analyze_never_writes_over_its_input_log_or_config(sim_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "an"
    shutil.copytree(sim_run / "an", run)
    before = _snapshot(run)
    one_line_error(
        2,
        "input of this command",
        "analyze",
        str(run / "analysis.mcap"),
        "-o",
        str(run),
        "--force",
        "-q",
    )
    assert _snapshot(run) == before
    one_line_error(
        2,
        "input of this command",
        "analyze",
        str(sim_run / "camera.mp4"),
        "-o",
        str(run),
        "--force",
        "-q",
        "--config",
        str(run / "params.toml"),
    )
    assert _snapshot(run) == before


def test_simulate_never_writes_over_its_map(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    shutil.copy(MAPS / "room.png", out / "path.png")
    shutil.copy(MAPS / "room.toml", out / "path.toml")
    before = _snapshot(out)
    one_line_error(
        2,
        "input of this command",
        "simulate",
        str(out / "path.png"),
        "-o",
        str(out),
        "--force",
        "-q",
    )
    assert _snapshot(out) == before
    (out / "masks").mkdir()
    shutil.copy(MAPS / "room.png", out / "masks" / "room.png")
    shutil.copy(MAPS / "room.toml", out / "masks" / "room.toml")
    one_line_error(
        2,
        "holds the input",
        "simulate",
        str(out / "masks" / "room.png"),
        "-o",
        str(out),
        "--force",
        "-q",
    )
    assert (out / "masks" / "room.png").is_file()


# --- simulate under signals --------------------------------------------------------------


def _default_signals() -> None:
    """Give a child the default handling of the signals under test, whatever this process
    inherited (``nohup`` ignores SIGHUP, a background job SIGINT), which vpcli keeps."""
    for s in (signal.SIGHUP, signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_DFL)


def _start_simulate(out: Path, *, ignore: tuple[signal.Signals, ...] = ()) -> subprocess.Popen[str]:
    def preexec() -> None:
        _default_signals()
        for s in ignore:
            signal.signal(s, signal.SIG_IGN)

    cmd = [
        sys.executable, "-m", "vpcli", "simulate", str(MAPS / "room.png"), "-o", str(out),
        "--steps", "400", "--trials", "40", "--resolution", "160x120", "--focal-px", "150", "-q",
    ]  # fmt: skip
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, preexec_fn=preexec
    )
    part = out / "analysis.csv.part"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if part.exists() and part.read_text().count("\n") > 5:
            return proc
        time.sleep(0.05)
    proc.kill()
    pytest.fail("simulate never started writing rows")


def _assert_finalised(out: Path, signal_name: str) -> None:
    leftovers = [p for p in out.rglob("*") if p.name.endswith(".part")]
    assert not leftovers, leftovers
    for name in (
        "trajectory.csv",
        "analysis.csv",
        "camera.mp4",
        "masks/index.csv",
        "summary.json",
        "path.png",
        "params.toml",
    ):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped_early"] is True
    assert signal_name in summary["stop_reason"]
    with (out / "trajectory.csv").open() as f:
        steps = list(csv.DictReader(f))
    assert len(steps) >= 5
    import av

    with av.open(str(out / "camera.mp4")) as container:
        assert sum(1 for _ in container.decode(video=0)) >= 5
    with (out / "trials.csv").open() as f:  # --trials 40: written also when stopped
        assert len(list(csv.DictReader(f))) == summary["trials_run"] >= 1


@pytest.mark.parametrize(
    ("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130), (signal.SIGHUP, 129)]
)
def test_simulate_finalises_every_output_on_a_signal(
    sig: signal.Signals, code: int, tmp_path: Path
) -> None:
    out = tmp_path / "sim"
    proc = _start_simulate(out)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert "Traceback" not in err and len(error_lines(err)) == 1
    _assert_finalised(out, sig.name)


def test_simulate_stops_on_sigint_inherited_as_ignored(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    proc = _start_simulate(out, ignore=(signal.SIGINT,))
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    _assert_finalised(out, "SIGINT")


def test_nohup_keeps_sighup_ignored(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    proc = _start_simulate(out, ignore=(signal.SIGHUP,))
    proc.send_signal(signal.SIGHUP)
    time.sleep(0.5)
    assert proc.poll() is None  # still running
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    _assert_finalised(out, "SIGTERM")


def test_analyze_stops_on_sighup(clip: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    proc = subprocess.Popen(
        [sys.executable, "-m", "vpcli", "analyze", str(clip), "-o", str(out), "--no-rrd", "-q"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_signals,
    )  # fmt: skip
    part = out / "analysis.csv.part"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (part.exists() and part.read_text().count("\n") > 3):
        time.sleep(0.02)
    proc.send_signal(signal.SIGHUP)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 129, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped_early"] and "SIGHUP" in summary["stop_reason"]
    assert not list(out.glob("*.part"))


def test_export_appending_onto_its_input_is_refused(sim_run: Path) -> None:
    mcap = sim_run / "an" / "analysis.mcap"
    before = mcap.read_bytes()
    with mcap.open("ab") as f:  # as the shell does for `vpcli export RUN >> RUN/analysis.mcap`
        proc = subprocess.run(
            [sys.executable, "-m", "vpcli", "export", str(sim_run / "an")],
            stdout=f,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
        )
    assert proc.returncode == 2, proc.stderr
    assert "standard output is" in proc.stderr and len(error_lines(proc.stderr)) == 1
    assert mcap.read_bytes() == before
