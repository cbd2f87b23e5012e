"""Collision-free rates of the closed loop over the sample maps, with and without errors.

Run from the repository root::

    python benchmarks/sim_rates.py --trials 20 --steps 400

Each trial starts from the map's start pose moved by up to ``--start-jitter`` metres and
``--heading-jitter-deg`` degrees (seeded), so trials without errors differ too. Prints a
Markdown table; ``--json`` also writes the numbers. Also measures the renderer's frames/s.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from vpcli.sim.loop import SimParams, run_records, sim_pipeline_params
from vpcli.sim.maps import Pose, clearance_map, load_map
from vpcli.sim.render import Renderer
from vpcli.sim.session import SessionOptions, jittered_start
from vpcli.sim.trials import summarise, trial_result

MAPS = ("room", "corridor", "hall")


def render_rate(name: str, frames: int = 200) -> float:
    """Return the renderer's frames/s at the map's camera settings along a straight walk."""
    env = load_map(Path("sample_data/maps") / f"{name}.png")
    renderer = Renderer(env)
    s = env.start
    t0 = time.perf_counter()
    for i in range(frames):
        renderer.render(Pose(s.x_m + 0.001 * i, s.y_m, s.heading_rad + 0.002 * i))
    return frames / (time.perf_counter() - t0)


def main() -> None:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--error", type=float, default=0.2)
    ap.add_argument("--start-jitter", type=float, default=0.3)
    ap.add_argument("--heading-jitter-deg", type=float, default=15.0)
    ap.add_argument("--maps", nargs="*", default=list(MAPS))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="pipeline parameter override (a number), repeatable",
    )
    args = ap.parse_args()
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = float(value)
    params = sim_pipeline_params().with_overrides(overrides)
    rows = []
    for name in args.maps:
        env = load_map(Path("sample_data/maps") / f"{name}.png")
        renderer = Renderer(env)
        clearance = clearance_map(env)
        for error in (0.0, args.error):
            sim = SimParams(steps=args.steps, motion_error=error, plane_error=error)
            options = SessionOptions(
                trials=args.trials,
                seed=args.seed,
                start_jitter_m=args.start_jitter,
                heading_jitter_rad=math.radians(args.heading_jitter_deg),
            )
            results = []
            t0 = time.perf_counter()
            steps = 0
            for i in range(args.trials):
                rng = np.random.default_rng([args.seed, i])
                start_rng, loop_rng = rng.spawn(2)
                start = jittered_start(env, options, start_rng)
                records = run_records(
                    env,
                    sim,
                    params,
                    rng=loop_rng,
                    start=start,
                    renderer=renderer,
                    clearance=clearance,
                )
                steps += len(records)
                results.append(trial_result(i, args.seed, records, sim.dt_s))
            elapsed = time.perf_counter() - t0
            summary = summarise(results)
            summary.update(
                {
                    "map": name,
                    "error": error,
                    "steps_per_s": steps / elapsed,
                    "collided_trials": [r.trial for r in results if r.collided],
                }
            )
            rows.append(summary)
            print(
                f"{name:9s} error {error:.0%}: {summary['collision_free']}/{args.trials} "
                f"collision-free, mean distance {summary['mean_distance_m']:.1f} m, "
                f"min clearance {summary['min_clearance_m']:.3f} m "
                f"({steps / elapsed:.0f} steps/s)",
                flush=True,
            )
    rates = {name: render_rate(name) for name in args.maps}
    print()
    print(
        "| map | errors (motion, plane) | collision-free | mean distance m | "
        "min clearance m | mean speed m/s |"
    )
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['map']} | {r['error']:.0%}, {r['error']:.0%} | "
            f"{r['collision_free']}/{r['trials']} ({r['collision_free_rate']:.0%}) | "
            f"{r['mean_distance_m']:.1f} | {r['min_clearance_m']:.3f} | "
            f"{r['mean_speed_m_s']:.3f} |"
        )
    print()
    for name, fps in rates.items():
        print(f"render {name}: {fps:.0f} frames/s (320x240, 2x supersampled)")
    if args.json is not None:
        args.json.write_text(
            json.dumps(
                {
                    "args": {k: str(v) for k, v in vars(args).items()},
                    "rows": rows,
                    "render_fps": rates,
                },
                indent=2,
            )
            + "\n",
            encoding="utf-8",
        )


if __name__ == "__main__":
    main()
