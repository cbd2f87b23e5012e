"""Which run folders of a batch are complete already (and so skipped when it runs again)."""

from __future__ import annotations

import json
from typing import Any

from vpcli.batch.plan import RunSettings, Task
from vpcli.batch.worker import SKIPPED, RunResult, batch_record
from vpcli.run_folder import RunFolder


def complete_summary(task: Task, settings: RunSettings) -> dict[str, Any] | None:
    """Return the summary of a complete run of this input with these settings, else None.

    Complete: summary.json present, not stopped early, written for the same input files
    (path, size, modification time) and the same settings, and every output it lists there.
    """
    folder = RunFolder(task.folder)
    try:
        data = json.loads(folder.summary.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("stopped_early") is not False:
        return None
    if data.get("batch") != batch_record(task, settings):
        return None
    outputs = data.get("outputs")
    if not isinstance(outputs, list) or not folder.params.is_file():
        return None
    needed = {folder.csv.name, folder.mcap.name} | ({folder.rrd.name} if settings.rrd else set())
    if not needed <= set(outputs) or not all((task.folder / str(n)).is_file() for n in outputs):
        return None
    return data


def skipped_row(task: Task, summary: dict[str, Any]) -> RunResult:
    """Return the row of a skipped run, with the counts of its earlier summary."""
    row = RunResult(input=task.input.label, run=task.run, status=SKIPPED, exit_code=0)
    row = row.with_summary(summary)
    row.elapsed_s = summary.get("elapsed_s")
    return row
