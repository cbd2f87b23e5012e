"""MCAP robot logs: ROS 2 and Foxglove image topics, one file or a split log read as one."""

from __future__ import annotations

import base64
import binascii
import heapq
import json
import logging
import struct
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import EndOfFile, McapError
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel, Header, Message, MessageIndex, Schema
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from vpcli.closing import ClosedOnExit
from vpcli.errors import DecodeError, InputError, UsageError
from vpcli.mcap_budget import BoundedFile, ChunkBudget, chunk_budget
from vpcli.sources import SourceOptions
from vpcli.sources.base import Frame, FramePicker, Pick, SourceStats, check_timestamp
from vpcli.sources.image_messages import Scale16, compressed_to_gray, raw_to_gray

log = logging.getLogger(__name__)

MAX_CONSECUTIVE_ERRORS = 50
"""More undecodable messages than this in a row end the run: the topic is not images."""

MAX_REASONS = 5
"""How many distinct reasons for undecodable messages are kept as warnings."""

REORDER_WINDOW = 32
"""Messages of an unindexed (or truncated) log are put in log-time order within a window
of this many messages of the topic (and at most REORDER_MAX_BYTES of their data); a
message later than that is skipped as out of order."""

REORDER_MAX_BYTES = 64 * 1024 * 1024

_READ_ERRORS: tuple[type[Exception], ...] = (
    McapError,
    struct.error,
    ValueError,
    EOFError,
    OSError,
    MemoryError,
    KeyError,  # a summary whose chunk index names a channel it does not hold
    IndexError,
    OverflowError,  # a damaged chunk declaring an uncompressed size beyond ssize_t
)
try:  # zstd and lz4 raise their own errors on damaged chunks
    import zstandard

    _READ_ERRORS = (*_READ_ERRORS, zstandard.ZstdError)
except ImportError:  # pragma: no cover - zstandard comes with mcap
    pass


class ImageFamily(str, Enum):
    """How an image topic's messages are encoded."""

    ROS2 = "ros2"
    PROTOBUF = "protobuf"
    JSON = "json"


@dataclass(frozen=True)
class ImageKind:
    """An image message type vpcli decodes: its encoding family and raw or compressed."""

    family: ImageFamily
    compressed: bool


_ROS2_RAW = ("sensor_msgs/msg/Image", "sensor_msgs/Image")
_ROS2_COMPRESSED = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/CompressedImage")
_FOXGLOVE_RAW = "foxglove.RawImage"
_FOXGLOVE_COMPRESSED = "foxglove.CompressedImage"

SUPPORTED_TYPES = (
    "sensor_msgs/msg/Image (cdr, ros2msg)",
    "sensor_msgs/msg/CompressedImage (cdr, ros2msg)",
    "foxglove.RawImage (protobuf or json)",
    "foxglove.CompressedImage (protobuf or json)",
)


def image_kind(schema_name: str, schema_encoding: str, message_encoding: str) -> ImageKind | None:
    """Return how to decode a channel's images, or None when vpcli cannot analyse it."""
    if message_encoding == "cdr" and schema_encoding == "ros2msg":
        if schema_name in _ROS2_RAW:
            return ImageKind(ImageFamily.ROS2, compressed=False)
        if schema_name in _ROS2_COMPRESSED:
            return ImageKind(ImageFamily.ROS2, compressed=True)
        return None
    if schema_name not in (_FOXGLOVE_RAW, _FOXGLOVE_COMPRESSED):
        return None
    compressed = schema_name == _FOXGLOVE_COMPRESSED
    if message_encoding == "protobuf" and schema_encoding == "protobuf":
        return ImageKind(ImageFamily.PROTOBUF, compressed)
    if message_encoding == "json" and schema_encoding in ("jsonschema", ""):
        return ImageKind(ImageFamily.JSON, compressed)
    return None


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a log: its types, how many messages, when, and if vpcli reads it."""

    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    message_count: int | None
    start_ns: int | None
    end_ns: int | None

    @property
    def image(self) -> bool:
        """True when vpcli can analyse this topic."""
        return image_kind(self.schema_name, self.schema_encoding, self.message_encoding) is not None

    @property
    def rate_hz(self) -> float | None:
        """Average message rate over the topic's own time span, when known."""
        count, start, end = self.message_count, self.start_ns, self.end_ns
        if count is None or count < 2 or start is None or end is None or end <= start:
            return None
        return (count - 1) / ((end - start) / 1e9)

    def describe(self) -> str:
        """Return 'topic (type, N messages)' for error messages."""
        count = "? messages" if self.message_count is None else f"{self.message_count} messages"
        return f"{self.topic} ({self.schema_name or 'no schema'}, {count})"


@dataclass(frozen=True)
class LogInfo:
    """What an MCAP file (or a split log) holds, from its summary or from a scan."""

    paths: tuple[Path, ...]
    profile: str
    library: str
    start_ns: int | None
    end_ns: int | None
    message_count: int | None
    topics: tuple[TopicInfo, ...]
    indexed: bool
    damaged: str | None = None
    refused: tuple[str, ...] = ()

    @property
    def image_topics(self) -> tuple[TopicInfo, ...]:
        """The topics vpcli can analyse."""
        return tuple(t for t in self.topics if t.image)

    @property
    def name(self) -> str:
        """The file name, or 'a, b, c' for a split log."""
        return ", ".join(p.name for p in self.paths)


def _open_mcap(path: Path, stack: ExitStack) -> IO[bytes]:
    """Open a file and check it starts with the MCAP magic."""
    if not path.is_file():
        raise InputError(f"input not found: {path}")
    try:
        f = stack.enter_context(path.open("rb"))
    except OSError as exc:
        raise InputError(f"cannot open {path}: {exc.strerror or exc}") from None
    magic = f.read(8)
    f.seek(0)
    if magic != b"\x89MCAP0\r\n":
        what = "is empty" if not magic else "is not an MCAP file (no MCAP magic at the start)"
        raise InputError(f"{path} {what}")
    return BoundedFile(f)  # type: ignore[return-value]


def _merge_span(a: int | None, b: int | None, pick: Callable[[int, int], int]) -> int | None:
    """Combine two optional times with min or max."""
    if a is None:
        return b
    if b is None:
        return a
    return pick(a, b)


MAX_INDEX_READS = 20_000
"""Most message-index records read for exact per-topic time spans (else chunk spans)."""


def _chunk_spans(summary: Summary) -> dict[int, tuple[int, int]]:
    """Per-channel time spans at chunk granularity, from the chunk indexes."""
    spans: dict[int, tuple[int, int]] = {}
    for ci in summary.chunk_indexes:
        for cid in ci.message_index_offsets:
            lo, hi = spans.get(cid, (ci.message_start_time, ci.message_end_time))
            spans[cid] = (min(lo, ci.message_start_time), max(hi, ci.message_end_time))
    return spans


def _index_spans(f: IO[bytes], summary: Summary) -> dict[int, tuple[int, int]] | None:
    """Exact per-channel time spans from the message indexes, or None when unavailable."""
    pairs = [
        (cid, off) for ci in summary.chunk_indexes for cid, off in ci.message_index_offsets.items()
    ]
    if not pairs or len(pairs) > MAX_INDEX_READS:
        return None
    spans: dict[int, tuple[int, int]] = {}
    try:
        for cid, offset in pairs:
            f.seek(offset)
            record = next(iter(StreamReader(f, skip_magic=True).records))
            if not isinstance(record, MessageIndex) or not record.records:
                continue
            times = [t for t, _ in record.records]
            lo, hi = spans.get(cid, (min(times), max(times)))
            spans[cid] = (min(lo, *times), max(hi, *times))
    except _READ_ERRORS:
        return None
    except StopIteration:
        return None
    return spans


def _topics_from_summary(summary: Summary, spans: dict[int, tuple[int, int]]) -> list[TopicInfo]:
    """Per-channel topic records from a summary's channels and statistics."""
    stats = summary.statistics
    topics = []
    for cid, ch in sorted(summary.channels.items()):
        schema = summary.schemas.get(ch.schema_id)
        count = None if stats is None else stats.channel_message_counts.get(cid, 0)
        span = spans.get(cid)
        topics.append(
            TopicInfo(
                topic=ch.topic,
                schema_name=schema.name if schema else "",
                schema_encoding=schema.encoding if schema else "",
                message_encoding=ch.message_encoding,
                message_count=count,
                start_ns=span[0] if span else None,
                end_ns=span[1] if span else None,
            )
        )
    return topics


def _merge_topics(topics: Sequence[TopicInfo]) -> tuple[TopicInfo, ...]:
    """Merge the records of one topic and type (several channels or files) into one."""
    merged: dict[tuple[str, str, str, str], TopicInfo] = {}
    for t in topics:
        key = (t.topic, t.schema_name, t.schema_encoding, t.message_encoding)
        old = merged.get(key)
        if old is None:
            merged[key] = t
            continue
        count = (
            None
            if old.message_count is None or t.message_count is None
            else old.message_count + t.message_count
        )
        merged[key] = replace(
            old,
            message_count=count,
            start_ns=_merge_span(old.start_ns, t.start_ns, min),
            end_ns=_merge_span(old.end_ns, t.end_ns, max),
        )
    return tuple(sorted(merged.values(), key=lambda t: (t.topic, t.schema_name)))


def _scan(path: Path, f: IO[bytes]) -> LogInfo:
    """Read a file from the start to list its topics (no usable summary)."""
    f.seek(0)
    header = Header(profile="", library="")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    spans: dict[int, tuple[int, int]] = {}
    damaged: str | None = None
    with chunk_budget(strict=False) as budget:  # refused chunks are listed, not fatal here
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Message):
                    cid = record.channel_id
                    counts[cid] = counts.get(cid, 0) + 1
                    lo, hi = spans.get(cid, (record.log_time, record.log_time))
                    spans[cid] = (min(lo, record.log_time), max(hi, record.log_time))
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Header):
                    header = record
        except MemoryError:
            raise InputError(_out_of_memory(path)) from None
        except _READ_ERRORS as exc:
            damaged = _damage_text(exc)
    topics = []
    for cid, ch in sorted(channels.items()):
        schema = schemas.get(ch.schema_id)
        span = spans.get(cid)
        topics.append(
            TopicInfo(
                topic=ch.topic,
                schema_name=schema.name if schema else "",
                schema_encoding=schema.encoding if schema else "",
                message_encoding=ch.message_encoding,
                message_count=counts.get(cid, 0),
                start_ns=span[0] if span else None,
                end_ns=span[1] if span else None,
            )
        )
    starts = [s[0] for s in spans.values()]
    ends = [s[1] for s in spans.values()]
    return LogInfo(
        paths=(path,),
        profile=header.profile,
        library=header.library,
        start_ns=min(starts) if starts else None,
        end_ns=max(ends) if ends else None,
        message_count=sum(counts.values()),
        topics=_merge_topics(topics),
        indexed=False,
        damaged=damaged,
        refused=tuple(budget.refused),
    )


def _out_of_memory(path: Path) -> str:
    """The message for running out of memory while reading a log (which is not damage)."""
    return (
        f"{path}: ran out of memory while reading it; lower the budgets of [limits] in the "
        "config (max_chunk_bytes, max_message_bytes) or allow the process more memory"
    )


def _damage_text(exc: BaseException) -> str:
    """Describe a read error of a damaged or truncated file in a few words."""
    if isinstance(exc, EndOfFile | struct.error | EOFError):
        return "the file ends in the middle of a record (truncated)"
    text = str(exc) or type(exc).__name__
    return f"{type(exc).__name__}: {text}"


def inspect_file(path: Path, f: IO[bytes], *, exact_spans: bool = False) -> LogInfo:
    """Describe one open MCAP file: from its summary when intact, else by a scan.

    Per-topic time spans come from the chunk indexes, or with ``exact_spans`` from the
    message indexes (a few small reads per chunk, for exact rates in ``vpcli info``).
    """
    try:
        reader = SeekingReader(f, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
    except _READ_ERRORS:
        return _scan(path, f)
    if summary is None or not summary.channels:
        return _scan(path, f)
    stats = summary.statistics
    spans = (_index_spans(f, summary) if exact_spans else None) or _chunk_spans(summary)
    topics = _topics_from_summary(summary, spans)
    if stats is not None and stats.message_count:
        start: int | None = stats.message_start_time
        end: int | None = stats.message_end_time
    else:
        starts = [t.start_ns for t in topics if t.start_ns is not None]
        ends = [t.end_ns for t in topics if t.end_ns is not None]
        start, end = (min(starts), max(ends)) if starts else (None, None)
    return LogInfo(
        paths=(path,),
        profile=header.profile,
        library=header.library,
        start_ns=start,
        end_ns=end,
        message_count=None if stats is None else stats.message_count,
        topics=_merge_topics(topics),
        indexed=bool(summary.chunk_indexes),
    )


def inspect_log(paths: Sequence[Path], *, exact_spans: bool = False) -> LogInfo:
    """Describe an MCAP file, or the files of a split log as one."""
    with ExitStack() as stack:
        infos = [inspect_file(p, _open_mcap(p, stack), exact_spans=exact_spans) for p in paths]
    return merge_infos(infos)


def merge_infos(infos: Sequence[LogInfo]) -> LogInfo:
    """Combine the descriptions of the files of a split log."""
    if len(infos) == 1:
        return infos[0]
    first = infos[0]
    counts = [i.message_count for i in infos]
    starts = [i.start_ns for i in infos if i.start_ns is not None]
    ends = [i.end_ns for i in infos if i.end_ns is not None]
    damaged = [f"{i.name}: {i.damaged}" for i in infos if i.damaged]
    return LogInfo(
        paths=tuple(p for i in infos for p in i.paths),
        profile=first.profile,
        library=first.library,
        start_ns=min(starts) if starts else None,
        end_ns=max(ends) if ends else None,
        message_count=None if None in counts else sum(c for c in counts if c is not None),
        topics=_merge_topics([t for i in infos for t in i.topics]),
        indexed=all(i.indexed for i in infos),
        damaged="; ".join(damaged) or None,
        refused=tuple(r for i in infos for r in i.refused),
    )


def _one_per_topic(topics: Sequence[TopicInfo]) -> list[TopicInfo]:
    """Merge image topics of one name but several types (a split log) into one record."""
    by_name: dict[str, TopicInfo] = {}
    for t in topics:
        old = by_name.get(t.topic)
        if old is None:
            by_name[t.topic] = t
            continue
        count = (
            None
            if old.message_count is None or t.message_count is None
            else old.message_count + t.message_count
        )
        by_name[t.topic] = replace(old, message_count=count)
    return list(by_name.values())


def choose_topic(info: LogInfo, topic: str | None) -> TopicInfo:
    """Return the image topic to analyse: the one given, or the only one in the log."""
    images = _one_per_topic([t for t in info.image_topics if t.message_count != 0])
    listing = "; ".join(t.describe() for t in info.image_topics) or "none"
    if topic is None:
        if len(images) == 1:
            return images[0]
        if not images:
            others = "; ".join(t.describe() for t in info.topics) or "none"
            damaged = f"; the log is damaged: {info.damaged}" if info.damaged else ""
            if info.refused:
                damaged += f"; {len(info.refused)} chunks were not read: {info.refused[0]}"
            raise InputError(
                f"no image topic in {info.name}; topics: {others} "
                f"(vpcli reads {', '.join(SUPPORTED_TYPES)}){damaged}"
            )
        raise UsageError(
            f"{info.name} has {len(images)} image topics; choose one with --topic: {listing}"
        )
    matches = [t for t in info.topics if t.topic == topic]
    if not matches:
        raise UsageError(f"topic {topic} is not in {info.name}; image topics: {listing}")
    merged = _one_per_topic([t for t in matches if t.image])
    for t in merged:
        if t.message_count == 0:
            raise InputError(f"topic {topic} has no messages; image topics: {listing}")
        return t
    found = matches[0]
    raise InputError(
        f"topic {topic} holds {found.schema_name or 'no schema'} "
        f"({found.message_encoding}), not images vpcli reads; image topics: {listing}"
    )


@dataclass(frozen=True)
class ImageFields:
    """The fields of one image message vpcli needs, whatever its encoding."""

    stamp_ns: int
    data: bytes
    compressed: bool
    fmt: str = ""
    width: int = 0
    height: int = 0
    step: int = 0
    encoding: str = ""
    big_endian: bool = False


def _ros2_fields(msg: Any, compressed: bool) -> ImageFields:
    """Fields of a decoded sensor_msgs/msg/Image or CompressedImage."""
    stamp = msg.header.stamp
    stamp_ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    if compressed:
        return ImageFields(stamp_ns, bytes(msg.data), True, fmt=str(msg.format))
    return ImageFields(
        stamp_ns,
        bytes(msg.data),
        False,
        width=int(msg.width),
        height=int(msg.height),
        step=int(msg.step),
        encoding=str(msg.encoding),
        big_endian=bool(msg.is_bigendian),
    )


def _protobuf_fields(msg: Any, compressed: bool) -> ImageFields:
    """Fields of a decoded foxglove.RawImage or foxglove.CompressedImage (protobuf)."""
    stamp_ns = int(msg.timestamp.seconds) * 1_000_000_000 + int(msg.timestamp.nanos)
    if compressed:
        return ImageFields(stamp_ns, bytes(msg.data), True, fmt=str(msg.format))
    return ImageFields(
        stamp_ns,
        bytes(msg.data),
        False,
        width=int(msg.width),
        height=int(msg.height),
        step=int(msg.step),
        encoding=str(msg.encoding),
    )


def _json_fields(msg: Any, compressed: bool) -> ImageFields:
    """Fields of a foxglove.RawImage or foxglove.CompressedImage in JSON (data in base64)."""
    if not isinstance(msg, dict):
        raise DecodeError("JSON image message is not an object")
    try:
        stamp = msg.get("timestamp") or {}
        sec = stamp.get("sec", stamp.get("seconds", 0))
        nsec = stamp.get("nsec", stamp.get("nanos", stamp.get("nanosec", 0)))
        stamp_ns = int(sec) * 1_000_000_000 + int(nsec)
        data = base64.b64decode(msg.get("data", ""), validate=True)
        if compressed:
            return ImageFields(stamp_ns, data, True, fmt=str(msg.get("format", "")))
        return ImageFields(
            stamp_ns,
            data,
            False,
            width=int(msg["width"]),
            height=int(msg["height"]),
            step=int(msg.get("step", 0)),
            encoding=str(msg["encoding"]),
        )
    except (KeyError, TypeError, ValueError, AttributeError, binascii.Error) as exc:
        raise DecodeError(f"JSON image message lacks a valid field: {exc}") from None


_FIELDS = {
    ImageFamily.ROS2: _ros2_fields,
    ImageFamily.PROTOBUF: _protobuf_fields,
    ImageFamily.JSON: _json_fields,
}


def _json_decoder(data: bytes) -> Any:
    """Parse a JSON message."""
    return json.loads(data)


def _make_decoder(kind: ImageKind, schema: Schema | None, where: str) -> Callable[[bytes], Any]:
    """Return the message decoder for one channel of one file."""
    if kind.family is ImageFamily.JSON:
        return _json_decoder
    try:
        if kind.family is ImageFamily.ROS2:
            from mcap_ros2.decoder import DecoderFactory as Ros2Factory

            decoder = Ros2Factory().decoder_for("cdr", schema)
        else:
            from mcap_protobuf.decoder import DecoderFactory as ProtobufFactory

            decoder = ProtobufFactory().decoder_for("protobuf", schema)
    except Exception as exc:  # schema parsers raise many kinds of errors
        name = schema.name if schema else "no schema"
        raise InputError(f"{where}: cannot parse the {name} schema: {exc}") from None
    if decoder is None:
        raise InputError(f"{where}: no decoder for this channel")
    return decoder


@dataclass(order=True)
class _Item:
    """A message of the chosen topic, ordered by log time then file and position."""

    log_time: int
    file_index: int
    position: int
    channel: Channel = field(compare=False)
    schema: Schema | None = field(compare=False)
    message: Message = field(compare=False)


def reorder(items: Iterator[_Item], window: int, max_bytes: int) -> Iterator[_Item]:
    """Yield items in order, sorting within a window of ``window`` items (and ``max_bytes``)."""
    heap: list[_Item] = []
    held = 0
    for item in items:
        heapq.heappush(heap, item)
        held += len(item.message.data)
        while len(heap) > window or (held > max_bytes and heap):
            out = heapq.heappop(heap)
            held -= len(out.message.data)
            yield out
    while heap:
        yield heapq.heappop(heap)


class McapSource(ClosedOnExit):
    """Gray frames of one image topic of an MCAP log (one file or the files of a split log).

    Files are merged by log time. With ``time_base="header"`` a frame's time is the
    message's own stamp; a stamp equal to or earlier than the previous frame's is
    skipped and counted (duplicates, out_of_order), so the flow never runs backwards.
    """

    def __init__(self, paths: Sequence[Path], options: SourceOptions) -> None:
        if not paths:
            raise UsageError("no MCAP file given")
        self.paths = [Path(p) for p in paths]
        self.options = options
        self.name = self.paths[0].stem
        self.stats = SourceStats()
        self.info: LogInfo | None = None
        self.topic: TopicInfo | None = None
        self._stack: ExitStack | None = None
        self._files: list[IO[bytes]] = []
        self._file_infos: list[LogInfo] = []
        self._reasons: set[str] = set()
        self._budget = ChunkBudget(self.options.limits.max_chunk_bytes)

    def __enter__(self) -> McapSource:
        """Open the files, describe them and pick the image topic."""
        if self.options.time_base not in ("log", "header"):
            raise UsageError(f"--time must be 'log' or 'header', got {self.options.time_base!r}")
        stack = ExitStack()
        self._budget = stack.enter_context(
            chunk_budget(self.options.limits, strict=self.options.strict)
        )
        try:
            for path in self.paths:
                f = _open_mcap(path, stack)
                self._files.append(f)
                self._file_infos.append(inspect_file(path, f))
            self.info = merge_infos(self._file_infos)
            self.topic = choose_topic(self.info, self.options.topic)
            self._note_mixed_types(self.info, self.topic)
        except BaseException:
            stack.close()
            self._files = []
            raise
        self._stack = stack
        return self

    def _note_mixed_types(self, info: LogInfo, chosen: TopicInfo) -> None:
        """Warn when the chosen topic carries several message types (non-images are skipped)."""
        types = [t for t in info.topics if t.topic == chosen.topic]
        if len(types) > 1:
            names = ", ".join(
                f"{t.schema_name or 'no schema'} ({t.message_encoding})" for t in types
            )
            self.stats.warnings.append(
                f"topic {chosen.topic} carries {len(types)} message types in {info.name}: "
                f"{names}; its image messages are read, others skipped"
            )

    @staticmethod
    def _is_image_message(item: _Item) -> bool:
        """True when a message is of an image type (a topic may carry several types)."""
        schema = item.schema
        kind = image_kind(
            schema.name if schema else "",
            schema.encoding if schema else "",
            item.channel.message_encoding,
        )
        return kind is not None

    def close(self) -> None:
        """Close the files."""
        if self._stack is not None:
            self._stack.close()
            self._stack = None
        self._files = []

    def estimated_frames(self) -> int | None:
        """Return the chosen topic's message count from the summaries, when known."""
        return None if self.topic is None else self.topic.message_count

    def __iter__(self) -> Iterator[Frame]:
        """Yield the chosen topic's frames in time order; skipped messages are counted."""
        return self.frames(FramePicker())

    def frames(self, picker: FramePicker) -> Iterator[Frame]:
        """Yield the frames the picker keeps; the messages it drops are not decoded.

        With ``time_base="header"`` a message is decoded for its stamp, but its image only
        when the picker keeps it.
        """
        if self.topic is None or not self._files:
            raise RuntimeError("McapSource used outside its context")
        topic = self.topic.topic
        streams = [self._file_messages(i, topic) for i in range(len(self._files))]
        decoders: dict[tuple[int, int], Callable[[bytes], Any]] = {}
        scale16 = Scale16()
        header_time = self.options.time_base == "header"
        last_ns: int | None = None
        consecutive = 0
        zero_stamps = 0
        other_type = 0
        for index, item in enumerate(heapq.merge(*streams)):
            self._count_refused()
            where = f"{self.paths[item.file_index].name} {topic} message {index}"
            if not self._is_image_message(item):
                other_type += 1
                continue
            fields: ImageFields | None = None
            if header_time:
                try:
                    fields = self._fields(item, decoders, where)
                except DecodeError as exc:
                    consecutive = self._undecodable(where, exc, consecutive)
                    continue
            stamp = fields.stamp_ns if fields is not None else item.log_time
            try:
                check_timestamp(stamp, where, "header stamp" if header_time else "log time")
            except DecodeError as exc:
                consecutive = self._undecodable(where, exc, consecutive)
                continue
            if header_time and stamp == 0:
                zero_stamps += 1
            if last_ns is not None and stamp <= last_ns:
                if stamp == last_ns:
                    self.stats.duplicates += 1
                else:
                    self.stats.out_of_order += 1
                continue
            pick = picker.decide(stamp)
            if pick is Pick.STOP:
                return
            if pick is Pick.SKIP:
                last_ns = stamp
                continue
            try:
                if fields is None:
                    fields = self._fields(item, decoders, where)
                image = self._image(fields, scale16, where)
            except DecodeError as exc:
                consecutive = self._undecodable(where, exc, consecutive)
                continue
            consecutive = 0
            last_ns = stamp
            if picker.decoded(stamp):
                yield Frame(index=index, timestamp_ns=stamp, image=image)
        self._count_refused()
        if zero_stamps:
            self.stats.warnings.append(
                f"{zero_stamps} messages on {topic} have a zero header stamp; "
                "--time log uses the log time instead"
            )
        if other_type:
            self.stats.warnings.append(
                f"{other_type} messages on {topic} that are not images were skipped"
            )
        if scale16.changes:
            self.stats.warnings.append(
                f"the mono16 to 8-bit scaling of {topic} grew {scale16.changes} times "
                "(brighter frames later in the log); the frame pairs across each change "
                "are less exact"
            )

    def _count_refused(self) -> None:
        """Count the chunks the budget refused since the last call as undecodable."""
        for reason in self._budget.refused:
            where, _, why = reason.partition(": ")
            self.stats.skipped(where, why or reason)
        self._budget.refused.clear()

    def _file_messages(self, file_index: int, topic: str) -> Iterator[_Item]:
        """Yield one file's messages of the topic in log-time order (see REORDER_WINDOW)."""
        messages = self._read_messages(file_index, topic)
        if self._file_infos[file_index].indexed:
            return messages
        return reorder(messages, REORDER_WINDOW, REORDER_MAX_BYTES)

    def _read_messages(self, file_index: int, topic: str) -> Iterator[_Item]:
        """Yield one file's messages of the topic; stop with a warning where it is damaged."""
        f = self._files[file_index]
        path = self.paths[file_index]
        info = self._file_infos[file_index]
        f.seek(0)
        reader: SeekingReader | NonSeekingReader
        if info.indexed:
            reader = SeekingReader(f, validate_crcs=True)
        else:
            reader = NonSeekingReader(f, validate_crcs=True)
        count = 0
        last_ns: int | None = None
        try:
            for position, (schema, channel, message) in enumerate(
                reader.iter_messages(topics=[topic], log_time_order=info.indexed)
            ):
                count += 1
                last_ns = message.log_time
                yield _Item(message.log_time, file_index, position, channel, schema, message)
        except MemoryError:
            raise InputError(_out_of_memory(path)) from None
        except _READ_ERRORS as exc:
            if self.options.strict:
                raise DecodeError(f"{path}: {_damage_text(exc)}") from None
            self._damaged(path, info, _damage_text(exc), count, last_ns)
            return
        if info.damaged:
            self._damaged(path, info, info.damaged, count, last_ns)

    def _damaged(
        self, path: Path, info: LogInfo, reason: str, count: int, last_ns: int | None
    ) -> None:
        """Record how far a damaged or truncated file could be read."""
        if last_ns is None:
            reached = "no message of the topic could be read"
        else:
            start = info.start_ns if info.start_ns is not None else last_ns
            reached = (
                f"read {count} messages of the topic, up to log time {last_ns} ns "
                f"({(last_ns - start) / 1e9:.3f} s after the file's first message)"
            )
        text = f"{path.name} is damaged: {reason}; {reached}; the rest of the file is lost"
        log.debug(text)
        self.stats.warnings.append(text)

    def _fields(
        self, item: _Item, decoders: dict[tuple[int, int], Callable[[bytes], Any]], where: str
    ) -> ImageFields:
        """Decode one message and pick its image fields."""
        key = (item.file_index, item.channel.id)
        schema = item.schema
        kind = image_kind(
            schema.name if schema else "",
            schema.encoding if schema else "",
            item.channel.message_encoding,
        )
        if kind is None:
            raise DecodeError(f"{where}: {schema.name if schema else 'no schema'} is not an image")
        decoder = decoders.get(key)
        if decoder is None:
            decoder = _make_decoder(kind, schema, where)
            decoders[key] = decoder
        try:
            msg = decoder(item.message.data)
        except Exception as exc:  # cdr, protobuf and json decoders raise many kinds
            raise DecodeError(f"{where}: cannot decode: {type(exc).__name__}: {exc}") from None
        try:
            return _FIELDS[kind.family](msg, kind.compressed)
        except AttributeError as exc:
            raise DecodeError(f"{where}: message lacks a field: {exc}") from None

    def _image(self, fields: ImageFields, scale16: Scale16, where: str) -> Any:
        """Decode the image of one message to gray."""
        if fields.compressed:
            return compressed_to_gray(fields.data, fmt=fields.fmt, where=where, scale16=scale16)
        return raw_to_gray(
            fields.data,
            width=fields.width,
            height=fields.height,
            step=fields.step,
            encoding=fields.encoding,
            big_endian=fields.big_endian,
            scale16=scale16,
            where=where,
        )

    def _undecodable(self, where: str, exc: DecodeError, consecutive: int) -> int:
        """Count an undecodable message (raise in strict mode); return the run length."""
        if self.options.strict:
            raise exc
        self.stats.undecodable += 1
        reason = str(exc).removeprefix(where + ": ")
        if reason not in self._reasons and len(self._reasons) < MAX_REASONS:
            self._reasons.add(reason)
            self.stats.warnings.append(f"skipped undecodable message ({where}): {reason}")
        consecutive += 1
        if consecutive > MAX_CONSECUTIVE_ERRORS:
            raise InputError(
                f"more than {MAX_CONSECUTIVE_ERRORS} undecodable messages in a row on "
                f"{self.topic.topic if self.topic else 'the topic'}; last: {exc}"
            )
        return consecutive
