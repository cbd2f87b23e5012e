"""Logging: quiet as a library, -v/--verbose (info) and --debug (debug) on the command line."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.conftest import ROOT
from vpcli.cli import app
from vpcli.commands.common import STDERR_HANDLER


@pytest.fixture(autouse=True)
def _restore_logger(monkeypatch: pytest.MonkeyPatch) -> object:
    """Keep --debug from leaking into other tests (it sets VPCLI_DEBUG and the level)."""
    monkeypatch.setenv("VPCLI_DEBUG", "0")
    logger = logging.getLogger("vpcli")
    level = logger.level
    yield
    logger.setLevel(level)


def run(*args: str) -> tuple[int, str, str]:
    """Run vpcli; return exit code, stdout and stderr."""
    result = CliRunner().invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def log_lines(stderr: str, level: str) -> list[str]:
    """The log lines of one level on stderr."""
    return [line for line in stderr.splitlines() if line.startswith(f"vpcli: {level}: ")]


def test_library_code_is_quiet_without_the_cli() -> None:
    """Importing vpcli adds a NullHandler: a warning of library code prints nothing.

    Without it, Python's last-resort handler would print the warning on stderr.
    """
    code = (
        "import logging, vpcli.run; "
        "handlers = logging.getLogger('vpcli').handlers; "
        "assert handlers and all(isinstance(h, logging.NullHandler) for h in handlers); "
        "logging.getLogger('vpcli.run').warning('library warning')"
    )
    env = {k: v for k, v in os.environ.items() if k != "VPCLI_DEBUG"}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""


@pytest.mark.parametrize(
    ("flags", "infos", "debugs"),
    [
        ([], False, False),
        (["-v"], True, False),
        (["--verbose"], True, False),
        (["--debug"], True, True),
    ],
)
def test_levels_of_the_command_line(
    flags: list[str], infos: bool, debugs: bool, drive_video: Path, tmp_path: Path
) -> None:
    code, stdout, stderr = run(
        *flags, "analyze", str(drive_video), "-o", str(tmp_path / "run"), "--no-rrd", "-q"
    )
    assert code == 0, stderr
    info = log_lines(stderr, "info")
    debug = log_lines(stderr, "debug")
    if infos:
        assert "vpcli: info: read 12 frames, analysed 11 " in "\n".join(info) + " ", stderr
    else:
        assert info == []
    if debugs:
        frames = [line for line in debug if "[vpcli.run] frame " in line]
        assert len(frames) == 11, stderr
        assert frames[0].startswith("vpcli: debug: [vpcli.run] frame 1 at ")
    else:
        assert debug == []
    assert "vpcli:" not in stdout  # logs never go to standard output


def test_the_handler_is_installed_once_and_follows_stderr(
    drive_video: Path, tmp_path: Path
) -> None:
    """Two runs in one process: one handler, each line once, on each run's own stderr."""
    for k in range(2):
        _, _, stderr = run("-v", "analyze", str(drive_video), "-o", str(tmp_path / f"r{k}"), "-q")
        assert len(log_lines(stderr, "info")) == 1, stderr
    assert logging.getLogger("vpcli").handlers.count(STDERR_HANDLER) == 1


def test_debug_also_logs_skipped_frames(tmp_path: Path) -> None:
    """A source's skip reason is a debug line under --debug (and only a summary warning else)."""
    import cv2

    from tests.conftest import drive_frames

    folder = tmp_path / "frames"
    folder.mkdir()
    for i, img in enumerate(drive_frames(4)):
        cv2.imwrite(str(folder / f"{i}.png"), img)
    (folder / "2.png").write_bytes(b"not a png")
    args = ["analyze", str(folder), "-o", str(tmp_path / "o"), "--no-rrd", "-q", "--force"]
    _, _, quiet = run(*args)
    assert log_lines(quiet, "debug") == []
    _, _, loud = run("--debug", *args)
    assert any(
        "[vpcli.sources.images] skipping unreadable image" in x for x in log_lines(loud, "debug")
    )
