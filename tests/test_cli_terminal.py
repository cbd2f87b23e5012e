"""The terminal as a user meets it: one-line usage errors, the help, start-up imports."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vpcli.cli import app

MAPS = Path(__file__).resolve().parents[1] / "sample_data" / "maps"
COMMANDS = ("analyze", "export", "info", "simulate", "evaluate")


def run(*args: str) -> tuple[int, str, str]:
    """Run vpcli; return exit code, stdout and stderr."""
    result = CliRunner().invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def usage_error(*args: str) -> str:
    """Run vpcli, check it is a one-line usage error with exit code 2; return the line."""
    code, out, err = run(*args)
    assert code == 2, (code, out, err)
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("vpcli: error: "), err
    assert not set("╭╮╰╯│") & set(err), err
    return lines[0]


# --- usage errors, one test per case ---------------------------------------------------------


def test_unknown_option(tmp_path: Path) -> None:
    line = usage_error("analyze", str(tmp_path), "--bogus")
    assert line.startswith("vpcli: error: no such option: --bogus")
    assert line.endswith("; see 'vpcli analyze --help'")


def test_unknown_option_suggests_the_close_ones(tmp_path: Path) -> None:
    line = usage_error("analyze", str(tmp_path), "--forc")
    assert "no such option: --forc (did you mean" in line and "--force" in line


def test_unknown_option_of_the_group() -> None:
    line = usage_error("--xyzzy")
    assert line == "vpcli: error: no such option: --xyzzy; see 'vpcli --help'"
    assert "no such option: --verbse (did you mean --verbose" in usage_error("--verbse")


def test_unknown_command() -> None:
    assert usage_error("bogus") == "vpcli: error: no such command 'bogus'; see 'vpcli --help'"


def test_misspelt_command_is_suggested() -> None:
    assert "did you mean 'analyze'?" in usage_error("analze", "x")


def test_not_an_integer(tmp_path: Path) -> None:
    line = usage_error("analyze", str(tmp_path), "--every", "zero")
    assert line == (
        "vpcli: error: invalid value for --every: 'zero' is not an integer; "
        "see 'vpcli analyze --help'"
    )


def test_not_a_number(tmp_path: Path) -> None:
    line = usage_error("analyze", str(tmp_path), "--fps", "fast")
    assert "invalid value for --fps: 'fast' is not a number" in line


def test_not_a_choice(tmp_path: Path) -> None:
    line = usage_error("analyze", str(tmp_path), "--flow", "sparse")
    assert "invalid value for --flow: 'sparse' is not one of 'dis', 'farneback', 'lk'" in line


def test_option_without_its_value(tmp_path: Path) -> None:
    line = usage_error("analyze", str(tmp_path), "--fps")
    assert line == "vpcli: error: option '--fps' requires an argument; see 'vpcli analyze --help'"


def test_switch_given_a_value(tmp_path: Path) -> None:
    line = usage_error("export", str(tmp_path), "--force=yes")
    assert "option '--force' does not take a value" in line
    assert line.endswith("see 'vpcli export --help'")


def test_missing_input() -> None:
    assert usage_error("analyze") == (
        "vpcli: error: missing argument INPUT...; see 'vpcli analyze --help'"
    )


def test_missing_map() -> None:
    assert usage_error("simulate") == (
        "vpcli: error: missing argument MAP; see 'vpcli simulate --help'"
    )


def test_missing_analysis_of_evaluate() -> None:
    assert "missing argument ANALYSIS" in usage_error("evaluate")


def test_value_out_of_range(tmp_path: Path) -> None:
    line = usage_error("analyze", str(tmp_path), "--every", "0")
    assert line == "vpcli: error: --every = 0 is out of range: must be >= 1"


def test_malformed_value(tmp_path: Path) -> None:
    line = usage_error("analyze", str(tmp_path), "--roi", "1,2,3")
    assert "--roi must be X,Y,W,H: 4 integers separated by commas" in line


def test_timestamps_for_a_video(drive_video: Path, tmp_path: Path) -> None:
    table = tmp_path / "times.txt"
    table.write_text("0.0\n0.1\n")
    line = usage_error("analyze", str(drive_video), "--timestamps", str(table))
    assert "--timestamps gives the times of an image folder" in line


def test_no_arguments_prints_the_help() -> None:
    code, out, err = run()
    assert code == 2 and err == ""
    assert out.startswith("Usage: vpcli [OPTIONS] COMMAND [ARGS]...")


def test_usage_errors_from_the_installed_command(tmp_path: Path) -> None:
    """The console script (not only CliRunner) prints the same one line."""
    done = subprocess.run(
        [sys.executable, "-m", "vpcli", "analyze", str(tmp_path), "--every", "zero"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2
    assert done.stdout == ""
    assert done.stderr == (
        "vpcli: error: invalid value for --every: 'zero' is not an integer; "
        "see 'vpcli analyze --help'\n"
    )


# --- help -------------------------------------------------------------------------------------


def help_of(*command: str) -> str:
    """Return the help text of a command."""
    code, out, err = run(*command, "--help")
    assert code == 0, err
    return out


@pytest.mark.parametrize("command", ["", *COMMANDS])
def test_help_reads_like_a_well_kept_cli(command: str) -> None:
    text = help_of(*([command] if command else []))
    assert text.startswith("Usage: vpcli ")
    assert not re.search(r"<(bool|int|float|str|path|list\[\w+\])>", text, re.I), text
    assert "{" not in text and "╭" not in text
    assert "-h, --help  " in text or re.search(r"-h, --help\s+Show", text)
    # every metavar in one style: upper case
    for names in re.findall(r"^  (-[^\n]*?)(?:  |$)", text, flags=re.MULTILINE):
        for word in names.replace(",", " ").split():
            if word.startswith(("-", "[")) or word == "/":
                continue  # names, and choices, which are written as typed
            assert word.replace("x", "X") == word.upper(), (word, names)


def test_switches_show_no_value_and_defaults_are_shown() -> None:
    text = help_of("analyze")
    assert "Usage: vpcli analyze [OPTIONS] INPUT..." in text
    assert re.search(r"^  --force\s+Overwrite existing results\.$", text, re.MULTILINE)
    assert re.search(r"^  -q, --quiet\s+No progress bar", text, re.MULTILINE)
    assert re.search(
        r"^  --rrd / --no-rrd\s+Write the Rerun recording\.\s+\[default: --rrd\]",
        text,
        re.MULTILINE,
    )
    assert re.search(
        r"^  -o, --out DIR\s+Output folder\.\s+\[default: runs/<input name>\]", text, re.MULTILINE
    )
    assert re.search(r"^  -c, --config FILE\s", text, re.MULTILINE)
    assert re.search(r"--fps FLOAT\s+.*\[default: 30\.0\]", text, re.DOTALL)
    assert re.search(
        r"--flow \[dis\|farneback\|lk\]\s+Optical flow back end\.\s+\[default: dis\]", text
    )
    assert "--timestamps FILE" in text
    for panel in ("Arguments:", "Options:", "Outputs:", "Input:", "Frame selection:"):
        assert f"\n{panel}\n" in text


def test_simulate_help_shows_the_simulator_defaults() -> None:
    from vpcli.sim.loop import sim_pipeline_params

    text = " ".join(help_of("simulate").split())
    params = sim_pipeline_params()
    assert (
        "--max-translation FLOAT Tm, metres per step. "
        f"[default: {params.control.max_translation_m:g}]" in text
    )
    assert (
        f"--max-rotation FLOAT Rm, radians per step. [default: {params.control.max_rotation_rad:g}]"
        in text
    )
    assert "Usage: vpcli simulate [OPTIONS] MAP" in text
    assert "--resolution WIDTHxHEIGHT" in text


# --- simulate lists its files -----------------------------------------------------------------


def test_simulate_lists_its_files_and_how_to_open_the_recording(tmp_path: Path) -> None:
    shutil.copy(MAPS / "room.png", tmp_path / "room.png")
    shutil.copy(MAPS / "room.toml", tmp_path / "room.toml")
    out = tmp_path / "out"
    code, stdout, err = run(
        "simulate", str(tmp_path / "room.png"), "-o", str(out), "--steps", "6",
        "--resolution", "160x120", "--focal-px", "150",
    )  # fmt: skip
    assert code == 0, err
    assert f"results          {out}/" in stdout
    listed = re.findall(r"^ {17}(\S+)\s{2,}\S", stdout, flags=re.MULTILINE)
    assert listed == [
        "analysis.csv", "trajectory.csv", "path.png", "camera.mp4", "masks/",
        "simulation.rrd", "summary.json", "simulation.json", "params.toml",
    ]  # fmt: skip
    for name in listed:
        assert (out / name.rstrip("/")).exists()
    assert f"open with        rerun {out / 'simulation.rrd'}" in stdout


# --- start-up ---------------------------------------------------------------------------------

HEAVY = ("numpy", "cv2", "av", "rerun", "mcap", "matplotlib", "rich", "vpcli.core", "vpcli.sim")


def test_the_cli_imports_no_heavy_library_at_start() -> None:
    """--help and --version stay fast: the commands import these when they run."""
    code = (
        "import sys, vpcli.cli, typer.main; typer.main.get_command(vpcli.cli.app); "
        f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == []


def test_version_and_help_import_no_heavy_library() -> None:
    code = (
        "import sys, runpy; sys.argv = ['vpcli', '--help']\n"
        "try:\n    runpy.run_module('vpcli', run_name='__main__')\n"
        "except SystemExit:\n    pass\n"
        f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules), file=sys.stderr)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert done.stdout.startswith("Usage: vpcli")
    assert done.stderr.split() == []


def test_the_commands_are_listed_whole() -> None:
    from vpcli.cli import COMMANDS

    text = help_of()
    listing = text.split("\nCommands:\n", 1)[1]
    for name, _function, summary in COMMANDS:
        assert re.search(rf"^  {name}\s+{re.escape(summary)}$", listing, re.MULTILINE), listing
    assert "..." not in listing
