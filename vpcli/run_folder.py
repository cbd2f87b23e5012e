"""Run folders: the names of the files analyze and simulate write, the lock, the overwrite check.

One place names every output file (a public interface, docs/outputs.md and
docs/simulate.md); :class:`RunFolder` is the folder of ``vpcli analyze``,
:class:`SimFolder` the folder of ``vpcli simulate``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, overload

from vpcli.config import PipelineParams, params_to_toml
from vpcli.errors import OutputError, UsageError
from vpcli.files import (
    PART_SUFFIX,
    FolderLock,
    inside,
    part_path,
    refuse_overwriting_inputs,
    write_text_atomic,
)

CSV_NAME = "analysis.csv"
"""The control series as CSV (analyze; simulate: trial 0's)."""
MCAP_NAME = "analysis.mcap"
"""The control series and layers as MCAP (analyze)."""
RRD_NAME = "analysis.rrd"
"""The Rerun recording of analyze."""
PARAMS_NAME = "params.toml"
"""The effective pipeline parameters, a ``--config`` file (analyze and simulate)."""
SUMMARY_NAME = "summary.json"
"""The run summary (analyze and simulate)."""

BATCH_CSV_NAME = "batch.csv"
"""Batch: one row per input, in the batch's folder."""
BATCH_JSON_NAME = "batch.json"
"""Batch: the same rows with the batch's counts and settings."""

TRAJECTORY_NAME = "trajectory.csv"
"""Simulate: trial 0's pose, command and clearance per step."""
PATH_NAME = "path.png"
"""Simulate: the paths of every trial on the map."""
VIDEO_NAME = "camera.mp4"
"""Simulate: trial 0's rendered camera video."""
MASKS_NAME = "masks"
"""Simulate: folder of trial 0's ground-truth floor masks and their ``index.csv``."""
MASK_INDEX_NAME = "index.csv"
"""The index of a mask folder (frame index, timestamp, file)."""
SIM_RRD_NAME = "simulation.rrd"
"""Simulate: trial 0's Rerun recording."""
SIM_SETTINGS_NAME = "simulation.json"
"""Simulate: the effective map, camera, robot and session settings."""
TRIALS_NAME = "trials.csv"
"""Simulate: one line per trial (with several)."""
TRIAL_DIR = "trials"
"""Simulate: folder of every trial's trajectory (with several)."""


class _File:
    """A file (or folder) of an output folder by name: ``folder.csv`` is its path there."""

    def __init__(self, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, folder: None, owner: type[OutputFolder]) -> _File: ...

    @overload
    def __get__(self, folder: OutputFolder, owner: type[OutputFolder]) -> Path: ...

    def __get__(self, folder: OutputFolder | None, owner: type[OutputFolder]) -> _File | Path:
        """Return the path in the folder (the descriptor itself on the class)."""
        return self if folder is None else folder.root / self.name


@dataclass(frozen=True)
class OutputFolder:
    """The output folder of one run: the files (and folders) it writes there."""

    root: Path
    NAMES: ClassVar[tuple[str, ...]] = ()
    """Every file and folder the run writes, by name."""

    def all_files(self) -> tuple[Path, ...]:
        """Every file and folder the run writes."""
        return tuple(self.root / name for name in self.NAMES)

    def check_inputs(self, inputs: Sequence[Path], option: str = "--out") -> None:
        """Raise UsageError when an output (or its ``.part``) is, or holds, an input."""
        outputs = self.all_files()
        refuse_overwriting_inputs([(option, p) for f in outputs for p in (f, part_path(f))], inputs)
        for path in inputs:
            for out in outputs:
                if out.is_dir() and inside(path, out):
                    raise UsageError(
                        f"{option} {self.root}: its {out.name}/ holds the input {path}; "
                        "choose another folder"
                    )


@dataclass(frozen=True)
class RunFolder(OutputFolder):
    """The files of one analysis run (``vpcli analyze``)."""

    NAMES = (CSV_NAME, MCAP_NAME, RRD_NAME, PARAMS_NAME, SUMMARY_NAME)
    csv = _File(CSV_NAME)
    mcap = _File(MCAP_NAME)
    rrd = _File(RRD_NAME)
    params = _File(PARAMS_NAME)
    summary = _File(SUMMARY_NAME)


@dataclass(frozen=True)
class SimFolder(OutputFolder):
    """The files and folders of one simulation run (``vpcli simulate``)."""

    NAMES = (
        TRAJECTORY_NAME,
        PATH_NAME,
        VIDEO_NAME,
        MASKS_NAME,
        CSV_NAME,
        SIM_RRD_NAME,
        PARAMS_NAME,
        SIM_SETTINGS_NAME,
        TRIALS_NAME,
        TRIAL_DIR,
        SUMMARY_NAME,
    )
    trajectory = _File(TRAJECTORY_NAME)
    path_png = _File(PATH_NAME)
    video = _File(VIDEO_NAME)
    masks = _File(MASKS_NAME)
    csv = _File(CSV_NAME)
    rrd = _File(SIM_RRD_NAME)
    params = _File(PARAMS_NAME)
    settings = _File(SIM_SETTINGS_NAME)
    trials_csv = _File(TRIALS_NAME)
    trial_dir = _File(TRIAL_DIR)
    summary = _File(SUMMARY_NAME)


def lock_folder(root: Path) -> FolderLock:
    """Create the output folder and return its lock (taken by ``with``), so runs never mix.

    A folder created here that is still empty when the lock is released (the run failed
    before writing anything) is removed again.
    """
    _refuse_file(root)
    created = not root.exists()
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _cannot_write_to(root, exc) from exc
    return FolderLock(root, remove_if_empty=created)


def prepare_folder(folder: OutputFolder, *, force: bool) -> None:
    """Create the folder; refuse to overwrite results without ``force``; drop stale parts.

    With ``force`` the earlier results are removed (a folder of them with the files in it).
    Call it holding the folder's lock (:func:`lock_folder`): stale parts are only stale
    when no other run is writing them.
    """
    root = folder.root
    _refuse_file(root)
    existing = [p for p in folder.all_files() if p.exists()]
    if existing and not force:
        raise OutputError(
            f"results already exist in {root} ({existing[0].name}); "
            "use --force to overwrite or --out to choose another folder"
        )
    try:
        root.mkdir(parents=True, exist_ok=True)
        for p in folder.all_files():
            part = part_path(p)
            if part.is_file():
                part.unlink()
        for p in existing:
            _remove(p)
    except OSError as exc:
        raise _cannot_write_to(root, exc) from exc
    probe = root / f".vpcli-write-test{PART_SUFFIX}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise _cannot_write_to(root, exc) from exc


def write_params(path: Path, params: PipelineParams, *, header: str) -> None:
    """Write the effective parameters as TOML that ``--config`` reads back."""
    write_text_atomic(path, params_to_toml(params, header=header))


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write a summary or settings file as indented JSON with sorted keys."""
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


write_summary = write_json
"""Write the run summary (``summary.json``)."""


def _remove(path: Path) -> None:
    """Remove an earlier output: a file, or a folder of files."""
    if path.is_dir():
        for child in sorted(path.iterdir()):
            child.unlink()
        path.rmdir()
    else:
        path.unlink()


def _refuse_file(root: Path) -> None:
    """Raise OutputError when the output folder's path is a file."""
    if root.exists() and not root.is_dir():
        raise OutputError(f"output path {root} exists and is not a folder")


def _cannot_write_to(root: Path, exc: OSError) -> OutputError:
    """Return the error for an OS failure preparing the output folder."""
    return OutputError(f"cannot write to {root}: {exc.strerror or exc}")
