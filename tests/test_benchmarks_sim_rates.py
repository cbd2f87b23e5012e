"""benchmarks/sim_rates.py: its quick mode in 2 processes and chunks of 1 trial gives the numbers of
1 process and whole tasks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run(tmp_path: Path, jobs: int, chunk: int) -> dict[str, object]:
    out = tmp_path / f"rates{jobs}.json"
    md = tmp_path / f"rates{jobs}.md"
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "sim_rates.py"),
            "--quick",
            "--jobs",
            str(jobs),
            "--chunk",
            str(chunk),
            "--maps",
            "pillar_corridor",
            "wall_ahead",
            "--json",
            str(out),
            "--markdown",
            str(md),
        ],
        check=True,
        cwd=ROOT,
        capture_output=True,
        timeout=300,
    )
    assert "| pillar_corridor | 20%, 20% |" in md.read_text()
    data: dict[str, object] = json.loads(out.read_text())
    return data


def test_quick_run_in_two_processes_matches_one(tmp_path: Path) -> None:
    two, one = run(tmp_path, 2, 1), run(tmp_path, 1, 5)
    rows2, rows1 = two["rows"], one["rows"]
    assert isinstance(rows2, list) and isinstance(rows1, list)
    assert [(r["map"], r["error"]) for r in rows2] == [
        ("pillar_corridor", 0.0),
        ("pillar_corridor", 0.2),
        ("wall_ahead", 0.0),
        ("wall_ahead", 0.2),
    ]
    for a, b in zip(rows2, rows1, strict=True):
        assert a["trials"] == 2 and a["steps"] == 15
        for key in ("collision_free", "mean_distance_m", "min_clearance_m", "collided_trials"):
            assert a[key] == b[key]


def test_set_sim_keys_reach_the_robots_sim_params(monkeypatch: pytest.MonkeyPatch) -> None:
    # --set sim.memory=0 gives the trials a SimParams without the side memory
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import sim_rates

    seen = []

    def fake_trial(env, sim, params, trial, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(sim)
        raise StopIteration

    monkeypatch.setattr(sim_rates, "run_trial", fake_trial)
    sim_overrides = (("memory", 0.0), ("memory_steps", 7.0))
    task = sim_rates.Task("wall_ahead", 0.2, 0, 1, 15, 1, 0.0, 0.0, (), sim_overrides)
    with pytest.raises(StopIteration):
        sim_rates.run_task(task)
    assert seen[0].memory is False and seen[0].memory_steps == 7
    assert seen[0].motion_error == 0.2
    with pytest.raises(SystemExit, match="no such field"):
        sim_rates.sim_value("memroy", 0.0)
