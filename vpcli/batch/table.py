"""The batch's own outputs: batch.csv, batch.json and the printed summary."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vpcli.batch.worker import DONE, FAILED, INTERRUPTED, NOT_RUN, SKIPPED, RunResult
from vpcli.csv_text import CsvTable, field_names, significant
from vpcli.files import write_text_atomic
from vpcli.run_folder import BATCH_CSV_NAME, BATCH_JSON_NAME

CSV_NAME = BATCH_CSV_NAME
JSON_NAME = BATCH_JSON_NAME
TABLE = CsvTable.of(
    field_names(RunResult),
    dict.fromkeys(("mean_translation_m", "mean_rotation_rad", "elapsed_s"), significant(9)),
)
"""batch.csv: unknown values empty, floats with 9 significant digits."""
COLUMNS = TABLE.names
STATUSES = (DONE, SKIPPED, FAILED, INTERRUPTED, NOT_RUN)


def csv_text(rows: Sequence[RunResult]) -> str:
    """Return batch.csv: a header and one row per input."""
    return TABLE.text(row.to_dict() for row in rows)


def counts(rows: Sequence[RunResult]) -> dict[str, int]:
    """Return the number of rows of each status."""
    by = Counter(r.status for r in rows)
    return {s: by.get(s, 0) for s in STATUSES}


def write_tables(out: Path, rows: Sequence[RunResult], info: dict[str, Any]) -> None:
    """Write batch.csv and batch.json (the same rows, with the batch's counts and settings)."""
    write_text_atomic(out / CSV_NAME, csv_text(rows))
    data = {**info, "counts": counts(rows), "runs": [r.to_dict() for r in rows]}
    write_text_atomic(out / JSON_NAME, json.dumps(data, indent=2) + "\n")


def summary_text(rows: Sequence[RunResult], out: Path, *, elapsed_s: float) -> str:
    """Return the printed end-of-batch summary."""
    n = counts(rows)
    parts = [f"{n[s]} {s.replace('_', ' ')}" for s in STATUSES if n[s] or s in (DONE, FAILED)]
    lines = [f"runs             {len(rows)}: " + ", ".join(parts)]
    ran = [r for r in rows if r.status in (DONE, FAILED, INTERRUPTED)]
    frames = sum(r.frames_read or 0 for r in ran)
    rate = frames / elapsed_s if elapsed_s > 0 else 0.0
    lines.append(f"frames read      {frames} in {elapsed_s:.1f} s ({rate:.1f} frames/s)")
    lines.extend(
        f"failed           {r.input}: {r.error} (exit {r.exit_code})"
        for r in rows
        if r.status == FAILED
    )
    lines.append(f"results          {out}/  ({CSV_NAME}, {JSON_NAME}, one folder per run)")
    return "\n".join(lines)
