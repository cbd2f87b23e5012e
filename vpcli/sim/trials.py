"""Seeded trials of the closed loop: one trial, its result, the CSV and summary of many.

:func:`run_trial` is the one trial loop of the simulator, ``vpcli simulate`` and the
benchmarks (``benchmarks/sim_rates.py``, ``benchmarks/quality.py``) alike: trial ``i`` of
seed ``s`` draws its start and its errors from ``numpy.random.default_rng([s, i])``, so its
outcome depends on nothing else (not on the trials run before it, nor on the process).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import astuple, dataclass
from typing import Any

import numpy as np

from vpcli.config import PipelineParams
from vpcli.csv_text import CsvTable, field_names, fixed
from vpcli.sim.loop import SimParams, SimStep, StepRecord, run
from vpcli.sim.maps import Clearance, EnvMap, Pose
from vpcli.sim.render import Renderer


@dataclass(frozen=True)
class TrialResult:
    """The outcome of one closed-loop run."""

    trial: int
    seed: int
    steps: int
    collided: bool
    collision_step: int | None
    distance_m: float
    min_clearance_m: float
    mean_speed_m_s: float
    duration_s: float


def trial_result(trial: int, seed: int, records: Sequence[StepRecord], dt_s: float) -> TrialResult:
    """Summarise one run's records."""
    distance = float(
        sum(math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) for a, b in itertools.pairwise(records))
    )
    last = records[-1]
    moves = len(records) - 1 if len(records) > 1 else 0
    duration = moves * dt_s
    return TrialResult(
        trial=trial,
        seed=seed,
        steps=moves,
        collided=last.collided,
        collision_step=last.step if last.collided else None,
        distance_m=distance,
        min_clearance_m=min(r.clearance_m for r in records),
        mean_speed_m_s=distance / duration if duration > 0 else 0.0,
        duration_s=duration,
    )


TRIALS_TABLE = CsvTable.of(
    field_names(TrialResult),
    dict.fromkeys(("distance_m", "min_clearance_m", "mean_speed_m_s", "duration_s"), fixed(4)),
)
"""trials.csv: one line per trial, floats with 4 decimals, no collision step empty."""


def trials_csv(results: Sequence[TrialResult]) -> str:
    """Return trials.csv."""
    return TRIALS_TABLE.text(astuple(r) for r in results)


def jittered_start(
    env: EnvMap, rng: np.random.Generator, start_jitter_m: float, heading_jitter_rad: float
) -> Pose:
    """Return the map's start pose moved by a uniform random offset (kept off obstacles)."""
    s = env.start
    if start_jitter_m <= 0 and heading_jitter_rad <= 0:
        return s
    for _ in range(100):
        dx, dy = rng.uniform(-1.0, 1.0, 2) * start_jitter_m
        dh = float(rng.uniform(-1.0, 1.0)) * heading_jitter_rad
        x, y = s.x_m + float(dx), s.y_m + float(dy)
        if 0 < x < env.width_m and 0 < y < env.height_m:
            row, col = env.cell_of(x, y)
            if not env.occupied[row, col]:
                return Pose(x, y, math.remainder(s.heading_rad + dh, 2 * math.pi))
    return s


def trial_start(
    env: EnvMap, trial: int, seed: int, start_jitter_m: float, heading_jitter_rad: float
) -> tuple[Pose, np.random.Generator]:
    """Return trial ``trial``'s start pose and the generator of its errors (seeded series)."""
    start_rng, loop_rng = np.random.default_rng([seed, trial]).spawn(2)
    return jittered_start(env, start_rng, start_jitter_m, heading_jitter_rad), loop_rng


def run_trial(
    env: EnvMap,
    sim: SimParams,
    params: PipelineParams,
    trial: int,
    *,
    seed: int,
    start_jitter_m: float = 0.0,
    heading_jitter_rad: float = 0.0,
    renderer: Renderer | None = None,
    clearance: Clearance | None = None,
    layers: bool = False,
    on_step: Callable[[SimStep], bool] | None = None,
) -> tuple[TrialResult, list[StepRecord]]:
    """Run trial ``trial`` of the seeded series ``seed``; return its result and records.

    The start is the map's, jittered by up to ``start_jitter_m`` and ``heading_jitter_rad``.
    ``on_step`` sees every step as it happens and returns True to end the trial there.
    """
    start, loop_rng = trial_start(env, trial, seed, start_jitter_m, heading_jitter_rad)
    records: list[StepRecord] = []
    for step in run(
        env,
        sim,
        params,
        rng=loop_rng,
        start=start,
        renderer=renderer,
        clearance=clearance,
        layers=layers,
    ):
        records.append(step.record)
        if on_step is not None and on_step(step):
            break
    return trial_result(trial, seed, records, sim.dt_s), records


def summarise(results: Sequence[TrialResult]) -> dict[str, Any]:
    """Return the summary of many trials (the keys of ``summary.json``)."""
    n = len(results)
    free = [r for r in results if not r.collided]
    return {
        "trials": n,
        "collision_free": len(free),
        "collision_free_rate": len(free) / n if n else 0.0,
        "mean_distance_m": sum(r.distance_m for r in results) / n if n else 0.0,
        "min_clearance_m": min((r.min_clearance_m for r in results), default=0.0),
        "mean_min_clearance_m": sum(r.min_clearance_m for r in results) / n if n else 0.0,
        "mean_speed_m_s": sum(r.mean_speed_m_s for r in results) / n if n else 0.0,
        "mean_steps": sum(r.steps for r in results) / n if n else 0.0,
    }
