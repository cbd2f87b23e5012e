"""Fuzzing: mutated files, random bytes, bombs and absurd option values give vpcli errors only.

CI runs every property derandomised (the same cases every time); ``pytest --slow`` runs
them randomised with many more examples.
"""

from __future__ import annotations

import functools
import json
import math
import os
import resource
import signal
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import typer.main
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from tests.bombs import GIB
from tests.conftest import drive_frames, write_video
from tests.mcap_fixtures import compressed_payload, raw_payload, scene, write_ros2
from vpcli.cli import app
from vpcli.errors import VpcliError
from vpcli.sources import SourceOptions, open_source

SLOW = os.environ.get("VPCLI_FUZZ_SLOW") == "1"
"""Set by ``pytest --slow`` (see conftest.py)."""

ROOT = Path(__file__).resolve().parents[1]
SECONDS_PER_EXAMPLE = 20
FUZZ = settings(
    max_examples=2000 if SLOW else 150,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=not SLOW,
)


class Hang(Exception):
    """A reader took longer than SECONDS_PER_EXAMPLE."""


@contextmanager
def time_limit(seconds: int) -> Iterator[None]:
    """Raise Hang when the block runs longer than ``seconds``."""

    def handler(_signum: int, _frame: object) -> None:
        raise Hang(f"reader still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, handler)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def read_all(path: Path, **options: object) -> int:
    """Open a path as vpcli does and decode every frame; return the count."""
    count = 0
    with time_limit(SECONDS_PER_EXAMPLE):
        try:
            source = open_source([path], SourceOptions(**options))  # type: ignore[arg-type]
            with source:
                for frame in source:
                    assert frame.image.ndim == 2
                    count += 1
        except VpcliError:
            pass
    return count


@functools.cache
def seed_files() -> dict[str, bytes]:
    """Valid files to mutate (not a test argument: hypothesis would print them)."""
    root = Path(tempfile.mkdtemp(prefix="vpcli-fuzz-"))
    raw = write_ros2(
        root / "raw.mcap", [raw_payload(scene(i), "rgb8") for i in range(4)], chunk_size=2048
    )
    jpeg = write_ros2(
        root / "jpeg.mcap", [compressed_payload(scene(i)) for i in range(4)], chunk_size=2048
    )
    video = write_video(root / "v.mp4", drive_frames(6, width=96, height=64))
    return {
        "raw.mcap": raw.read_bytes(),
        "jpeg.mcap": jpeg.read_bytes(),
        "v.mp4": video.read_bytes(),
    }


mutations = st.lists(
    st.tuples(st.floats(0.0, 1.0), st.binary(min_size=1, max_size=64)), min_size=1, max_size=6
)


def mutate(data: bytes, edits: list[tuple[float, bytes]], cut: float | None) -> bytes:
    """Overwrite bytes at relative positions, then optionally cut the file."""
    buf = bytearray(data)
    for where, chunk in edits:
        pos = int(where * (len(buf) - 1))
        buf[pos : pos + len(chunk)] = chunk
    if cut is not None:
        buf = buf[: int(len(buf) * cut)]
    return bytes(buf)


@pytest.mark.parametrize("seed_name", ["raw.mcap", "jpeg.mcap", "v.mp4"])
@FUZZ
@given(edits=mutations, cut=st.none() | st.floats(0.0, 1.0))
def test_mutated_files_raise_only_vpcli_errors(
    seed_name: str,
    edits: list[tuple[float, bytes]],
    cut: float | None,
    tmp_path: Path,
) -> None:
    path = tmp_path / f"fuzz-{seed_name}"
    path.write_bytes(mutate(seed_files()[seed_name], edits, cut))
    read_all(path)


@pytest.mark.parametrize("suffix", [".mcap", ".mp4", ".png"])
@FUZZ
@given(data=st.binary(max_size=4096))
def test_random_bytes_raise_only_vpcli_errors(suffix: str, data: bytes, tmp_path: Path) -> None:
    path = tmp_path / f"random{suffix}"
    path.write_bytes(data)
    read_all(path)


@FUZZ
@given(data=st.binary(min_size=8, max_size=512))
def test_mcap_magic_followed_by_random_bytes(data: bytes, tmp_path: Path) -> None:
    path = tmp_path / "magic.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + data)
    read_all(path)


# --- bombs: every compression layer, under an address-space limit --------------------------


def test_bombs_of_every_compression_layer_under_an_address_space_limit() -> None:
    """tests/fuzz_bombs.py in a child limited to 3 GiB of address space (1.2 GiB is libraries)."""

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (3 * GIB, 3 * GIB))

    args = [sys.executable, "-m", "tests.fuzz_bombs", "300" if SLOW else "25"]
    result = subprocess.run(
        [*args, "--random"] if SLOW else args,
        cwd=ROOT,
        capture_output=True,
        text=True,
        preexec_fn=limit,
        timeout=3000 if SLOW else 300,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr[-4000:]
    assert "peak memory" in result.stdout


# --- absurd values for every numeric option --------------------------------------------------

FLOAT_VALUES = ("nan", "inf", "-inf", "1e300", "-1e300", "1e-300", "-1")
INT_VALUES = (str(2**63), str(-(2**63)), str(10**30), "-1", "0")


def option_values(option: str, kind: str) -> list[str]:
    """The absurd values; with ``--slow`` also random magnitudes from 1e-320 to 1e308."""
    values = list(FLOAT_VALUES if kind == "float" else INT_VALUES)
    if SLOW and option not in ("--steps", "--trials"):  # valid big counts only take long
        rng = np.random.default_rng()  # randomised on purpose: --slow explores
        for _ in range(12):
            sign = rng.choice([-1, 1])
            if kind == "float":
                values.append(repr(float(sign * 10.0 ** rng.uniform(-320, 308))))
            else:
                values.append(str(int(sign) * int(10 ** rng.uniform(0, 30))))
    return values


def numeric_options() -> list[tuple[str, str, str]]:
    """Every (command, option, 'float' or 'int') of the CLI, read from its definitions."""
    found = []
    for name, command in sorted(typer.main.get_command(app).commands.items()):  # type: ignore[attr-defined]
        for param in command.params:
            kind = param.type_descriptor.annotation if param.param_type_name == "option" else None
            if kind in (float, int):
                found.append((name, param.opts[0], kind.__name__))
    return found


def test_every_numeric_option_is_found() -> None:
    options = {(c, o) for c, o, _ in numeric_options()}
    assert {("analyze", "--fps"), ("analyze", "--start"), ("analyze", "--max-frames")} <= options
    assert {("simulate", "--heading-jitter-deg"), ("simulate", "--dt")} <= options


@pytest.fixture(scope="module")
def cli_inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[str]]:
    """Small valid inputs for every command with numeric options: its base arguments."""
    root = tmp_path_factory.mktemp("options")
    frames = root / "frames"
    frames.mkdir()
    for i, image in enumerate(drive_frames(3, width=64, height=48)):
        cv2.imwrite(str(frames / f"f{i}.png"), image)
    runner = CliRunner()
    analysed = root / "an"
    done = runner.invoke(app, ["analyze", str(frames), "-o", str(analysed), "-q", "--layers"])
    assert done.exit_code == 0, done.output
    truth = root / "truth"
    truth.mkdir()
    for i in range(3):
        cv2.imwrite(str(truth / f"mask_{i}.png"), np.full((48, 64), 255, np.uint8))
    return {
        "analyze": [str(frames), "-o", str(root / "out"), "--force", "-q"],
        "batch": [str(frames), "-o", str(root / "batch"), "--force", "-q", "--jobs", "1"],
        "simulate": [
            str(ROOT / "sample_data" / "maps" / "room.png"),
            "-o",
            str(root / "sim"),
            "--force",
            "-q",
        ],
        "evaluate": [str(analysed), "--truth", str(truth), "--json"],
        "export": [str(analysed)],
        "info": [str(frames)],
    }


def strict_json(text: str) -> Any:
    """Parse JSON, refusing NaN and Infinity (which JSON does not have)."""

    def refuse(constant: str) -> None:
        raise ValueError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize(("command", "option", "kind"), numeric_options())
def test_absurd_numeric_option_values(
    command: str, option: str, kind: str, cli_inputs: dict[str, list[str]]
) -> None:
    base = cli_inputs[command]
    if command == "simulate" and option != "--steps":
        base = [*base, "--steps", "3"]
    runner = CliRunner()
    for value in option_values(option, kind):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = runner.invoke(app, [command, *base, f"{option}={value}"])
        where = f"{command} {option}={value}: exit {result.exit_code}\n{result.output}"
        overflow = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
        assert not overflow, f"{where}: numpy warned {overflow}: the value went through"
        assert result.exit_code in (0, 1, 2), where
        assert result.exception is None or isinstance(result.exception, SystemExit), where
        assert "Traceback" not in result.output and "internal error" not in result.output, where
        if result.exit_code:
            lines = result.stderr.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("vpcli: error: "), where
            continue
        out = Path(base[base.index("-o") + 1]) if "-o" in base else None
        for file in sorted(out.glob("*.json")) if out else []:
            strict_json(file.read_text())  # no NaN or Infinity written
        if command == "evaluate":
            strict_json(result.stdout)
        assert math.isfinite(float(value)), f"{where}: a non-finite value was accepted"


def test_chunk_index_naming_an_unknown_channel(tmp_path: Path) -> None:
    """Found by ``--slow``: mcap's seeking reader raised KeyError on this mutated summary."""
    path = tmp_path / "bad-index.mcap"
    path.write_bytes(mutate(seed_files()["jpeg.mcap"], [(0.94921875, b"\x00\x00")], None))
    read_all(path)
