"""``vpcli simulate``: the paper's closed-loop experiments in synthetic environment maps."""

from __future__ import annotations

import math
import sys
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from vpcli.commands.common import (
    OUTPUTS_PANEL,
    ForceOption,
    QuietOption,
    RrdOption,
    command_errors,
)
from vpcli.config import load_params
from vpcli.errors import UsageError
from vpcli.run_folder import (
    CSV_NAME,
    MASKS_NAME,
    PARAMS_NAME,
    PATH_NAME,
    SIM_RRD_NAME,
    SIM_SETTINGS_NAME,
    SUMMARY_NAME,
    TRAJECTORY_NAME,
    TRIAL_DIR,
    TRIALS_NAME,
    VIDEO_NAME,
    SimFolder,
    lock_folder,
    prepare_folder,
)

if TYPE_CHECKING:
    from vpcli.sim.trials import TrialResult

# The simulator, the sinks and rich's tables are imported when the command runs, so that
# `vpcli --help` and `--version` start fast (docs/benchmarks-startup.md).

MAP = "Map and start (override the sidecar)"
CAM = "Camera (override the sidecar)"
ROBOT = "Robot and loop"
ERR = "Errors and trials"
OUT = OUTPUTS_PANEL


class FallbackChoice(str, Enum):
    """What the robot does when the pipeline gives no command."""

    keep = "keep"
    rotate = "rotate"


def parse_resolution(text: str | None) -> tuple[int, int] | None:
    """Parse ``WIDTHxHEIGHT``."""
    if text is None:
        return None
    parts = text.lower().replace(" ", "").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise UsageError(f"--resolution must be WIDTHxHEIGHT, e.g. 320x240, got {text!r}") from None
    return w, h


@command_errors
def simulate(
    map_path: Annotated[
        Path,
        typer.Argument(
            metavar="MAP",
            help="Environment map image (dark = obstacle, light = floor) with a TOML sidecar "
            "<map>.toml beside it.",
            show_default=False,
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Output folder.",
            show_default="runs/sim-<map name>",
            rich_help_panel=OUT,
            metavar="DIR",
        ),
    ] = None,
    force: ForceOption = False,
    quiet: QuietOption = False,
    rrd: RrdOption = True,
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            "-c",
            help="TOML file of pipeline parameters (over the simulator's defaults).",
            metavar="FILE",
        ),
    ] = None,
    steps: Annotated[
        int, typer.Option("--steps", help="Steps (frames) per trial.", rich_help_panel=ROBOT)
    ] = 500,
    dt: Annotated[
        float,
        typer.Option(
            "--dt", help="Seconds per step (video frame interval).", rich_help_panel=ROBOT
        ),
    ] = 0.1,
    robot_radius: Annotated[
        float, typer.Option("--robot-radius", help="Robot radius in metres.", rich_help_panel=ROBOT)
    ] = 0.2,
    max_translation: Annotated[
        float | None,
        typer.Option(
            "--max-translation",
            help="Tm, metres per step.",
            rich_help_panel=ROBOT,
            show_default="0.05",
        ),
    ] = None,
    max_rotation: Annotated[
        float | None,
        typer.Option(
            "--max-rotation",
            help="Rm, radians per step.",
            rich_help_panel=ROBOT,
            show_default="0.025",
        ),
    ] = None,
    fallback: Annotated[
        FallbackChoice,
        typer.Option(
            "--fallback",
            help="Without a command (no plane / no motion): keep the "
            "last command, or rotate in place.",
            rich_help_panel=ROBOT,
        ),
    ] = FallbackChoice.keep,
    allow_reverse: Annotated[
        bool,
        typer.Option(
            "--allow-reverse",
            help="Execute T < 0 (the camera cannot see behind; off: T is clipped at 0).",
            rich_help_panel=ROBOT,
        ),
    ] = False,
    motion_error: Annotated[
        float,
        typer.Option(
            "--motion-error",
            help="Relative error e: T and R are each multiplied by 1 + U(-e, e) every step.",
            rich_help_panel=ERR,
        ),
    ] = 0.0,
    plane_error: Annotated[
        float,
        typer.Option(
            "--plane-error",
            help="Fraction of the detected plane's pixels flipped at random before the potential.",
            rich_help_panel=ERR,
        ),
    ] = 0.0,
    trials: Annotated[
        int, typer.Option("--trials", help="Number of seeded trials.", rich_help_panel=ERR)
    ] = 1,
    seed: Annotated[int, typer.Option("--seed", help="Random seed.", rich_help_panel=ERR)] = 0,
    start_jitter: Annotated[
        float,
        typer.Option(
            "--start-jitter",
            help="Random start offset per trial, up to this many metres in x and y.",
            rich_help_panel=ERR,
        ),
    ] = 0.0,
    heading_jitter_deg: Annotated[
        float,
        typer.Option(
            "--heading-jitter-deg",
            help="Random start heading offset per trial, up to this many degrees.",
            rich_help_panel=ERR,
        ),
    ] = 0.0,
    metres_per_pixel: Annotated[
        float | None,
        typer.Option(
            "--metres-per-pixel",
            help="Map scale.",
            rich_help_panel=MAP,
            show_default="the sidecar's",
        ),
    ] = None,
    start_x: Annotated[
        float | None,
        typer.Option(
            "--start-x",
            help="Start x in metres (from the map's left edge).",
            rich_help_panel=MAP,
            show_default="the sidecar's",
        ),
    ] = None,
    start_y: Annotated[
        float | None,
        typer.Option(
            "--start-y",
            help="Start y in metres (up from the map's bottom edge).",
            rich_help_panel=MAP,
            show_default="the sidecar's",
        ),
    ] = None,
    start_heading_deg: Annotated[
        float | None,
        typer.Option(
            "--start-heading-deg",
            help="Start heading, degrees CCW from +x (right).",
            rich_help_panel=MAP,
            show_default="the sidecar's",
        ),
    ] = None,
    camera_height: Annotated[
        float | None,
        typer.Option(
            "--camera-height",
            help="Camera height in metres.",
            rich_help_panel=CAM,
            show_default="the sidecar's, else 0.4",
        ),
    ] = None,
    camera_pitch_deg: Annotated[
        float | None,
        typer.Option(
            "--camera-pitch-deg",
            help="Downward pitch in degrees.",
            rich_help_panel=CAM,
            show_default="the sidecar's, else 28",
        ),
    ] = None,
    focal_px: Annotated[
        float | None,
        typer.Option(
            "--focal-px",
            help="Focal length in pixels.",
            rich_help_panel=CAM,
            show_default="the sidecar's, else 300",
        ),
    ] = None,
    resolution: Annotated[
        str | None,
        typer.Option(
            "--resolution",
            help="Image size in pixels.",
            rich_help_panel=CAM,
            show_default="the sidecar's, else 320x240",
            metavar="WIDTHxHEIGHT",
        ),
    ] = None,
) -> None:
    """Run the visual-potential controller in closed loop in a synthetic map (paper §4.2)."""
    from vpcli.commands.progress import progress_bar, progress_enabled
    from vpcli.sim.loop import SimParams, sim_pipeline_params
    from vpcli.sim.maps import load_map
    from vpcli.sim.session import SessionOptions, run_session

    size = parse_resolution(resolution)
    overrides: dict[str, Any] = {
        "metres_per_pixel": metres_per_pixel,
        "start.x_m": start_x,
        "start.y_m": start_y,
        "start.heading_deg": start_heading_deg,
        "camera.height_m": camera_height,
        "camera.pitch_deg": camera_pitch_deg,
        "camera.focal_px": focal_px,
        "camera.width_px": None if size is None else size[0],
        "camera.height_px": None if size is None else size[1],
    }
    params = (
        load_params(config, base=sim_pipeline_params())
        .with_overrides(
            {"control.max_translation_m": max_translation, "control.max_rotation_rad": max_rotation}
        )
        .validate()
    )
    env = load_map(map_path, overrides=overrides, limits=params.limits)
    sim = SimParams(
        steps=steps,
        dt_s=dt,
        robot_radius_m=robot_radius,
        motion_error=motion_error,
        plane_error=plane_error,
        start_translation_m=params.control.max_translation_m,
        fallback=fallback.value,  # type: ignore[arg-type]
        allow_reverse=allow_reverse,
    ).validate()
    if not (1 <= trials <= 100_000):
        raise UsageError(f"--trials = {trials} is out of range: must be in [1, 100000]")
    if seed < 0:
        raise UsageError(f"--seed = {seed} must be >= 0")
    size_m = max(env.width_m, env.height_m)
    if not 0 <= start_jitter <= size_m:  # also false for NaN and infinity
        raise UsageError(
            f"--start-jitter must be a finite number of metres from 0 to the map's size "
            f"({size_m:g} m), got {start_jitter}"
        )
    if not 0 <= heading_jitter_deg <= 180:
        raise UsageError(
            f"--heading-jitter-deg must be a finite number of degrees from 0 to 180, "
            f"got {heading_jitter_deg}"
        )
    options = SessionOptions(
        trials=trials,
        seed=seed,
        start_jitter_m=start_jitter,
        heading_jitter_rad=math.radians(heading_jitter_deg),
        rrd=rrd,
    )
    if 2 * robot_radius >= min(env.width_m, env.height_m):
        raise UsageError(
            f"--robot-radius {robot_radius} m does not fit in the map "
            f"({env.width_m:g} m x {env.height_m:g} m)"
        )
    folder = out if out is not None else Path("runs") / f"sim-{map_path.stem}"
    inputs = [map_path, map_path.with_suffix(".toml"), *([config] if config else [])]
    SimFolder(folder).check_inputs([p for p in inputs if p.exists()])
    from vpcli.run import stop_on_signals

    with lock_folder(folder):
        prepare_folder(SimFolder(folder), force=force)
        with (
            stop_on_signals() as stop,
            progress_bar(
                f"simulate {map_path.name}",
                steps * trials,
                enabled=progress_enabled(quiet),
                unit="steps",
            ) as advance,
        ):
            results, summary = run_session(
                env,
                sim,
                params,
                folder,
                options,
                advance=advance,
                stop=lambda: stop.signal_name,
            )
    if not quiet:
        _print_results(results, summary, folder)
    error = stop.error()
    if error is not None:
        raise error


def _print_results(results: list[TrialResult], summary: dict[str, Any], folder: Path) -> None:
    """Print one line per trial (with several) and the summary table on stdout."""
    from rich.console import Console
    from rich.table import Table

    console = Console(file=sys.stdout, highlight=False, soft_wrap=True)
    if len(results) > 1:
        lines = Table(title="trials", show_edge=False)
        for name in (
            "trial",
            "collided",
            "steps",
            "distance m",
            "min clearance m",
            "mean speed m/s",
        ):
            lines.add_column(name, justify="right")
        for r in results:
            lines.add_row(
                str(r.trial),
                "yes" if r.collided else "no",
                str(r.steps),
                f"{r.distance_m:.2f}",
                f"{r.min_clearance_m:.3f}",
                f"{r.mean_speed_m_s:.3f}",
            )
        console.print(lines)
    table = Table(title=f"simulate {summary['map']}", show_header=False, show_edge=False)
    table.add_column("key")
    table.add_column("value", justify="right")
    table.add_row("trials", str(summary["trials"]))
    table.add_row(
        "collision-free",
        f"{summary['collision_free']} ({100 * summary['collision_free_rate']:.0f} %)",
    )
    table.add_row("mean distance", f"{summary['mean_distance_m']:.2f} m")
    table.add_row("min clearance", f"{summary['min_clearance_m']:.3f} m")
    table.add_row("mean speed", f"{summary['mean_speed_m_s']:.3f} m/s")
    if summary.get("stopped_early"):
        table.add_row("stopped early", str(summary["stop_reason"]))
    console.print(table)
    console.print("\n".join(output_lines(folder)))


OUTPUT_FILES: tuple[tuple[str, str], ...] = (
    (CSV_NAME, "control series of trial 0 (the CSV of vpcli analyze)"),
    (TRAJECTORY_NAME, "pose, command and clearance per step of trial 0"),
    (PATH_NAME, "the paths on the map"),
    (VIDEO_NAME, "trial 0's camera video"),
    (f"{MASKS_NAME}/", "ground-truth floor masks, for vpcli evaluate"),
    (SIM_RRD_NAME, "Rerun recording of trial 0"),
    (TRIALS_NAME, "one line per trial"),
    (f"{TRIAL_DIR}/", "the trajectory of every trial"),
    (SUMMARY_NAME, "the summary above"),
    (SIM_SETTINGS_NAME, "effective map, camera, robot and session settings"),
    (PARAMS_NAME, "effective pipeline parameters (a --config file)"),
)
"""The files of a simulation run folder, in the order they are listed."""


def output_lines(folder: Path) -> list[str]:
    """Return the lines that list the files of a run folder and how to open the recording."""
    present = [(n, d) for n, d in OUTPUT_FILES if (folder / n.rstrip("/")).exists()]
    width = max((len(n) for n, _ in present), default=0)
    lines = [f"results          {folder}/"]
    lines += [f"                 {n:<{width}}  {d}" for n, d in present]
    if (folder / SIM_RRD_NAME).exists():
        lines.append(f"open with        rerun {folder / SIM_RRD_NAME}")
    return lines
