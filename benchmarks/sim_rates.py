"""Collision-free rates of the closed loop over the sample maps, with and without errors.

Run from the repository root::

    python benchmarks/sim_rates.py                      # 50 trials x 500 steps, 5 maps, 2 jobs
    python benchmarks/sim_rates.py --trials 20 --steps 300 --maps corridor
    python benchmarks/sim_rates.py --quick              # smoke test (seconds)

Each trial starts from the map's start pose moved by up to ``--start-jitter`` metres and
``--heading-jitter-deg`` degrees (seeded), so trials without errors differ too. The trials
run in chunks of ``--chunk`` trials of one (map, error) pair, the chunks of all pairs
taken in turn, on ``--jobs`` processes side by side; the numbers do not depend on
``--jobs`` or ``--chunk`` (every trial has its own seed). Prints a Markdown table;
``--json`` also writes the numbers and ``--markdown`` the table, both rewritten after
every chunk, so a run stopped early keeps the trials it finished (the table says how
many). Also measures the renderer's frames/s.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from vpcli.sim.loop import SimParams, sim_pipeline_params
from vpcli.sim.maps import Pose, clearance_map, load_map
from vpcli.sim.render import Renderer
from vpcli.sim.trials import TrialResult, run_trial, summarise

MAPS_DIR = Path(__file__).resolve().parents[1] / "sample_data" / "maps"
MAPS = ("room", "corridor", "hall", "pillar_corridor", "wall_ahead")
DEFAULT_STEPS = SimParams().steps
"""The simulator's default trial length (``vpcli simulate --steps``), 500 steps."""


@dataclass(frozen=True)
class Task:
    """One map at one error setting: the seeded trials ``first`` to ``first + trials - 1``."""

    map_name: str
    error: float
    first: int
    trials: int
    steps: int
    seed: int
    start_jitter_m: float
    heading_jitter_deg: float
    overrides: tuple[tuple[str, float | bool], ...]
    sim_overrides: tuple[tuple[str, float], ...] = ()


def render_rate(name: str, frames: int = 200) -> float:
    """Return the renderer's frames/s at the map's camera settings along a straight walk."""
    env = load_map(MAPS_DIR / f"{name}.png")
    renderer = Renderer(env)
    s = env.start
    t0 = time.perf_counter()
    for i in range(frames):
        renderer.render(Pose(s.x_m + 0.001 * i, s.y_m, s.heading_rad + 0.002 * i))
    return frames / (time.perf_counter() - t0)


def sim_value(key: str, value: float) -> bool | int | float:
    """Return a number given for a ``SimParams`` field as that field's type (1/0 for a flag)."""
    types = {f.name: f.type for f in fields(SimParams)}
    if key not in types:
        raise SystemExit(f"--set sim.{key}: SimParams has no such field")
    if types[key] in (bool, "bool"):
        return bool(value)
    if types[key] in (int, "int"):
        return int(value)
    return value


def run_task(task: Task) -> tuple[Task, list[TrialResult], float, int]:
    """Run one chunk of trials; return them with the seconds and steps they took."""
    env = load_map(MAPS_DIR / f"{task.map_name}.png")
    renderer = Renderer(env)
    clearance = clearance_map(env)
    params = sim_pipeline_params().with_overrides(dict(task.overrides))
    chosen: dict[str, Any] = {key: sim_value(key, value) for key, value in task.sim_overrides}
    sim = SimParams(steps=task.steps, motion_error=task.error, plane_error=task.error, **chosen)
    results = []
    t0 = time.perf_counter()
    steps = 0
    for i in range(task.first, task.first + task.trials):
        result, records = run_trial(
            env,
            sim,
            params,
            i,
            seed=task.seed,
            start_jitter_m=task.start_jitter_m,
            heading_jitter_rad=math.radians(task.heading_jitter_deg),
            renderer=renderer,
            clearance=clearance,
        )
        steps += len(records)
        results.append(result)
    return task, results, time.perf_counter() - t0, steps


def summary_row(
    map_name: str, error: float, steps: int, results: list[TrialResult], seconds: float, n: float
) -> dict[str, Any]:
    """Return the summary row of one (map, error) pair's finished trials."""
    results = sorted(results, key=lambda r: r.trial)
    row = summarise(results)
    row.update(
        {
            "map": map_name,
            "error": error,
            "steps": steps,
            "steps_per_s": n / seconds if seconds > 0 else 0.0,
            "collided_trials": [r.trial for r in results if r.collided],
            "collision_steps": [r.collision_step for r in results if r.collided],
        }
    )
    return row


def table(rows: list[dict[str, Any]]) -> str:
    """Return the Markdown table of the rows."""
    out = [
        "| map | errors (motion, plane) | collision-free | mean distance m | "
        "min clearance m | mean speed m/s |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['map']} | {r['error']:.0%}, {r['error']:.0%} | "
            f"{r['collision_free']}/{r['trials']} ({r['collision_free_rate']:.0%}) | "
            f"{r['mean_distance_m']:.1f} | {r['min_clearance_m']:.3f} | "
            f"{r['mean_speed_m_s']:.3f} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=50, help="seeded trials per map and error")
    ap.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="steps per trial")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--error", type=float, default=0.2, help="motion and plane error")
    ap.add_argument("--errors-only", action="store_true", help="skip the trials without errors")
    ap.add_argument("--start-jitter", type=float, default=0.3)
    ap.add_argument("--heading-jitter-deg", type=float, default=15.0)
    ap.add_argument("--maps", nargs="*", default=list(MAPS))
    ap.add_argument("--jobs", type=int, default=2, help="processes running chunks side by side")
    ap.add_argument("--chunk", type=int, default=5, help="trials per chunk (task)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--markdown", type=Path, default=None, help="also write the table here")
    ap.add_argument("--quick", action="store_true", help="tiny run for the test suite")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="pipeline parameter override (a number, or true or false for a switch), "
        "repeatable; sim.KEY sets the robot's SimParams (1 or 0 for a switch: --set "
        "sim.memory=0)",
    )
    args = ap.parse_args(argv)
    if args.quick:
        args.trials, args.steps, args.maps = 2, 15, args.maps[:2]
    overrides, sim_overrides = [], []
    for item in args.set:
        key, _, value = item.partition("=")
        if key.startswith("sim."):
            sim_value(key[4:], float(value))  # fail early on an unknown key
            sim_overrides.append((key[4:], float(value)))
        elif value.lower() in ("true", "false"):
            overrides.append((key, value.lower() == "true"))
        else:
            overrides.append((key, float(value)))
    errors = [args.error] if args.errors_only else [args.error, 0.0]
    pairs = [(name, error) for error in errors for name in args.maps]
    chunk = max(1, args.chunk)
    tasks = [
        Task(
            map_name=name,
            error=error,
            first=first,
            trials=min(chunk, args.trials - first),
            steps=args.steps,
            seed=args.seed,
            start_jitter_m=args.start_jitter,
            heading_jitter_deg=args.heading_jitter_deg,
            overrides=tuple(overrides),
            sim_overrides=tuple(sim_overrides),
        )
        for first in range(0, args.trials, chunk)
        for name, error in pairs
    ]
    for name in args.maps:  # fail early, in this process, on a missing or bad map
        load_map(MAPS_DIR / f"{name}.png")
    t0 = time.perf_counter()
    done: dict[tuple[str, float], list[TrialResult]] = {pair: [] for pair in pairs}
    spent: dict[tuple[str, float], list[float]] = {pair: [0.0, 0.0] for pair in pairs}
    jobs = max(1, min(args.jobs, len(tasks)))
    pool = multiprocessing.get_context("spawn").Pool(jobs) if jobs > 1 else None
    results = pool.imap_unordered(run_task, tasks) if pool is not None else map(run_task, tasks)

    def rows_now() -> list[dict[str, Any]]:
        return [
            summary_row(name, error, args.steps, done[(name, error)], *spent[(name, error)])
            for name, error in sorted(pairs, key=lambda p: (args.maps.index(p[0]), p[1]))
            if done[(name, error)]
        ]

    try:
        for task, trials, seconds, steps in results:
            pair = (task.map_name, task.error)
            done[pair].extend(trials)
            spent[pair][0] += seconds
            spent[pair][1] += steps
            free = sum(not t.collided for t in done[pair])
            print(
                f"{task.map_name:16s} error {task.error:.0%}: trials {task.first}-"
                f"{task.first + task.trials - 1} done; {free}/{len(done[pair])} "
                f"collision-free so far ({steps / seconds:.0f} steps/s)",
                flush=True,
            )
            write_outputs(args, rows_now(), {}, time.perf_counter() - t0, jobs)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    wall_s = time.perf_counter() - t0
    rows = rows_now()
    rates = {name: render_rate(name, 20 if args.quick else 200) for name in args.maps}
    text = write_outputs(args, rows, rates, wall_s, jobs)
    print()
    print(text)
    for name, fps in rates.items():
        print(f"render {name}: {fps:.0f} frames/s (320x240, 2x supersampled)")
    return 0


def write_outputs(
    args: argparse.Namespace,
    rows: list[dict[str, Any]],
    rates: dict[str, float],
    wall_s: float,
    jobs: int,
) -> str:
    """Write the JSON and Markdown outputs asked for; return the table with its footer."""
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    short = [f"{r['map']} {r['trials']}" for r in rows if r["trials"] < args.trials]
    footer = (
        f"Up to {args.trials} trials x {args.steps} steps per map and error, seed "
        f"{args.seed}, {jobs} processes, {wall_s:.0f} s wall time, load average {load}."
    )
    if short:
        footer += f" Unfinished (trials done): {', '.join(short)}."
    text = table(rows) + "\n\n" + footer
    if args.markdown is not None:
        args.markdown.write_text(text + "\n", encoding="utf-8")
    if args.json is not None:
        args.json.write_text(
            json.dumps(
                {
                    "args": {k: str(v) for k, v in vars(args).items()},
                    "rows": rows,
                    "render_fps": rates,
                    "wall_s": wall_s,
                },
                indent=2,
            )
            + "\n",
            encoding="utf-8",
        )
    return text


if __name__ == "__main__":
    raise SystemExit(main())
