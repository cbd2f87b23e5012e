"""Simulator outputs: trajectory CSV, H.264 camera video (PyAV), ground-truth mask PNGs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import astuple
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np

from vpcli.closing import ClosedOnExit
from vpcli.core.records import ImageU8
from vpcli.csv_text import CsvTable, field_names, fixed
from vpcli.errors import OutputError
from vpcli.files import PartFileWriter, part_path, write_text_atomic
from vpcli.run_folder import MASK_INDEX_NAME
from vpcli.sim.loop import StepRecord

TRAJECTORY_TABLE = CsvTable.of(
    field_names(StepRecord),
    {
        "time_s": fixed(3),
        "x_m": fixed(5),
        "y_m": fixed(5),
        **dict.fromkeys(("heading_rad", "translation_m", "rotation_rad", "theta_rad"), fixed(6)),
        "clearance_m": fixed(4),
    },
)
"""trajectory.csv: fixed decimals per column, so byte-identical per seed."""

MASK_INDEX_TABLE = CsvTable.of(("frame_index", "timestamp_ns", "file"))
"""masks/index.csv: which mask file belongs to which frame and time."""


def trajectory_csv(records: Sequence[StepRecord]) -> str:
    """Return the trajectory as CSV text."""
    return TRAJECTORY_TABLE.text(astuple(r) for r in records)


def write_image(path: Path, image: np.ndarray) -> None:
    """Write a PNG, translating failures."""
    try:
        ok = cv2.imwrite(str(path), image)
    except cv2.error as exc:
        raise OutputError(f"cannot write {path}: {exc}") from None
    if not ok:
        raise OutputError(f"cannot write {path}")


class VideoWriter(PartFileWriter):
    """Writes gray frames as H.264 (libx264, yuv420p) mp4 with pts = frame index * dt.

    The file is ``<path>.part`` until ``close`` has written its index.
    """

    def __init__(self, path: Path, *, dt_s: float, crf: int = 21) -> None:
        self.path = path
        self.dt_s = dt_s
        self.crf = crf
        self._container: Any = None
        self._stream: Any = None
        self.frames = 0
        # the usual 90 kHz video clock: exact for dt in whole milliseconds and for 1/30 s
        self._time_base = Fraction(1, 90000)

    def __enter__(self) -> VideoWriter:
        """Open the container."""
        try:
            self._container = av.open(str(part_path(self.path)), mode="w", format="mp4")
        except (OSError, av.FFmpegError) as exc:
            raise OutputError(f"cannot write {self.path}: {exc}") from None
        return self

    def write(self, image: ImageU8, frame_index: int) -> None:
        """Encode one gray frame shown at ``frame_index * dt``."""
        assert self._container is not None
        if self._stream is None:
            h, w = image.shape
            rate = Fraction(round(1.0 / self.dt_s * 1000), 1000).limit_denominator(10000)
            stream = self._container.add_stream("libx264", rate=rate)
            stream.width = w - (w % 2)
            stream.height = h - (h % 2)
            stream.pix_fmt = "yuv420p"
            stream.time_base = self._time_base
            stream.options = {"crf": str(self.crf), "preset": "medium", "threads": "1"}
            stream.codec_context.time_base = self._time_base
            self._stream = stream
        img = image[: self._stream.height, : self._stream.width]
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="gray")
        frame.pts = round(frame_index * self.dt_s * 90000)
        frame.time_base = self._time_base
        try:
            for packet in self._stream.encode(frame):
                self._container.mux(packet)
        except av.FFmpegError as exc:
            raise OutputError(f"cannot write {self.path}: {exc}") from None
        self.frames += 1

    def _complete(self) -> bool:
        """Flush the encoder and close the container."""
        if self._container is None:
            return False
        container, self._container = self._container, None
        try:
            if self._stream is not None:
                for packet in self._stream.encode(None):
                    container.mux(packet)
            container.close()
        except av.FFmpegError as exc:
            raise OutputError(f"cannot write {self.path}: {exc}") from exc
        return True


class MaskWriter(ClosedOnExit):
    """Writes ground-truth masks as ``masks/<frame index:06d>.png`` plus ``index.csv``."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self._rows: list[tuple[int, int, str]] = []

    def __enter__(self) -> MaskWriter:
        """Create the folder."""
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError.cannot_write(self.folder, exc) from None
        return self

    def write(self, mask: ImageU8, frame_index: int, timestamp_ns: int) -> None:
        """Write one mask (255 floor, 0 not floor)."""
        name = f"{frame_index:06d}.png"
        write_image(self.folder / name, mask)
        self._rows.append((frame_index, timestamp_ns, name))

    def close(self) -> None:
        """Write the index."""
        write_text_atomic(self.folder / MASK_INDEX_NAME, MASK_INDEX_TABLE.text(self._rows))
