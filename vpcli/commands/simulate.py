"""``vpcli simulate``: the paper's closed-loop experiments in synthetic environment maps."""

from __future__ import annotations

import math
import sys
from dataclasses import replace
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
from vpcli.commands.table_options import SET_HELP, add_table_options, flag_overrides
from vpcli.config import (
    SECTIONS,
    SimParams,
    TrialParams,
    load_params,
    params_with_assignments,
    parse_assignment,
)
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
from vpcli.schema import set_values

if TYPE_CHECKING:
    from vpcli.sim.trials import TrialResult

# The simulator, the sinks and rich's tables are imported when the command runs, so that
# `vpcli --help` and `--version` start fast (docs/benchmarks-startup.md).

MAP = "Map and start (override the sidecar)"
CAM = "Camera (override the sidecar)"
ROBOT = "Robot and loop"
ERR = "Errors and trials"
OUT = OUTPUTS_PANEL


TABLE = (("sim", SimParams), ("trials", TrialParams))
"""The simulator's sections of the parameter table with flags here (camera: the sidecar's)."""
PANELS = {"": ROBOT, "sim.motion_error": ERR, "sim.plane_error": ERR, "trials": ERR}
MAP_SECTIONS = ("camera", "start", "map")
"""Sidecar tables that ``--set`` overrides (over the sidecar, under the named options)."""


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
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help=SET_HELP.replace(
                "see docs/parameters.md",
                "sections [sim], [trials], [camera], [start], [map] and the pipeline's; "
                "see docs/parameters.md",
            ),
            metavar="SECTION.KEY=VALUE",
        ),
    ] = None,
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
    **table_values: Any,
) -> None:
    """Run the visual-potential controller in closed loop in a synthetic map (paper §4.2)."""
    from vpcli.commands.progress import progress_bar, progress_enabled
    from vpcli.sim.loop import sim_pipeline_params
    from vpcli.sim.maps import load_map
    from vpcli.sim.session import SessionOptions, run_session

    size = parse_resolution(resolution)
    records, pipeline_sets, map_sets = split_assignments(set_ or [])
    flags = flag_overrides(table_values, TABLE)
    for dotted, value in flags.items():
        section, _, key = dotted.partition(".")
        records[section] = set_values(records[section], {key: value}, section=section)
    named: dict[str, Any] = {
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
    overrides = {**map_sets, **{k: v for k, v in named.items() if v is not None}}
    params = (
        params_with_assignments(load_params(config, base=sim_pipeline_params()), pipeline_sets)
        .with_overrides(
            {"control.max_translation_m": max_translation, "control.max_rotation_rad": max_rotation}
        )
        .validate()
    )
    env = load_map(map_path, overrides=overrides, limits=params.limits)
    sim: SimParams = records["sim"]
    if not any(a.partition("=")[0].strip() == "sim.start_translation_m" for a in set_ or []):
        sim = replace(sim, start_translation_m=params.control.max_translation_m)
    sim.validate()
    trial: TrialParams = records["trials"].validate()
    size_m = max(env.width_m, env.height_m)
    if trial.start_jitter_m > size_m:
        raise UsageError(
            f"trials.start_jitter_m = {trial.start_jitter_m!r} (--start-jitter) is out of range: "
            f"must be <= the map's larger side ({size_m:g} m)"
        )
    options = SessionOptions(
        trials=trial.count,
        seed=trial.seed,
        start_jitter_m=trial.start_jitter_m,
        heading_jitter_rad=math.radians(trial.heading_jitter_deg),
        rrd=rrd,
    )
    if 2 * sim.robot_radius_m >= min(env.width_m, env.height_m):
        raise UsageError(
            f"sim.robot_radius_m = {sim.robot_radius_m!r} m (--robot-radius) does not fit in "
            f"the map ({env.width_m:g} m x {env.height_m:g} m)"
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
                sim.steps * trial.count,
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


add_table_options(simulate, TABLE, PANELS)


def split_assignments(
    assignments: list[str],
) -> tuple[dict[str, Any], list[str], dict[str, Any]]:
    """Sort ``--set`` into the simulator's records, the pipeline's and the map's overrides."""
    records: dict[str, Any] = {name: cls() for name, cls in TABLE}
    pipeline: list[str] = []
    map_sets: dict[str, Any] = {}
    known = [*(name for name, _ in TABLE), *MAP_SECTIONS, *(name for name, _ in SECTIONS)]
    for text in assignments:
        dotted, value = parse_assignment(text)
        section, _, key = dotted.partition(".")
        if section in records:
            try:
                records[section] = set_values(records[section], {key: value}, section=section)
            except UsageError as exc:
                raise UsageError(f"--set {text}: {exc}") from None
        elif section in MAP_SECTIONS:
            map_sets[key if section == "map" else dotted] = value  # [map]: the top level
        elif section in dict(SECTIONS):
            pipeline.append(text)
        else:
            raise UsageError(
                f"--set {text}: unknown section [{section}]; known: {', '.join(known)}"
            )
    return records, pipeline, map_sets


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
