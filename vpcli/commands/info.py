"""``vpcli info``: what a video, image folder or MCAP log holds, as text or JSON."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

import typer

from vpcli.commands.common import command_errors
from vpcli.errors import InputError


def _iso(ns: int | None) -> str | None:
    """Return a UTC ISO 8601 time for nanoseconds since the epoch."""
    if ns is None:
        return None
    seconds, rest = divmod(ns, 1_000_000_000)
    try:
        stamp = datetime.fromtimestamp(seconds, tz=UTC)
    except (OverflowError, OSError, ValueError):
        return None
    return stamp.strftime("%Y-%m-%dT%H:%M:%S") + f".{rest:09d}Z"


def mcap_info(paths: list[Path]) -> dict[str, Any]:
    """Describe an MCAP file (or a split log) as a JSON-ready dict."""
    from vpcli.sources.mcap_log import inspect_log

    info = inspect_log(paths, exact_spans=True)
    duration = (
        (info.end_ns - info.start_ns) / 1e9
        if info.start_ns is not None and info.end_ns is not None
        else None
    )
    return {
        "path": [str(p) for p in paths] if len(paths) > 1 else str(paths[0]),
        "kind": "mcap",
        "profile": info.profile,
        "library": info.library,
        "start_ns": info.start_ns,
        "end_ns": info.end_ns,
        "start": _iso(info.start_ns),
        "end": _iso(info.end_ns),
        "duration_s": duration,
        "message_count": info.message_count,
        "indexed": info.indexed,
        "damaged": info.damaged,
        "topics": [
            {
                "topic": t.topic,
                "schema_name": t.schema_name,
                "schema_encoding": t.schema_encoding,
                "message_encoding": t.message_encoding,
                "message_count": t.message_count,
                "rate_hz": None if t.rate_hz is None else round(t.rate_hz, 3),
                "start_ns": t.start_ns,
                "end_ns": t.end_ns,
                "image": t.image,
            }
            for t in info.topics
        ],
    }


def images_info(path: Path) -> dict[str, Any]:
    """Describe an image folder or glob: how many images and the first one's size."""
    from vpcli.errors import DecodeError
    from vpcli.headers import read_header
    from vpcli.sources.images import list_images

    files = list_images(path)
    try:  # the header's size: nothing is decoded, so a bomb costs nothing
        header = read_header(files[0], str(files[0]))
        width, height = header.width, header.height
    except DecodeError:
        width, height = None, None
    return {
        "path": str(path),
        "kind": "images",
        "image_count": len(files),
        "width": width,
        "height": height,
    }


def _value(v: Any, unit: str = "") -> str:
    """Format a value for the text report; unknown values print as '?'."""
    if v is None:
        return "?"
    if isinstance(v, float):
        return f"{v:.3f}{unit}"
    return f"{v}{unit}"


def format_text(data: dict[str, Any]) -> str:
    """Render an info dict as the plain-text report."""
    path = data["path"]
    lines = [f"file        {', '.join(path) if isinstance(path, list) else path}"]
    if data["kind"] == "video":
        lines += [
            f"kind        video ({data['container']})",
            f"codec       {data['codec']}",
            f"resolution  {_value(data['width'])}x{_value(data['height'])}",
            f"frames      {_value(data['frame_count'])}",
            f"frame rate  {_value(data['fps'], ' fps')}",
            f"duration    {_value(data['duration_s'], ' s')}",
        ]
        if data.get("rotation_deg"):
            turn = data["rotation_deg"]
            way = "clockwise" if turn < 0 else "counterclockwise"
            lines.append(
                f"rotation    {abs(turn)} degrees {way} for display (analyze turns the "
                "frames upright unless --ignore-rotation)"
            )
        streams = data.get("video_streams", [])
        if len(streams) > 1:
            lines.append(f"streams     {len(streams)} video streams; analyze needs --stream N:")
            for st in streams:
                rot = f", rotation {st['rotation_deg']}" if st["rotation_deg"] else ""
                lines.append(
                    f"  {st['stream']}: {st['codec']} {_value(st['width'])}x"
                    f"{_value(st['height'])}, {_value(st['fps'], ' fps')}{rot}"
                )
        return "\n".join(lines)
    if data["kind"] == "images":
        lines.append(
            f"kind        image folder: {data['image_count']} images, "
            f"{_value(data['width'])}x{_value(data['height'])}"
        )
        return "\n".join(lines)
    topics = data["topics"]
    n_images = sum(1 for t in topics if t["image"])
    lines += [
        "kind        mcap",
        f"profile     {data['profile'] or '(none)'}",
        f"library     {data['library'] or '(none)'}",
        f"start       {_value(data['start_ns'])} ns  {data['start'] or ''}".rstrip(),
        f"end         {_value(data['end_ns'])} ns  {data['end'] or ''}".rstrip(),
        f"duration    {_value(data['duration_s'], ' s')}",
        f"messages    {_value(data['message_count'])}",
        f"index       {'summary with chunk index' if data['indexed'] else 'none (scanned)'}",
    ]
    if data["damaged"]:
        lines.append(f"damaged     {data['damaged']}")
    lines.append(
        f"topics      {len(topics)}, {n_images} image topic{'s' if n_images != 1 else ''} "
        "vpcli can analyse (marked *)"
    )
    rows = [("", "topic", "schema", "schema enc", "msg enc", "messages", "rate Hz")]
    for t in topics:
        rows.append(
            (
                "*" if t["image"] else "",
                t["topic"],
                t["schema_name"] or "(no schema)",
                t["schema_encoding"] or "-",
                t["message_encoding"],
                _value(t["message_count"]),
                "-" if t["rate_hz"] is None else f"{t['rate_hz']:.2f}",
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        cells = [
            c.ljust(w) if i < 5 else c.rjust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        lines.append(("  " + "  ".join(cells)).rstrip())
    return "\n".join(lines)


def describe(path: Path) -> dict[str, Any]:
    """Describe any input vpcli reads, as a JSON-ready dict."""
    from vpcli.sources import rosbag2_parts, source_kind

    kind = source_kind(path)
    if kind == "images":
        return images_info(path)
    if not path.exists():
        raise InputError(f"input not found: {path}")
    if kind == "mcap":
        return mcap_info([path])
    if kind == "rosbag2":
        return mcap_info(rosbag2_parts(path) or [])
    from vpcli.sources.video import describe_video

    return describe_video(path)


@command_errors
def info(
    path: Annotated[
        Path,
        typer.Argument(
            metavar="INPUT",
            help="A video, an image folder or glob, or an MCAP log.",
            show_default=False,
        ),
    ],
    json_output: Annotated[
        bool, typer.Option("--json", help="Print JSON for scripts instead of text.")
    ] = False,
) -> None:
    """Show what an input holds: video stream, image folder, or MCAP topics and image topics."""
    data = describe(path)
    if json_output:
        typer.echo(json.dumps(data, indent=2))
    else:
        typer.echo(format_text(data))
