"""Many seeded trials of the closed loop and their summary."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

from vpcli.sim.loop import StepRecord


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
    distance = sum(math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) for a, b in itertools.pairwise(records))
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


TRIAL_COLUMNS: tuple[str, ...] = tuple(TrialResult.__dataclass_fields__)


def trial_row(result: TrialResult) -> list[str]:
    """Return the CSV fields of one trial."""
    values: list[str] = []
    for key, value in asdict(result).items():
        if value is None:
            values.append("")
        elif isinstance(value, bool):
            values.append("1" if value else "0")
        elif isinstance(value, float):
            values.append(f"{value:.4f}")
        else:
            values.append(str(value))
        del key
    return values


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
