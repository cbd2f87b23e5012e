"""Planning a batch: expanding INPUT arguments and lists into inputs, naming their run folders."""

from __future__ import annotations

import glob
import hashlib
import json
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from vpcli import __version__
from vpcli.config import PipelineParams
from vpcli.errors import InputError, UsageError
from vpcli.run_folder import BATCH_CSV_NAME, BATCH_JSON_NAME
from vpcli.sources import MCAP_SUFFIXES, FrameSelection, SourceOptions, rosbag2_parts
from vpcli.sources.calibration import Calibration

if TYPE_CHECKING:
    from vpcli.analysis import OutputOptions
from vpcli.sources.images import IMAGE_SUFFIXES, natural_key

VIDEO_SUFFIXES = (
    ".mp4", ".m4v", ".mov", ".mkv", ".webm", ".avi", ".mpg", ".mpeg", ".ts", ".mts",
    ".flv", ".wmv", ".3gp", ".h264", ".264", ".hevc", ".h265",
)  # fmt: skip
"""File suffixes taken as videos when a folder of inputs is expanded."""

RESERVED_NAMES = frozenset({BATCH_CSV_NAME, BATCH_JSON_NAME, "", ".", ".."})


@dataclass(frozen=True)
class BatchInput:
    """One input of a batch: what ``vpcli analyze`` would be given, and its default name."""

    label: str
    path: Path
    stem: str


@dataclass(frozen=True)
class RunSettings:
    """Everything but the input that decides a run's outputs; the same for every input."""

    params: PipelineParams
    selection: FrameSelection
    source: SourceOptions
    layers: bool
    rrd: bool
    camera: Calibration | None = None
    outputs: OutputOptions | None = None

    def key(self) -> str:
        """Return a digest of the settings (and vpcli's version) for the resume check."""
        data = {
            "vpcli": __version__,
            "params": self.params.to_dict(),
            "selection": asdict(self.selection),
            "source": asdict(self.source),
            "layers": self.layers,
            "rrd": self.rrd,
            "camera": None if self.camera is None else asdict(self.camera),
            "timestamps_file": _stat(self.source.timestamps),
            "outputs": None if self.outputs is None else asdict(self.outputs),
        }
        text = json.dumps(data, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()


def _stat(path: Path | None) -> list[int] | None:
    """Return a file's size and modification time (None without a file)."""
    if path is None:
        return None
    try:
        st = path.stat()
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns]


@dataclass(frozen=True)
class Task:
    """One run of a batch: the input, its run folder and the input's fingerprint."""

    input: BatchInput
    run: str
    folder: Path
    fingerprint: str


def has_glob(text: str) -> bool:
    """Return True when a path holds glob characters."""
    return any(ch in text for ch in "*?[")


def is_image_file(path: Path) -> bool:
    """Return True for a file with an image suffix."""
    return path.suffix.lower() in IMAGE_SUFFIXES and path.is_file()


def holds_images(folder: Path) -> bool:
    """Return True when a folder holds image files directly (an image-folder input)."""
    try:
        return any(is_image_file(p) for p in folder.iterdir())
    except OSError:
        return False


def folder_name(path: Path) -> str:
    """Return the name analyze gives a folder input."""
    return path.name or path.absolute().name or "frames"


def _one(path: Path, label: str) -> BatchInput:
    """Return the input for an existing path as analyze would name it."""
    stem = folder_name(path) if path.is_dir() else path.stem
    return BatchInput(label=label, path=path, stem=stem)


def _folder_of_inputs(folder: Path) -> list[BatchInput]:
    """Return the inputs directly inside a folder that is no input itself."""
    found = []
    for entry in sorted(folder.iterdir(), key=natural_key):
        is_input_folder = entry.is_dir() and bool(rosbag2_parts(entry) or holds_images(entry))
        is_input_file = entry.is_file() and entry.suffix.lower() in (
            *VIDEO_SUFFIXES,
            *MCAP_SUFFIXES,
        )
        if is_input_folder or is_input_file:
            found.append(_one(entry, str(entry)))
    if not found:
        raise InputError(
            f"no inputs in the folder {folder} (looked for videos, MCAP logs, "
            "image folders and rosbag2 folders)"
        )
    return found


def expand_argument(text: str, missing: list[str]) -> list[BatchInput]:
    """Return the inputs an INPUT argument names; a path or pattern that matches is missing."""
    path = Path(text)
    if has_glob(text) and not path.exists():
        matches = [Path(m) for m in sorted(glob.glob(text), key=lambda m: natural_key(Path(m)))]  # noqa: PTH207
        if not matches:
            missing.append(text)
            return []
        if all(is_image_file(m) for m in matches):  # a glob of frames: one image input
            return [BatchInput(label=text, path=path, stem=path.parent.name or "frames")]
        return [
            _one(m, str(m))
            for m in matches
            if not is_image_file(m) and (m.is_file() or rosbag2_parts(m) or holds_images(m))
        ]
    if not path.exists():
        missing.append(text)
        return []
    if path.is_dir() and not rosbag2_parts(path) and not holds_images(path):
        return _folder_of_inputs(path)
    return [_one(path, text)]


def read_list(path: Path) -> list[str]:
    """Return the inputs of a list file: one a line; blank lines and # comments are skipped."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise InputError(f"cannot read the input list {path}: {reason}") from None
    return [s.strip() for s in lines if s.strip() and not s.strip().startswith("#")]


def expand_inputs(arguments: Sequence[str], from_list: Path | None = None) -> list[BatchInput]:
    """Return every input, in order, each once; raise naming all the missing ones first."""
    texts = list(arguments) + (read_list(from_list) if from_list is not None else [])
    if not texts:
        raise UsageError("no input given: name videos, logs or folders, or use --from-list")
    missing: list[str] = []
    found: list[BatchInput] = []
    for text in texts:
        found.extend(expand_argument(text, missing))
    if missing:
        where = f" (from {from_list})" if from_list is not None else ""
        shown = ", ".join(missing[:10]) + (
            f" and {len(missing) - 10} more" if len(missing) > 10 else ""
        )
        noun = "input" if len(missing) == 1 else "inputs"
        raise InputError(f"{len(missing)} {noun} not found{where}: {shown}; nothing was run")
    unique: dict[str, BatchInput] = {}
    for item in found:
        unique.setdefault(str(item.path.absolute()), item)
    return list(unique.values())


def run_names(inputs: Sequence[BatchInput]) -> list[str]:
    """Return one unique run folder name per input: its stem, else parent_stem, else _2, _3."""
    counts = Counter(i.stem for i in inputs)
    taken = set(RESERVED_NAMES)
    names = []
    for item in inputs:
        base = item.stem if item.stem not in RESERVED_NAMES else "input"
        if counts[item.stem] > 1:
            where = item.path.parent if not has_glob(str(item.path)) else item.path.parent.parent
            parent = where.absolute().name
            base = f"{parent}_{base}" if parent else base
        name, k = base, 2
        while name in taken:
            name, k = f"{base}_{k}", k + 1
        taken.add(name)
        names.append(name)
    return names


def input_files(item: BatchInput) -> list[Path]:
    """Return the files an input is read from (for its fingerprint)."""
    path = item.path
    if has_glob(str(path)) and not path.exists():
        return sorted(Path(m) for m in glob.glob(str(path)) if Path(m).is_file())  # noqa: PTH207
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.is_file())
    return [path]


def input_bytes(item: BatchInput) -> int:
    """Return the size of an input's files in bytes (0 when unreadable): its cost, roughly."""
    try:
        return sum(f.stat().st_size for f in input_files(item))
    except OSError:
        return 0


def fingerprint(item: BatchInput) -> str:
    """Return a digest of the input's files: absolute path, size and modification time."""
    digest = hashlib.sha256()
    try:
        for file in input_files(item):
            st = file.stat()
            digest.update(f"{file.absolute()}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    except OSError:
        return "unreadable"
    return digest.hexdigest()


def plan_tasks(inputs: Sequence[BatchInput], out: Path) -> list[Task]:
    """Return the run of every input, in DIR/<name>."""
    return [
        Task(input=item, run=name, folder=out / name, fingerprint=fingerprint(item))
        for item, name in zip(inputs, run_names(inputs), strict=True)
    ]
