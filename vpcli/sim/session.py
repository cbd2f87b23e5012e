"""A simulation session: one or many trials of the closed loop, written to an output folder.

Trial 0 writes everything (video, masks, control series, Rerun recording, trajectory);
every trial adds its trajectory and its line in ``trials.csv``; ``summary.json`` sums up.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from vpcli import __version__
from vpcli.config import PipelineParams
from vpcli.files import write_text_atomic
from vpcli.run_folder import SimFolder, write_json, write_params
from vpcli.sim.files import MaskWriter, VideoWriter, trajectory_csv, write_image
from vpcli.sim.loop import SimParams, SimStep, StepRecord, frame_timestamp_ns
from vpcli.sim.maps import Clearance, EnvMap, Pose, clearance_map
from vpcli.sim.plot import figure_bgr, path_figure
from vpcli.sim.render import Renderer
from vpcli.sim.topdown import TopDownLogger, map_view
from vpcli.sim.trials import TrialResult, run_trial, summarise, trial_start, trials_csv
from vpcli.sinks.csv_table import ControlCsvWriter
from vpcli.sinks.rerun_rrd import RerunSink


@dataclass(frozen=True)
class SessionOptions:
    """What a session runs and writes."""

    trials: int = 1
    seed: int = 0
    start_jitter_m: float = 0.0
    heading_jitter_rad: float = 0.0
    rrd: bool = True


def run_session(
    env: EnvMap,
    sim: SimParams,
    params: PipelineParams,
    folder: Path,
    options: SessionOptions,
    *,
    advance: Callable[[int], None] | None = None,
    stop: Callable[[], str | None] | None = None,
) -> tuple[list[TrialResult], dict[str, Any]]:
    """Run the trials, write every output, return the trial results and the summary.

    ``stop`` is asked between steps; when it returns a reason (a signal name), the trial
    ends there, no further trial starts, and every output is still written, with the
    reason in ``summary.json`` (``stopped_early``, ``stop_reason``).
    """
    stopped = _Stopped(stop)
    runner = _TrialRunner(env, sim, params, options, Renderer(env), clearance_map(env))
    results: list[TrialResult] = []
    paths: list[list[StepRecord]] = []
    out = SimFolder(folder)
    if options.trials > 1:
        out.trial_dir.mkdir(exist_ok=True)
    for i in range(options.trials):
        if i == 0:
            result, records = _first_trial(runner, out, advance, stopped)
        else:
            result, records = runner.run(i, _progress(advance, stopped))
        if advance is not None and records[-1].collided:
            advance(sim.steps - records[-1].step)
        results.append(result)
        paths.append(records)
        if options.trials > 1:
            write_text_atomic(out.trial_dir / f"trajectory-{i:03d}.csv", trajectory_csv(records))
        if stopped.reason is not None:
            stopped.where = f"in trial {i} after step {records[-1].step}"
            break
    first = paths[0][0]
    start0 = Pose(first.x_m, first.y_m, first.heading_rad)
    figure = path_figure(env, paths, start=start0, radius_m=sim.robot_radius_m)
    write_image(out.path_png, figure_bgr(figure))
    summary = summarise(results)
    summary.update(
        {
            "map": env.name,
            "seed": options.seed,
            "steps": sim.steps,
            "motion_error": sim.motion_error,
            "plane_error": sim.plane_error,
            "vpcli_version": __version__,
            "trials_run": len(results),
            "stopped_early": stopped.reason is not None,
            "stop_reason": ""
            if stopped.reason is None
            else f"interrupted by {stopped.reason} {stopped.where}",
        }
    )
    if options.trials > 1:
        write_text_atomic(out.trials_csv, trials_csv(results))
    write_json(out.summary, summary)
    return results, summary


@dataclass(frozen=True)
class _TrialRunner:
    """What every trial of a session shares: map, settings, renderer and clearance map."""

    env: EnvMap
    sim: SimParams
    params: PipelineParams
    options: SessionOptions
    renderer: Renderer
    clearance: Clearance

    def run(
        self, i: int, on_step: Callable[[SimStep], bool], *, layers: bool = False
    ) -> tuple[TrialResult, list[StepRecord]]:
        """Run trial i, showing every step to ``on_step`` (True ends the trial)."""
        return run_trial(
            self.env,
            self.sim,
            self.params,
            i,
            seed=self.options.seed,
            start_jitter_m=self.options.start_jitter_m,
            heading_jitter_rad=self.options.heading_jitter_rad,
            renderer=self.renderer,
            clearance=self.clearance,
            layers=layers,
            on_step=on_step,
        )


def _progress(
    advance: Callable[[int], None] | None, stopped: _Stopped
) -> Callable[[SimStep], bool]:
    """Return the step callback that counts a step on the progress bar and asks to stop."""

    def on_step(step: SimStep) -> bool:
        if advance is not None and not step.record.collided:
            advance(1)
        return stopped()

    return on_step


def _first_trial(
    runner: _TrialRunner,
    out: SimFolder,
    advance: Callable[[int], None] | None,
    stopped: _Stopped,
) -> tuple[TrialResult, list[StepRecord]]:
    """Run trial 0 with every per-frame output."""
    env, sim, options = runner.env, runner.sim, runner.options
    header = f"vpcli {__version__} simulate: pipeline parameters"
    write_params(out.params, runner.params, header=header)
    start, _ = trial_start(env, 0, options.seed, options.start_jitter_m, options.heading_jitter_rad)
    write_json(out.settings, _settings(env, sim, options, start))
    progress = _progress(advance, stopped)
    with ExitStack() as stack:
        video = stack.enter_context(VideoWriter(out.video, dt_s=sim.dt_s))
        masks = stack.enter_context(MaskWriter(out.masks))
        control = stack.enter_context(ControlCsvWriter(out.csv))
        rrd: RerunSink | None = None
        top: TopDownLogger | None = None
        if options.rrd:
            rrd = stack.enter_context(
                RerunSink(
                    out.rrd,
                    recording_name=f"simulate {env.name}",
                    params=runner.params,
                    views=[map_view()],
                )
            )
            top = TopDownLogger(rrd.recording, env, radius_m=sim.robot_radius_m)

        def on_step(step: SimStep) -> bool:
            rec = step.record
            ts = frame_timestamp_ns(rec.step, sim.dt_s)
            if step.frame is not None:
                video.write(step.frame.image, rec.step)
                masks.write(step.frame.floor_mask, rec.step, ts)
            if step.result is not None:
                control.write(step.result)
                if rrd is not None:
                    rrd.write(step.result)
            if rrd is not None and top is not None:
                rrd.set_time(rec.step, ts)
                top.log(rec, remembered_m=step.remembered_m, refused=step.refused)
            return progress(step)

        result, records = runner.run(0, on_step, layers=options.rrd)
    write_text_atomic(out.trajectory, trajectory_csv(records))
    return result, records


class _Stopped:
    """Asks the caller's stop callback between steps and keeps the first reason given."""

    def __init__(self, ask: Callable[[], str | None] | None) -> None:
        self._ask = ask
        self.reason: str | None = None
        self.where = ""

    def __call__(self) -> bool:
        """True once a stop was requested."""
        if self.reason is None and self._ask is not None:
            self.reason = self._ask()
        return self.reason is not None


def _settings(env: EnvMap, sim: SimParams, options: SessionOptions, start: Pose) -> dict[str, Any]:
    """Return the effective map, camera, robot and session settings."""
    return {
        "map": env.name,
        "metres_per_pixel": env.metres_per_pixel,
        "obstacle_height_m": env.obstacle_height_m,
        "texture_seed": env.texture_seed,
        "start": asdict(start),
        "camera": asdict(env.camera),
        "sim": asdict(sim),
        "session": asdict(options),
    }
