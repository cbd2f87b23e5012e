"""The parameter table: one validator and coercer, --set, its precedence, the recorded command."""

from __future__ import annotations

import json
import shutil
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from vpcli.cli import app
from vpcli.commands.analyze import build_params
from vpcli.commands.common import recorded_command
from vpcli.config import (
    PipelineParams,
    PlaneParams,
    SimParams,
    load_params,
    params_from_mapping,
    params_with_assignments,
    parse_assignment,
)
from vpcli.core.plane import fit_planar_motion
from vpcli.errors import UsageError
from vpcli.sources import FrameSelection

MAPS = Path(__file__).resolve().parents[1] / "sample_data" / "maps"
SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "room" / "camera.mp4"
PAPER = Path(__file__).resolve().parents[1] / "docs" / "paper.toml"
runner = CliRunner()


def usage_message(*args: str) -> str:
    """Run vpcli, check it ends with one usage-error line (exit 2); return the message."""
    result = runner.invoke(app, list(args))
    assert result.exit_code == 2, (result.exit_code, result.output)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vpcli: error: "), result.stderr
    return lines[0].removeprefix("vpcli: error: ")


# --- the validator and coercer ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("toml", "message"),
    [
        (
            "[plane]\ntolerance_px = -1\n",
            "plane.tolerance_px = -1.0 is out of range: must be > 0.001 and <= 1000",
        ),
        ("[plane]\nransac_iterations = 0\n", "plane.ransac_iterations = 0 is out of range"),
        ("[flow]\nmethod = 'horn'\n", "flow.method = 'horn' is not one of: dis, farneback, lk"),
        ("[flow]\nfarneback_poly_n = 6\n", "flow.farneback_poly_n = 6 is not one of: 5, 7"),
        ("[plane]\nfill_unseen = 1\n", "plane.fill_unseen must be true or false, got 1"),
        ("[plane]\nseed = 1.5\n", "plane.seed must be an integer, got 1.5"),
        ("[field]\nsigma_px = 'wide'\n", "field.sigma_px must be a finite number, got 'wide'"),
        ("[field]\nsigma_px = nan\n", "field.sigma_px must be a finite number, got nan"),
        ("[ground]\nregion = [0.1, 0.9]\n", "ground.region must be a list of 4 finite numbers"),
        ("[ground]\nregion = [0.9, 0.1, 0.6, 1.0]\n", "ground.region = [0.9, 0.1, 0.6, 1.0] is"),
        ("[frames]\nroi_px = [0, 0, 4, 4]\n", "frames.roi_px = [0, 0, 4, 4] is invalid"),
        ("[limits]\nmax_chunk_bytes = 10\n", "limits.max_chunk_bytes = 10 is out of range"),
        ("[flow]\nspeed = 3\n", "unknown parameter flow.speed in [flow]; known: method, "),
    ],
)
def test_toml_and_set_give_the_same_message(toml: str, message: str, tmp_path: Path) -> None:
    data = tomllib.loads(toml)
    with pytest.raises(UsageError) as from_toml:
        params_from_mapping(data, origin="c.toml").validate()
    assert message in str(from_toml.value)
    [section] = data
    text = toml.splitlines()[1].replace(" = ", "=")
    with pytest.raises(UsageError) as from_set:
        params_with_assignments(PipelineParams(), [f"{section}.{text}"]).validate()
    assert message in str(from_set.value)


def test_a_record_built_in_python_is_checked_by_type_too() -> None:
    with pytest.raises(UsageError, match=r"plane\.tolerance_px must be a finite number, got 'x'"):
        PipelineParams(plane=PlaneParams(tolerance_px="x")).validate()  # type: ignore[arg-type]
    with pytest.raises(UsageError, match=r"sim\.steps = 0 is out of range: must be >= 1"):
        SimParams(steps=0).validate()
    with pytest.raises(UsageError, match=r"sim\.fallback = 'stop' is not one of: keep, rotate"):
        SimParams(fallback="stop").validate()  # type: ignore[arg-type]


def test_the_frame_selection_is_named_by_its_options() -> None:
    with pytest.raises(UsageError, match=r"^--every = 0 is out of range: must be >= 1$"):
        FrameSelection(every=0).validate()
    with pytest.raises(UsageError, match=r"^--start must be a finite number, got nan$"):
        FrameSelection(start_s=float("nan")).validate()
    with pytest.raises(UsageError, match=r"--end \(1\.0\) must be after --start \(5\.0\)"):
        FrameSelection(start_s=5.0, end_s=1.0).validate()
    assert FrameSelection(start_s=1.0, end_s=2.0, max_frames=3).validate().every == 1


# --- --set ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "dotted", "value"),
    [
        ("plane.fill_unseen=false", "plane.fill_unseen", False),
        ("ground.region=[0.1,0.9,0.6,1.0]", "ground.region", [0.1, 0.9, 0.6, 1.0]),
        ("plane.tolerance_px=0.5", "plane.tolerance_px", 0.5),
        ("plane.seed = 3", "plane.seed", 3),
        ('flow.method="lk"', "flow.method", "lk"),
        ("flow.method=lk", "flow.method", "lk"),
    ],
)
def test_set_values_are_toml_or_a_bare_word(text: str, dotted: str, value: object) -> None:
    assert parse_assignment(text) == (dotted, value)


@pytest.mark.parametrize("text", ["plane.seed", "seed=3", "plane.seed="])
def test_a_set_without_section_key_and_value_is_refused(text: str) -> None:
    with pytest.raises(UsageError, match=r"--set must be section\.key=value"):
        parse_assignment(text)


def test_precedence_defaults_config_set_flags(tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    config.write_text("[field]\nsigma_px = 6.0\n[plane]\nseed = 4\n")
    assert build_params(None, [], {}).field.sigma_px == 12.0
    assert build_params(config, [], {}).field.sigma_px == 6.0
    sets = ["field.sigma_px=7", "plane.seed=5", "field.sigma_px=7.5"]
    params = build_params(config, sets, {})
    assert (params.field.sigma_px, params.plane.seed) == (7.5, 5)
    assert build_params(config, sets, {"field.sigma_px": 8.0}).field.sigma_px == 8.0


def test_analyze_takes_set_and_records_it(drive_video: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = runner.invoke(
        app,
        [
            "analyze", str(drive_video), "-o", str(out), "--no-rrd", "-q",
            "--set", "plane.fill_unseen=false", "--set", "ground.region=[0.1,0.9,0.6,1.0]",
            "--set", "flow.method=lk", "--tolerance", "0.4", "--set", "plane.tolerance_px=9",
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    params = load_params(out / "params.toml")
    assert params.plane.fill_unseen is False
    assert params.ground.region == (0.1, 0.9, 0.6, 1.0)
    assert params.flow.method == "lk"
    assert params.plane.tolerance_px == 0.4  # the named flag wins over --set


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "plane.tolerance_px=-1"], "plane.tolerance_px = -1.0 is out of range"),
        (["--set", "plane.nothing=1"], "--set plane.nothing=1: unknown parameter plane.nothing"),
        (["--set", "bogus.x=1"], "unknown parameter bogus.x; the sections are: flow, plane"),
        (["--set", "plane.seed"], "--set must be section.key=value, got 'plane.seed'"),
        (["--roi", "1,2,3"], "--roi must be X,Y,W,H: 4 integers separated by commas"),
        (["--flow", "horn"], "invalid value for --flow: 'horn' is not one of"),
    ],
)
def test_bad_set_and_flags_are_one_line_usage_errors(
    args: list[str], message: str, drive_video: Path, tmp_path: Path
) -> None:
    assert message in usage_message("analyze", str(drive_video), "-o", str(tmp_path / "o"), *args)


def test_batch_takes_set_too(drive_video: Path, tmp_path: Path) -> None:
    out = tmp_path / "b"
    args = ["batch", str(drive_video), "-o", str(out), "-q", "--no-rrd", "--jobs", "1"]
    result = runner.invoke(app, [*args, "--set", "field.sigma_px=6", "--sigma", "5"])
    assert result.exit_code == 0, result.output
    assert load_params(out / "drive" / "params.toml").field.sigma_px == 5.0
    assert "must be section.key=value" in usage_message(*args, "--set", "x")


# --- the params.toml of a run gives the same run back -----------------------------------------


def test_params_toml_loads_back_and_gives_byte_identical_outputs(
    drive_video: Path, tmp_path: Path
) -> None:
    first = tmp_path / "first"
    options = [
        "--no-rrd", "-q", "--layers", "--tolerance", "0.45", "--seed", "3", "--sigma", "9",
        "--set", "ground.region=[0.15,0.85,0.6,1.0]", "--set", "plane.clean_px=1",
        "--set", "frames.roi_px=[0,8,320,224]",
    ]  # fmt: skip
    result = runner.invoke(app, ["analyze", str(drive_video), "-o", str(first), *options])
    assert result.exit_code == 0, result.output
    again = tmp_path / "again"
    config = tmp_path / "params.toml"
    shutil.copy(first / "params.toml", config)
    args = ["analyze", str(drive_video), "-o", str(again), "--no-rrd", "-q", "--layers"]
    result = runner.invoke(app, [*args, "--config", str(config)])
    assert result.exit_code == 0, result.output
    assert load_params(again / "params.toml") == load_params(first / "params.toml")
    assert load_params(config) != PipelineParams()
    for name in ("analysis.csv", "analysis.mcap"):
        assert (again / name).read_bytes() == (first / name).read_bytes(), name


# --- --seed means something -------------------------------------------------------------------


def noisy_correspondences() -> tuple[np.ndarray, np.ndarray]:
    """A planar motion on 300 points, 40 % of them moved at random (outliers), with noise."""
    rng = np.random.default_rng(0)
    src = rng.uniform(0, 320, (300, 2)).astype(np.float32)
    dst = src * 1.02 + np.float32([1.5, 3.0])
    dst += rng.normal(0, 0.3, dst.shape).astype(np.float32)
    out = rng.random(300) < 0.4
    dst[out] += rng.uniform(-8, 8, (int(out.sum()), 2)).astype(np.float32)
    return src, dst.astype(np.float32)


@pytest.mark.parametrize("model", ["homography", "affine"])
@pytest.mark.parametrize("method", ["usac", "ransac", "lmeds"])
def test_the_seed_changes_the_robust_fit_and_the_same_seed_repeats_it(
    model: str, method: str
) -> None:
    src, dst = noisy_correspondences()
    params = PlaneParams(model=model, robust_method=method, ransac_iterations=20)  # type: ignore[arg-type]

    def fit(seed: int) -> np.ndarray:
        found = fit_planar_motion(src, dst, replace(params, seed=seed), threshold_px=0.5)
        assert found is not None
        return found.matrix

    assert np.array_equal(fit(1), fit(1))
    assert np.array_equal(fit(0), fit(0))
    assert not np.array_equal(fit(1), fit(2))
    assert not np.array_equal(fit(0), fit(1))


def test_two_seeds_give_two_runs_and_one_seed_the_same_run(tmp_path: Path) -> None:
    """With the default estimator (RANSAC), on the sample clip's first 8 frames.

    With the paper's single robust fit (docs/paper.toml) the draws decide the plane; at the
    defaults the sample's fits grow to the same least-squares motions whatever the draws.
    """

    def run(name: str, seed: str) -> tuple[bytes, bytes]:
        out = tmp_path / name
        args = ["analyze", str(SAMPLE), "-o", str(out), "--no-rrd", "-q", "--max-frames", "8"]
        args += ["--config", str(PAPER)]
        result = runner.invoke(app, [*args, "--seed", seed])
        assert result.exit_code == 0, result.output
        return (out / "analysis.csv").read_bytes(), (out / "analysis.mcap").read_bytes()

    one = run("a", "1")
    assert run("b", "1") == one
    two = run("c", "2")
    assert two[0] != one[0] and two[1] != one[1]


# --- the recorded command -------------------------------------------------------------------


def test_the_recorded_command_is_what_was_typed() -> None:
    assert recorded_command(["/usr/bin/vpcli", "--debug", "analyze", "X"]) == (
        "vpcli --debug analyze X"
    )
    assert recorded_command(["vpcli", "analyze", "a b.mp4", "--tm", "0.1"]) == (
        "vpcli analyze 'a b.mp4' --tm 0.1"
    )
    assert recorded_command(["/x/vpcli/__main__.py", "batch", "d"]) == "vpcli batch d"
    assert recorded_command(["vpcli"]) == ""


def test_params_toml_records_the_command_of_vpcli_debug_analyze(
    drive_video: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "run"
    argv = ["/usr/bin/vpcli", "--debug", "analyze", str(drive_video), "-o", str(out), "-q"]
    monkeypatch.setattr("sys.argv", argv)
    monkeypatch.setenv("VPCLI_DEBUG", "0")  # restored after the test: --debug sets it
    result = runner.invoke(app, [*argv[1:], "--no-rrd"])
    assert result.exit_code == 0, result.output
    lines = (out / "params.toml").read_text().splitlines()
    assert f"# command: vpcli --debug analyze {drive_video} -o {out} -q" in lines


# --- the simulator's parameters ---------------------------------------------------------------


def test_simulate_takes_set_for_its_parameters(tmp_path: Path) -> None:
    shutil.copy(MAPS / "room.png", tmp_path / "room.png")
    shutil.copy(MAPS / "room.toml", tmp_path / "room.toml")
    out = tmp_path / "out"
    result = runner.invoke(
        app,
        [
            "simulate", str(tmp_path / "room.png"), "-o", str(out), "-q", "--no-rrd",
            "--set", "sim.steps=3", "--set", "camera.width_px=160", "--set", "camera.height_px=120",
            "--set", "camera.focal_px=150", "--set", "field.sigma_px=7", "--set", "trials.seed=4",
            "--set", "map.obstacle_height_m=2.5", "--set", "start.heading_deg=90", "--steps", "4",
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    settings = json.loads((out / "simulation.json").read_text())
    text = json.dumps(settings)
    assert '"steps": 4' in text  # the named option wins over --set
    assert '"focal_px": 150.0' in text and '"width_px": 160' in text
    assert settings["obstacle_height_m"] == 2.5
    assert abs(settings["start"]["heading_rad"] - 1.5707963) < 1e-6
    assert load_params(out / "params.toml").field.sigma_px == 7.0
    assert json.loads((out / "summary.json").read_text())["seed"] == 4


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "trials.count=0"], "trials.count = 0 is out of range: must be >= 1"),
        (["--trials", "0"], "trials.count = 0 is out of range"),
        (["--set", "sim.fallback=stop"], "sim.fallback = 'stop' is not one of: keep, rotate"),
        (["--set", "camera.focal_px=big"], "camera.focal_px must be a finite number"),
        (["--set", "robot.x=1"], "unknown section [robot]; known: sim, trials, camera, start, map"),
        (["--set", "sim.speed=1"], "--set sim.speed=1: unknown parameter sim.speed in [sim]"),
        (["--set", "map.metres_per_pixel=0"], "metres_per_pixel = 0.0 is out of range"),
        (["--set", "start.x_m=a"], "start.x_m must be a finite number, got 'a'"),
    ],
)
def test_simulate_set_errors(args: list[str], message: str, tmp_path: Path) -> None:
    got = usage_message("simulate", str(MAPS / "room.png"), "-o", str(tmp_path / "o"), *args)
    assert message in got


# --- the prewarp of the flow, once module constants -------------------------------------------


def test_the_prewarp_parameters_reach_the_pipeline() -> None:
    """flow.prewarp off gives other results from the second pair on (the first has no prior)."""
    from tests.conftest import drive_frames
    from vpcli.core.pipeline import Pipeline

    frames = drive_frames(4)

    def run(overrides: dict[str, object]) -> list[tuple[float, float]]:
        pipeline = Pipeline(PipelineParams().with_overrides(overrides))
        out = []
        for i, frame in enumerate(frames):
            r = pipeline.step(frame, frame_index=i, timestamp_ns=i * 100_000_000)
            if r is not None:
                out.append((r.command.rotation_rad, r.plane_fraction))
        return out

    on = run({})
    off = run({"flow.prewarp": False})
    assert on[0] == off[0] and on[1:] != off[1:]
    assert run({"flow.prewarp_start_px": 50.0, "flow.prewarp_full_px": 60.0}) == off
