"""Golden output: the sample clip's analysis matches the committed expected CSV.

The expected file and its tolerances are in sample_data/make_golden.py, which regenerates
it on purpose (``python sample_data/make_golden.py``; see docs/testing.md).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from types import ModuleType

import pytest

from tests.conftest import ROOT, load_script


def _load_golden() -> ModuleType:
    """Import sample_data/make_golden.py (a script, not a package module)."""
    return load_script(ROOT / "sample_data" / "make_golden.py", "make_golden")


golden = _load_golden()


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The analysis.csv of the sample clip with the defaults, as the code gives it now."""
    return golden.analyse(tmp_path_factory.mktemp("golden") / "run")  # type: ignore[no-any-return]


def test_sample_clip_matches_the_golden_csv(fresh: Path) -> None:
    assert golden.GOLDEN.is_file(), "no golden CSV: run python sample_data/make_golden.py"
    problems = golden.differences(golden.GOLDEN, fresh)
    assert not problems, (
        "the analysis of the sample clip changed:\n"
        + "\n".join(problems[:20])
        + "\nif the change is intended, run: python sample_data/make_golden.py"
    )


def test_golden_covers_every_status_and_real_motion() -> None:
    """The clip exercises the method: many ok rows that steer, on a floor that fills much."""
    _, rows = golden.read_rows(golden.GOLDEN)
    assert len(rows) >= 40
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) >= 0.8 * len(rows)
    assert max(abs(float(r["rotation_rad"])) for r in ok) > 0.005
    assert min(float(r["plane_fraction"]) for r in ok) > 0.2


def test_a_changed_default_is_caught(tmp_path: Path) -> None:
    """A small change of one default (the plane's tolerance, 0.3 -> 0.36 px) fails the check."""
    changed = golden.analyse(tmp_path / "run", ["--tolerance", "0.36"])
    assert golden.differences(golden.GOLDEN, changed)


def test_comparison_states_what_differs(fresh: Path, tmp_path: Path) -> None:
    """Each kind of difference is named: a value beyond its tolerance, a status, a row."""
    text = fresh.read_text().splitlines()
    header = text[0].split(",")
    assert golden.differences(fresh, fresh) == []
    row = text[1].split(",")
    col = header.index("rotation_rad")
    row[col] = repr(float(row[col]) + 2 * golden.TOLERANCES["rotation_rad"])
    nudged = tmp_path / "nudged.csv"
    nudged.write_text("\n".join([text[0], ",".join(row), *text[2:]]) + "\n")
    (problem,) = golden.differences(fresh, nudged)
    assert problem.startswith("row 1 rotation_rad:")
    row[col] = repr(float(text[1].split(",")[col]) + golden.TOLERANCES["rotation_rad"] / 2)
    nudged.write_text("\n".join([text[0], ",".join(row), *text[2:]]) + "\n")
    assert golden.differences(fresh, nudged) == []
    short = tmp_path / "short.csv"
    short.write_text("\n".join(text[:-1]) + "\n")
    assert golden.differences(fresh, short) == [
        f"expected {len(text) - 1} rows, got {len(text) - 2}"
    ]
    copy = tmp_path / "copy.csv"
    shutil.copy(fresh, copy)
    assert golden.differences(copy, fresh) == []
