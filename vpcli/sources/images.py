"""Image folders and globs: frames sorted by name, timed by a frame rate or a table of times."""

from __future__ import annotations

import glob
import itertools
import logging
import re
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from vpcli.closing import ClosedOnExit
from vpcli.errors import DecodeError, InputError
from vpcli.headers import check_image
from vpcli.limits import DEFAULT_LIMITS, LimitsParams
from vpcli.sources.base import Frame, FramePicker, Pick, SourceStats, check_fps
from vpcli.sources.image_messages import Scale16, declared_bits
from vpcli.sources.timestamps import TimeTable, read_time_table

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")


def natural_key(path: Path) -> tuple[object, ...]:
    """Sort key that orders frame2 before frame10."""
    parts = re.split(r"(\d+)", path.name)
    return tuple(int(p) if p.isdigit() else p.lower() for p in parts)


def is_glob(path: Path) -> bool:
    """True when a path is a glob pattern: it has ``*``, ``?`` or ``[`` and does not exist.

    A path that exists is a path (``clip[1].mp4``, a folder ``run[2]``), only then a glob.
    """
    return any(ch in str(path) for ch in "*?[") and not path.exists()


def list_images(path: Path | list[Path]) -> list[Path]:
    """Return the image files of a folder, a glob, a single image or a list of files,
    in natural name order."""
    if isinstance(path, list):
        files = list(path)
        images = [p for p in files if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
        if len(images) < len(files):
            other = next(p for p in files if p not in images)
            raise InputError(f"{other} is not an image file ({', '.join(IMAGE_SUFFIXES)})")
        return sorted(images, key=natural_key)
    text = str(path)
    if is_glob(path):
        files = [Path(p) for p in glob.glob(text)]  # noqa: PTH207 - patterns may span folders
        where = f"the pattern {text!r}"
    elif path.is_dir():
        files = list(path.iterdir())
        where = f"the folder {path}"
    elif path.is_file():
        files = [path]
        where = str(path)
    else:
        raise InputError(f"input not found: {path}")
    images = [p for p in files if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    if not images:
        raise InputError(f"no images in {where} (looked for {', '.join(IMAGE_SUFFIXES)})")
    return sorted(images, key=natural_key)


def _numbers(files: list[Path]) -> dict[int, Path] | None:
    """Return the images by the last number in their file names, or None if not unique."""
    by_number: dict[int, Path] = {}
    for file in files:
        groups = re.findall(r"\d+", file.stem)
        if not groups or int(groups[-1]) in by_number:
            return None
        by_number[int(groups[-1])] = file
    return by_number


def _listing(files: list[Path], limit: int = 5) -> str:
    """Return up to ``limit`` file names and how many more."""
    names = ", ".join(f.name for f in files[:limit])
    return names + (f" and {len(files) - limit} more" if len(files) > limit else "")


def timed_files(files: list[Path], table: TimeTable) -> list[tuple[Path, int]]:
    """Return the images with their times from the table, in time order.

    A row's frame is a number (the number in a file name; the position in name order when the
    names carry no unique numbers) or a file name; a table without a frame column gives the
    times of frames 0, 1, 2, ... Every image needs a time: the missing ones are named.
    """
    by_number = _numbers(files)
    by_name = {f.name: f for f in files} | {f.stem: f for f in files}
    times: dict[Path, int] = {}
    refs = table.frames if table.frames is not None else [str(i) for i in range(len(table))]
    for ref, t in zip(refs, table.times_ns, strict=True):
        if ref.isdigit():
            n = int(ref)
            file = by_number.get(n) if by_number is not None else None
            if by_number is None and n < len(files):
                file = files[n]
        else:
            name = ref.replace("\\", "/").rsplit("/", 1)[-1]
            file = by_name.get(name) or by_name.get(Path(name).stem)
        if file is None:
            continue  # a row for an image that is not among the inputs
        if file in times:
            raise InputError(f"{table.path} gives two times for {file.name}")
        times[file] = t
    missing = [f for f in files if f not in times]
    if missing:
        raise InputError(
            f"{table.path} has no time for {len(missing)} of {len(files)} images: "
            f"{_listing(missing)}"
        )
    ordered = sorted(files, key=lambda f: times[f])
    for a, b in itertools.pairwise(ordered):
        if times[a] == times[b]:
            raise InputError(f"{table.path} gives {a.name} and {b.name} the same time")
    return [(f, times[f]) for f in ordered]


class ImageFolderSource(ClosedOnExit):
    """Frames from image files; frame i has timestamp i / fps, or its time from a table."""

    def __init__(
        self,
        path: Path | list[Path],
        *,
        fps: float,
        strict: bool = False,
        timestamps: Path | None = None,
        limits: LimitsParams = DEFAULT_LIMITS,
    ) -> None:
        check_fps(fps)
        self.path = path
        if isinstance(path, list):  # files the shell expanded from a glob
            self.name = path[0].parent.name or "frames"
        elif is_glob(path):
            self.name = path.parent.name or "frames"
        else:
            self.name = path.stem if path.is_file() else (path.name or "frames")
        self.fps = fps
        self.strict = strict
        self.timestamps = timestamps
        self.limits = limits
        self.stats = SourceStats()
        self._files: list[Path] = []
        self._times_ns: list[int] = []
        self._scale16 = Scale16()
        self._multipage: list[str] = []

    def __enter__(self) -> ImageFolderSource:
        """List the image files and give each its time."""
        files = list_images(self.path)
        if self.timestamps is None:
            self._files = files
            self._times_ns = [round(i * 1e9 / self.fps) for i in range(len(files))]
            return self
        timed = timed_files(files, read_time_table(self.timestamps))
        self._files = [f for f, _ in timed]
        self._times_ns = [t for _, t in timed]
        return self

    def close(self) -> None:
        """Nothing to release: the files are read one at a time."""

    def estimated_frames(self) -> int | None:
        """Return the number of image files."""
        return len(self._files)

    def __iter__(self) -> Iterator[Frame]:
        """Yield every frame; unreadable files are skipped and counted with their reason."""
        return self.frames(FramePicker())

    def frames(self, picker: FramePicker) -> Iterator[Frame]:
        """Yield the frames the picker keeps; the files it drops are not read."""
        for index, (file, timestamp_ns) in enumerate(zip(self._files, self._times_ns, strict=True)):
            pick = picker.decide(timestamp_ns)
            if pick is Pick.STOP:
                return
            if pick is Pick.SKIP:
                continue
            try:
                image = self._read(file)
            except DecodeError as exc:
                if self.strict:
                    raise
                self.stats.skipped(file.name, str(exc).removeprefix(f"{file}: "))
                log.debug("skipping unreadable image %s: %s", file, exc)
                continue
            if picker.decoded(timestamp_ns):
                yield Frame(index=index, timestamp_ns=timestamp_ns, image=image)
        self._finish()

    def _finish(self) -> None:
        """Add the warnings of the whole folder: multi-page TIFFs, 16-bit scale changes."""
        if self._multipage:
            self.stats.warnings.append(
                f"{len(self._multipage)} multi-page TIFF files (first: {self._multipage[0]}): "
                "only their first page is read; give each frame its own file"
            )
        if self._scale16.changes:
            self.stats.warnings.append(
                f"the 16-bit to 8-bit scaling grew {self._scale16.changes} times (brighter "
                "frames later in the folder); the frame pairs across each change are less exact"
            )

    def _read(self, file: Path) -> np.ndarray:
        """Read one image file as gray uint8 (8-bit as is, 16-bit scaled, see Scale16);
        its header is checked against the budgets first."""
        try:
            data = np.fromfile(file, dtype=np.uint8)
        except OSError as exc:
            raise DecodeError(f"cannot read {file}: {exc}") from None
        if data.size == 0:
            raise DecodeError(f"{file} is empty")
        check_image(data, str(file), self.limits)
        # gray at the stored depth: 16-bit files keep their low byte; colour is turned to
        # gray and EXIF orientation applied by the decoder, as for 8-bit files
        image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH)
        if image is None:
            raise DecodeError(f"{file}: not an image OpenCV can decode")
        if file.suffix.lower() in (".tif", ".tiff") and _tiff_pages(data) > 1:
            self._multipage.append(file.name)
        return to_gray(image, self._scale16, declared_bits(data), where=str(file))


def to_gray(image: np.ndarray, scale16: Scale16, bits: int | None, *, where: str) -> np.ndarray:
    """Return a decoded image (gray, BGR or BGRA; 8 or 16 bits) as gray uint8."""
    if image.dtype not in (np.uint8, np.uint16):
        raise DecodeError(
            f"{where}: {image.dtype} samples are not supported (8- or 16-bit integer images)"
        )
    if image.ndim == 3:
        channels = image.shape[2]
        if channels == 1:
            image = image[..., 0]
        else:
            code = cv2.COLOR_BGRA2GRAY if channels == 4 else cv2.COLOR_BGR2GRAY
            image = cv2.cvtColor(image[..., :4] if channels >= 4 else image[..., :3], code)
    if image.dtype == np.uint16:
        image = scale16.apply(image, bits)
    return np.ascontiguousarray(image)


def _tiff_pages(data: np.ndarray) -> int:
    """Return 1 or 2: whether a TIFF holds more than one page (from its IFD chain)."""
    raw = data.tobytes() if data.size < 1 << 16 else data[: 1 << 16].tobytes()
    order = {b"II": "little", b"MM": "big"}.get(raw[:2])
    if order is None or int.from_bytes(raw[2:4], order) != 42:  # type: ignore[arg-type]
        return 1
    first = int.from_bytes(raw[4:8], order)  # type: ignore[arg-type]
    if first + 2 > data.size:
        return 1
    entries = int.from_bytes(data[first : first + 2].tobytes(), order)  # type: ignore[arg-type]
    at = first + 2 + 12 * entries
    if at + 4 > data.size:
        return 1
    following = int.from_bytes(data[at : at + 4].tobytes(), order)  # type: ignore[arg-type]
    return 2 if 0 < following < data.size else 1
