"""Video files of any container and codec FFmpeg decodes, read with PyAV."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np
import numpy.typing as npt

from vpcli.closing import ClosedOnExit
from vpcli.errors import DecodeError, InputError, UsageError
from vpcli.headers import read_header
from vpcli.limits import DEFAULT_LIMITS, LimitsParams
from vpcli.sources.base import Frame, FramePicker, Pick, SourceStats, check_timestamp

log = logging.getLogger(__name__)

MAX_CONSECUTIVE_ERRORS = 50

_EINVAL = 22
"""FFmpeg's error when a frame is over the codec context's ``max_pixels``."""

_decoder_threads = 0
"""Decoder threads per video (0: FFmpeg's choice, one per core); see set_decoder_threads."""


def set_decoder_threads(count: int) -> None:
    """Set the decoder threads of videos opened from now on (0: one per core)."""
    global _decoder_threads
    _decoder_threads = max(0, int(count))


MAX_UNSTAMPED_LEAD = 64
"""Most frames without a timestamp held back at the start, waiting for the first stamp."""


def video_streams(container: Any) -> list[Any]:
    """The video streams of a container that hold a video (not a cover picture)."""
    attached = int(av.stream.Disposition.attached_pic)
    return [s for s in container.streams.video if not int(s.disposition) & attached]


def choose_stream(streams: list[Any], wanted: int | None, path: Path) -> Any:
    """Return the video stream to analyse: the one asked for, or the only one."""
    listing = "; ".join(describe_stream(i, s) for i, s in enumerate(streams))
    if wanted is None:
        if len(streams) > 1:
            raise UsageError(
                f"{path.name} has {len(streams)} video streams; choose one with --stream: {listing}"
            )
        return streams[0]
    if not 0 <= wanted < len(streams):
        raise UsageError(f"--stream {wanted} is not in {path.name}; video streams: {listing}")
    return streams[wanted]


def describe_stream(number: int, stream: Any) -> str:
    """Return '0: h264 1920x1080 30 fps' for messages and ``vpcli info``."""
    ctx = stream.codec_context
    rate = stream.average_rate or stream.guessed_rate
    fps = f" {float(rate):.3g} fps" if rate else ""
    name = ctx.name if ctx is not None else "unknown codec"
    size = f" {ctx.width}x{ctx.height}" if ctx is not None else ""
    return f"{number}: {name}{size}{fps}"


def open_container(path: Path) -> Any:
    """Open a video file with PyAV, or raise InputError saying why it cannot be read."""
    if not path.is_file():
        raise InputError(f"input not found: {path}")
    if path.stat().st_size == 0:
        raise InputError(f"{path} is empty")
    try:
        return av.open(str(path), mode="r")
    except (av.FFmpegError, OSError, UnicodeDecodeError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise InputError(
            f"{path} is not a video FFmpeg can read ({reason}); "
            "if it was cut short, only files with the index at the front (faststart) "
            "can be read up to the cut"
        ) from None


def describe_video(path: Path) -> dict[str, Any]:
    """Describe a video file: container, codec, size, frames, rate, duration, rotation.

    The top-level keys describe the first video stream; ``video_streams`` lists them all
    (numbered as ``analyze --stream`` takes them), with the display rotation of each.
    """
    with open_container(path) as container:
        streams = video_streams(container)
        if not streams:
            raise InputError(f"{path} has no video stream")
        described = [_stream_info(container, i, s) for i, s in enumerate(streams)]
        stream = streams[0]
        frames = int(stream.frames or 0)
        if frames == 0:
            try:
                container.seek(0)
                frames = sum(1 for p in container.demux(stream) if p.size)
            except (av.FFmpegError, OSError, ValueError):
                frames = 0
        first = described[0]
        return {
            "path": str(path),
            "kind": "video",
            "container": container.format.name,
            "codec": first["codec"],
            "width": first["width"],
            "height": first["height"],
            "frame_count": frames or None,
            "fps": first["fps"],
            "duration_s": first["duration_s"],
            "rotation_deg": first["rotation_deg"],
            "video_streams": described,
        }


def _stream_info(container: Any, number: int, stream: Any) -> dict[str, Any]:
    """Describe one video stream: codec, size, rate, duration and display rotation."""
    rate = stream.average_rate or stream.guessed_rate
    if stream.duration is not None and stream.time_base is not None:
        duration: float | None = float(stream.duration * stream.time_base)
    elif container.duration is not None:
        duration = container.duration / 1e6
    else:
        duration = None
    rotation: int | None = None
    try:
        container.seek(0)
        for frame in container.decode(stream):
            rotation = round(float(frame.rotation or 0))
            break
    except (av.FFmpegError, OSError, ValueError, AttributeError, TypeError):
        rotation = None
    ctx = stream.codec_context
    return {
        "stream": number,
        "codec": ctx.name if ctx is not None else None,
        "width": ctx.width if ctx is not None else None,
        "height": ctx.height if ctx is not None else None,
        "fps": None if not rate else round(float(rate), 3),
        "duration_s": None if duration is None else round(duration, 3),
        "rotation_deg": rotation,
    }


def rotate(image: npt.NDArray[np.uint8], rotation_deg: float) -> npt.NDArray[np.uint8]:
    """Return the image turned counterclockwise by a multiple of 90 degrees."""
    quarter = round(rotation_deg / 90.0) % 4
    if quarter == 0:
        return image
    return np.ascontiguousarray(np.rot90(image, quarter))


class VideoSource(ClosedOnExit):
    """Frames of one video stream, gray and upright, with their presentation timestamps.

    The frames are turned as the file's display matrix says (the rotation a phone records),
    unless ``rotation`` is False. Frames without a timestamp get one from the frame rate;
    when the first frames' times are negative, every time is counted from the first frame.
    """

    def __init__(
        self,
        path: Path,
        *,
        strict: bool = False,
        stream: int | None = None,
        rotation: bool = True,
        limits: LimitsParams = DEFAULT_LIMITS,
    ) -> None:
        self.path = path
        self.name = path.stem
        self.strict = strict
        self.limits = limits
        self.stats = SourceStats()
        self.stream_number = stream
        self.rotation = rotation
        self._container: Any = None
        self._stream: Any = None

    def __enter__(self) -> VideoSource:
        """Open the container and check it holds a video stream."""
        self._container = open_container(self.path)
        streams = video_streams(self._container)
        if not streams:
            self._container.close()
            raise InputError(f"{self.path} has no video stream")
        try:
            stream = choose_stream(streams, self.stream_number, self.path)
        except UsageError:
            self._container.close()
            raise
        self._stream = stream
        if stream.codec_context is None:
            self._container.close()
            raise InputError(f"{self.path}: its video stream has no codec FFmpeg can decode")
        try:
            self.limits.check_frame(
                stream.codec_context.width or 1, stream.codec_context.height or 1, str(self.path)
            )
        except DecodeError:
            self._container.close()
            raise
        # FFmpeg checks every frame's size against max_pixels before it allocates the frame,
        # so a stream that switches to huge frames mid-way is refused frame by frame.
        stream.codec_context.options = {
            **dict(stream.codec_context.options),
            "max_pixels": str(self.limits.max_frame_pixels),
        }
        stream.thread_type = "AUTO"
        stream.thread_count = _decoder_threads
        return self

    def close(self) -> None:
        """Close the container."""
        if self._container is not None:
            self._container.close()
            self._container = None
            self._stream = None

    def estimated_frames(self) -> int | None:
        """Return the stream's frame count, from its header or duration."""
        if self._container is None:
            return None
        stream = self._stream
        if stream.frames:
            return int(stream.frames)
        rate = stream.average_rate
        if stream.duration and stream.time_base and rate:
            return int(float(stream.duration * stream.time_base) * float(rate))
        if self._container.duration and rate:
            return int(self._container.duration / 1e6 * float(rate))
        return None

    def __iter__(self) -> Iterator[Frame]:
        """Yield every frame, gray; undecodable packets are skipped and counted."""
        return self.frames(FramePicker())

    def frames(self, picker: FramePicker) -> Iterator[Frame]:
        """Yield the frames the picker keeps; undecodable packets are skipped and counted.

        Every packet is decoded (the codec needs them), but a frame the picker drops is not
        converted to gray nor turned upright.
        """
        if self._container is None:
            raise RuntimeError("VideoSource used outside its context")
        stream = self._stream
        time_base: Fraction = stream.time_base or Fraction(1, 90000)
        rate = stream.average_rate or stream.guessed_rate or Fraction(30)
        clock = _FrameClock(interval_ns=round(1_000_000_000 / rate))
        index = 0
        consecutive = 0
        last_ns: int | None = None
        gray = GrayConverter()
        turned: set[int] = set()
        held: list[tuple[int, npt.NDArray[np.uint8]]] = []
        for packet in self._packets(stream, time_base):
            try:
                frames = packet.decode()
            except (av.FFmpegError, ValueError) as exc:
                reason = self._decode_failure(packet, exc)
                self._undecodable(f"packet at {_packet_time(packet, time_base)}", reason)
                consecutive += 1
                if consecutive > MAX_CONSECUTIVE_ERRORS:
                    raise InputError(
                        f"{self.path}: more than {MAX_CONSECUTIVE_ERRORS} undecodable packets "
                        f"in a row; the file is damaged or not a video (last: {reason})"
                    ) from None
                continue
            consecutive = 0
            for vframe in frames:
                try:
                    self.limits.check_frame(vframe.width, vframe.height, "frame")
                except DecodeError as exc:
                    when = "unknown time" if vframe.pts is None else f"{vframe.time:.3f} s"
                    self._undecodable(f"frame at {when}", str(exc).removeprefix("frame: "))
                    index += 1
                    continue
                pts_ns = (
                    None if vframe.pts is None else round(vframe.pts * time_base * 1_000_000_000)
                )
                if pts_ns is None and not clock.started and len(held) < MAX_UNSTAMPED_LEAD:
                    held.append((index, self._upright(gray(vframe), vframe, turned)))
                    index += 1  # times come once the first stamp is known
                    continue
                for i, img, ts in clock.place(held, pts_ns):
                    if last_ns is not None and ts <= last_ns:
                        self._out_of_order(ts, last_ns)
                        continue
                    last_ns = ts
                    pick = picker.decide(ts)
                    if pick is Pick.STOP:
                        return
                    if pick is Pick.DECODE and picker.decoded(ts):
                        yield Frame(index=i, timestamp_ns=ts, image=img)
                held = []
                ts_ns = clock.time(pts_ns)
                try:
                    check_timestamp(ts_ns, "frame")
                except DecodeError as exc:
                    self._undecodable(f"frame {index}", str(exc).removeprefix("frame: "))
                    index += 1
                    continue
                if last_ns is not None and ts_ns <= last_ns:
                    self._out_of_order(ts_ns, last_ns)
                    index += 1
                    continue
                last_ns = ts_ns
                pick = picker.decide(ts_ns)
                if pick is Pick.STOP:
                    return
                if pick is Pick.SKIP:
                    self._rotation(vframe, turned)  # for the warnings, as if converted
                else:
                    image = self._upright(gray(vframe), vframe, turned)
                    if picker.decoded(ts_ns):
                        yield Frame(index=index, timestamp_ns=ts_ns, image=image)
                index += 1
        for i, img, ts in clock.place(held, None):  # a stream without any stamp
            pick = picker.decide(ts)
            if pick is Pick.STOP:
                return
            if pick is Pick.DECODE and picker.decoded(ts):
                yield Frame(index=i, timestamp_ns=ts, image=img)
        self._finish(index, clock, turned)

    def _out_of_order(self, ts_ns: int, last_ns: int) -> None:
        """Count a frame whose time is not after the previous one."""
        if ts_ns == last_ns:
            self.stats.duplicates += 1
        else:
            self.stats.out_of_order += 1

    @staticmethod
    def _rotation(vframe: Any, turned: set[int]) -> float:
        """Return a frame's display rotation in degrees (0 when none); note it in ``turned``."""
        try:
            rotation = float(vframe.rotation or 0)
        except (AttributeError, TypeError, ValueError):
            return 0.0
        if rotation != 0:
            turned.add(round(rotation))
        return rotation

    def _upright(
        self, image: npt.NDArray[np.uint8], vframe: Any, turned: set[int]
    ) -> npt.NDArray[np.uint8]:
        """Turn a frame upright as its display matrix says (unless rotation is off)."""
        rotation = self._rotation(vframe, turned)
        if rotation == 0:
            return image
        if not self.rotation or abs(rotation / 90.0 - round(rotation / 90.0)) > 1e-3:
            return image
        return rotate(image, rotation)

    def _finish(self, index: int, clock: _FrameClock, turned: set[int]) -> None:
        """Add the stream's warnings: rotation, invented stamps, a truncated file."""
        for rotation in sorted(turned):
            if not self.rotation:
                self.stats.warnings.append(
                    f"{self.path.name}: frames analysed as stored, not turned by the "
                    f"{rotation} degrees its display matrix says (--ignore-rotation)"
                )
            elif rotation % 90:
                self.stats.warnings.append(
                    f"{self.path.name}: a display rotation of {rotation} degrees is not a "
                    "multiple of 90; frames analysed as stored"
                )
        if clock.invented:
            self.stats.warnings.append(
                f"{self.path.name}: {clock.invented} frames had no timestamp; their times "
                "were placed from the frame rate"
            )
        if clock.offset_ns:
            self.stats.warnings.append(
                f"{self.path.name}: the first frames have negative timestamps; times are "
                f"counted from the first frame ({clock.offset_ns / 1e9:+.3f} s)"
            )
        declared = int(self._stream.frames or 0)
        if declared and index < declared:
            message = (
                f"{self.path.name}: the header declares {declared} frames but only {index} "
                "could be decoded; the file looks truncated"
            )
            if self.strict:
                raise DecodeError(message)
            self.stats.warnings.append(message)

    def _packets(self, stream: Any, time_base: Fraction) -> Iterator[Any]:
        """Yield the stream's packets; a demuxer error ends the stream with a warning."""
        last = "the start"
        packets = self._container.demux(stream)
        while True:
            try:
                packet = next(packets)
            except StopIteration:
                return
            except (av.FFmpegError, ValueError, OSError) as exc:
                reason = getattr(exc, "strerror", None) or str(exc)
                if self.strict:
                    raise DecodeError(f"{self.path}: cannot read past {last}: {reason}") from None
                self.stats.warnings.append(
                    f"{self.path.name}: the file ends in damaged data after {last} ({reason}); "
                    "analysed up to there"
                )
                return
            if packet.pts is not None:
                last = _packet_time(packet, time_base)
            yield packet

    def _decode_failure(self, packet: Any, exc: Exception) -> str:
        """Say why a packet could not be decoded (a refused frame size when it was that)."""
        reason = str(getattr(exc, "strerror", None) or exc)
        try:  # intra-frame codecs (MJPEG, PNG, ...) carry an image header in every packet
            header = read_header(bytes(packet), "packet")
            self.limits.check_frame(header.width, header.height, "packet")
        except DecodeError as size_exc:
            if "budget" in str(size_exc):
                return str(size_exc).removeprefix("packet: ")
        if getattr(exc, "errno", None) != _EINVAL:
            return reason
        return (
            f"{reason}; FFmpeg gives this error for frames over limits.max_frame_pixels = "
            f"{self.limits.max_frame_pixels}"
        )

    def _undecodable(self, what: str, reason: str) -> None:
        """Count an undecodable packet or frame with its reason, or raise in strict mode."""
        if self.strict:
            raise DecodeError(f"{self.path}: cannot decode {what}: {reason}")
        self.stats.skipped(what, reason)
        log.debug("skipping undecodable %s: %s", what, reason)


class _FrameClock:
    """Frame times in ns: the stream's stamps, shifted to start at 0 or later when negative;
    frames without a stamp are placed one frame interval after (or before) their neighbour."""

    def __init__(self, interval_ns: int) -> None:
        self.interval_ns = max(1, interval_ns)
        self.offset_ns = 0
        self.started = False
        self.invented = 0
        self._last: int | None = None

    def time(self, pts_ns: int | None) -> int:
        """Return the time of the next frame, from its stamp (or None)."""
        if pts_ns is None:
            self.invented += 1
            base = self._last + self.interval_ns if self._last is not None else 0
            self._last = base
            self.started = True
            return base
        if not self.started:
            self.started = True
            self.offset_ns = max(0, -pts_ns)
        self._last = pts_ns + self.offset_ns
        return self._last

    def place(
        self, held: list[tuple[int, npt.NDArray[np.uint8]]], pts_ns: int | None
    ) -> list[tuple[int, npt.NDArray[np.uint8], int]]:
        """Give frames held without a stamp their times, before the first stamp ``pts_ns``."""
        if not held:
            return []
        self.invented += len(held)
        n = len(held)
        if pts_ns is None:  # no stamp at all: from the frame rate, from 0
            self.started = True
            times = [k * self.interval_ns for k in range(n)]
            self._last = times[-1]
        else:
            first = pts_ns - n * self.interval_ns
            self.started = True
            self.offset_ns = max(0, -first)
            times = [first + k * self.interval_ns + self.offset_ns for k in range(n)]
            self._last = times[-1]
        return [(i, img, t) for (i, img), t in zip(held, times, strict=True)]


_LUMA_FIRST_FORMATS = frozenset(
    {"yuv420p", "yuvj420p", "yuv422p", "yuvj422p", "yuv444p", "yuvj444p"}
)
"""8-bit planar YUV formats: FFmpeg's gray conversion of them is a function of luma alone."""


class GrayConverter:
    """Converts decoded frames to gray exactly as ``to_ndarray(format="gray")`` does, faster.

    For 8-bit planar YUV, FFmpeg's conversion maps each luma value through a fixed range
    conversion. The table of that mapping is measured once per format, size and colour
    range, by converting a frame that holds every value at many columns; frames are then
    converted with the table (several times faster). When the measured mapping is not a
    function of luma alone, or for other formats, frames go through FFmpeg as before.
    """

    def __init__(self) -> None:
        self._tables: dict[tuple[Any, ...], npt.NDArray[np.uint8] | None] = {}

    def __call__(self, frame: Any) -> npt.NDArray[np.uint8]:
        """Return the gray image of a decoded video frame, (H, W) uint8."""
        name = frame.format.name
        if name not in _LUMA_FIRST_FORMATS:
            return np.asarray(frame.to_ndarray(format="gray"), np.uint8)
        key = (name, frame.width, frame.height, frame.color_range, frame.colorspace)
        if key not in self._tables:
            self._tables[key] = _luma_table(name, frame)
        table = self._tables[key]
        if table is None:
            return np.asarray(frame.to_ndarray(format="gray"), np.uint8)
        plane = frame.planes[0]
        luma = np.frombuffer(plane, np.uint8).reshape(-1, plane.line_size)
        return np.asarray(cv2.LUT(luma[: frame.height, : frame.width], table), np.uint8)


def _luma_table(name: str, like: Any) -> npt.NDArray[np.uint8] | None:
    """Return FFmpeg's luma-to-gray table for frames like ``like``; None if it is not one."""
    w, h = like.width, like.height
    rows = np.arange(h, dtype=np.int64)[:, None]
    cols = np.arange(w, dtype=np.int64)[None, :]
    values = ((rows * 97 + cols) % 256).astype(np.uint8)  # every value, at shifting columns
    try:
        probe = av.VideoFrame(w, h, name)
        probe.color_range = like.color_range
        probe.colorspace = like.colorspace
        plane = probe.planes[0]
        buffer = np.zeros((plane.buffer_size // plane.line_size, plane.line_size), np.uint8)
        buffer[:h, :w] = values
        plane.update(buffer.tobytes())
        out = np.asarray(probe.to_ndarray(format="gray"), np.uint8)
    except (av.FFmpegError, ValueError, TypeError, AttributeError):
        return None
    table = np.zeros(256, np.uint8)
    table[values.ravel()] = out.ravel()
    if len(np.unique(values)) != 256 or not np.array_equal(table[values], out):
        return None
    return table


def _packet_time(packet: Any, time_base: Fraction) -> str:
    """Return a packet's time as text for messages."""
    if packet.pts is None:
        return "unknown time"
    return f"{float(packet.pts * time_base):.3f} s"
