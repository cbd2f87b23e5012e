"""What --every and --start save now that the sources apply them: the code before and now.

Each case is ``vpcli analyze INPUT --every N --start S --no-rrd`` in a fresh process, run
with this tree's vpcli and with the vpcli of a baseline commit (its ``vpcli/`` extracted to
a temporary folder), alternately in rounds, so that a change in machine load hits both
alike. It reports the median wall and CPU time (user + system of the process) of each and
checks that both write the same analysis.csv byte for byte.

The inputs are the real clips of ../shared/realdata (the dashcam video, the CamVid image
folder) and an MCAP log of JPEG images made from the dashcam (``analyze --images``).

Run from the repository root::

    python benchmarks/selection.py --baseline main --out docs   # benchmarks-selection.md
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from startup import extract  # benchmarks/startup.py: vpcli/ of a git commit

ROOT = Path(__file__).resolve().parents[1]
REALDATA = ROOT.parent / "shared" / "realdata"
DASHCAM = REALDATA / "dashcam" / "solidWhiteRight.mp4"
CAMVID = REALDATA / "camvid_0016E5_dev" / "frames"
SELECTIONS = (
    ("--every 3 --start 0.5", ["--every", "3", "--start", "0.5"]),
    ("--start 2", ["--start", "2"]),
)


def run(code_root: Path, args: list[str], out: Path) -> tuple[float, float]:
    """Run ``vpcli analyze`` from ``code_root``; return its wall and CPU time, seconds."""
    env = dict(os.environ, PYTHONPATH=str(code_root))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "vpcli",
            "analyze",
            *args,
            "-o",
            str(out),
            "--force",
            "--no-rrd",
            "-q",
        ],
        check=True,
        env=env,
        cwd=out.parent,
    )
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def reference_select(frames: Iterator[Any], selection: Any) -> Iterator[Any]:
    """The selection as the code before applied it, to every decoded frame."""
    first_ns: int | None = None
    kept = seen = 0
    start_ns = round(selection.start_s * 1e9)
    for frame in frames:
        if first_ns is None:
            first_ns = frame.timestamp_ns
        if frame.timestamp_ns - first_ns < start_ns:
            continue
        seen += 1
        if (seen - 1) % selection.every:
            continue
        yield frame
        kept += 1


def read_time(given: list[str], sel: list[str], inside: bool) -> float:
    """CPU seconds to read the selected frames of an input, the source alone (no pipeline)."""
    sys.path.insert(0, str(ROOT))
    from vpcli.sources import FramePicker, FrameSelection, SourceOptions, open_source

    fps = float(given[given.index("--fps") + 1]) if "--fps" in given else 30.0
    every = int(sel[sel.index("--every") + 1]) if "--every" in sel else 1
    start = float(sel[sel.index("--start") + 1]) if "--start" in sel else 0.0
    selection = FrameSelection(start_s=start, every=every)
    started = time.process_time()
    with open_source([Path(given[0])], SourceOptions(fps=fps)) as source:
        if inside:
            n = sum(1 for _ in source.frames(FramePicker(selection)))
        else:
            n = sum(1 for _ in reference_select(iter(source), selection))
    assert n > 0
    return time.process_time() - started


def make_mcap(work: Path) -> Path:
    """An MCAP log of the dashcam's frames as JPEG (foxglove.CompressedImage)."""
    out = work / "dashcam-images"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "vpcli",
            "analyze",
            str(DASHCAM),
            "-o",
            str(out),
            "--images",
            "-q",
            "--no-rrd",
        ],
        check=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    return out / "analysis.mcap"


def main() -> None:
    """Measure every case and write the report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="main", help="git commit of the code before")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None, help="folder for the report")
    args = parser.parse_args()
    if not DASHCAM.is_file() or not CAMVID.is_dir():
        raise SystemExit(f"needs the real clips in {REALDATA}")
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        before_root = extract(args.baseline, work / "baseline")
        inputs = [
            ("dashcam video, 221 frames 960x540", [str(DASHCAM)]),
            ("CamVid image folder, 51 PNG 480x360", [str(CAMVID), "--fps", "15"]),
            ("MCAP of 221 JPEG 480x270", [str(make_mcap(work))]),
        ]
        rows = []
        for label, given in inputs:
            for sel_label, sel in SELECTIONS:
                times: dict[str, list[tuple[float, float]]] = {"before": [], "now": []}
                for _ in range(args.rounds):
                    for name, code in (("before", before_root), ("now", ROOT)):
                        times[name].append(run(code, [*given, *sel], work / name))
                same = (work / "before" / "analysis.csv").read_bytes() == (
                    work / "now" / "analysis.csv"
                ).read_bytes()
                med = {
                    k: (
                        statistics.median(t[0] for t in v),
                        statistics.median(t[1] for t in v),
                    )
                    for k, v in times.items()
                }
                reads = {True: [], False: []}
                for _ in range(args.rounds):
                    for inside in (False, True):
                        reads[inside].append(read_time(given, sel, inside))
                read = (statistics.median(reads[False]), statistics.median(reads[True]))
                rows.append((label, sel_label, med["before"], med["now"], same, read))
                print(label, sel_label, med, "same csv" if same else "CSV DIFFERS", flush=True)
    lines = [
        "# Frame selection inside the sources: time saved",
        "",
        f"Measured {datetime.date.today()} by `python benchmarks/selection.py --baseline "
        f"{args.baseline} --rounds {args.rounds}` on {platform.machine()}, Python "
        f"{platform.python_version()}, {os.cpu_count()} cores shared with other sessions "
        f"(load average {load[0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the end). "
        "Each figure is the median of "
        f"{args.rounds} runs of `vpcli analyze INPUT SELECTION --no-rrd` in a fresh process "
        "(start-up included), the code before (the baseline commit, which selected from "
        "every decoded frame) and now alternately in each round.",
        "",
        "| input | selection | before wall s | now wall s | before CPU s | now CPU s "
        "| CPU now / before | same analysis.csv | source alone, CPU s before → now |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for label, sel_label, (bw, bc), (nw, nc), same, (rb, rn) in rows:
        lines.append(
            f"| {label} | `{sel_label}` | {bw:.2f} | {nw:.2f} | {bc:.2f} | {nc:.2f} "
            f"| {nc / bc:.2f} | {'yes' if same else '**no**'} | {rb:.2f} → {rn:.2f} |"
        )
    lines += [
        "",
        "The last column reads the selected frames through the source alone, in this "
        "process, with no pipeline: every decoded frame then selected (as before) against "
        "the selection inside the source (now), the median of as many rounds.",
        "",
        "The pipeline's cost per analysed frame is the same before and now; what changed is "
        "the cost of the frames the selection drops: image files are no longer read, MCAP "
        "messages no longer decoded, video frames no longer converted to gray (the codec "
        "still decodes every packet).",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        (args.out / "benchmarks-selection.md").write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
