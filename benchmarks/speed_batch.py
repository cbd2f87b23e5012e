"""The batch section of the speed benchmark: ``vpcli batch`` against a shell loop of analyze.

Renders 8 clips of 640x480 (300 frames each by default, textures differing by seed) and
measures, side by side in one run, each configuration as child processes:

- a loop of ``vpcli analyze`` over the 8 clips, one after another (what a shell loop does);
- ``vpcli batch --jobs 1``, ``--jobs 2`` (the default threads per job), ``--jobs 2
  --threads 2``;
- the same batch on a Dask cluster of 2 single-thread workers started on 127.0.0.1;

reporting wall time, CPU-seconds (the children's, and the Dask processes' through psutil),
CPU utilisation of the 2 cores and throughput against the loop. The threads per job are
chosen on a separate tuning set of 4 clips (other seeds), then reported on the 8 clips. The
overhead of a batch of 1 input against ``analyze`` on it is measured on one clip.

    python benchmarks/speed.py --only-batch --out docs
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

BATCH_BEGIN = "<!-- batch section: written by speed.py --batch -->"
BATCH_END = "<!-- end of the batch section -->"
VPCLI = [sys.executable, "-m", "vpcli"]


def make_seeded_clip(path: Path, count: int, seed: int) -> Path:
    """Write a drive of ``count`` frames whose textures come from ``seed`` (cached by name)."""
    from speed import make_clip  # type: ignore[import-not-found]

    return make_clip(path, count, seed)  # type: ignore[no-any-return]


@dataclass
class Measure:
    """Wall time and CPU-seconds of the repeats of one configuration."""

    key: str
    label: str
    wall_s: list[float] = field(default_factory=list)
    cpu_s: list[float] = field(default_factory=list)
    load: list[float] = field(default_factory=list)

    @property
    def wall(self) -> float:
        """Median wall time."""
        return statistics.median(self.wall_s)

    @property
    def cpu(self) -> float:
        """Median CPU-seconds."""
        return statistics.median(self.cpu_s)


def children_cpu_s() -> float:
    """Return the CPU-seconds of this process's waited-for descendants so far."""
    usage = os.times()
    return usage.children_user + usage.children_system


def run(args: Sequence[str], env: dict[str, str] | None = None) -> None:
    """Run a command to the end; raise if it fails."""
    done = subprocess.run(list(args), capture_output=True, text=True, env=env, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} exited {done.returncode}: {done.stderr[-2000:]}")


class DaskCluster:
    """A scheduler and N single-thread workers on 127.0.0.1, as child processes."""

    def __init__(self, workdir: Path, workers: int = 2) -> None:
        self.workdir = workdir
        self.workers = workers
        self.processes: list[subprocess.Popen[bytes]] = []
        self.address = ""

    def __enter__(self) -> DaskCluster:
        """Start the scheduler and the workers; wait until the workers are connected."""
        from distributed import Client

        dask = str(Path(sys.executable).with_name("dask"))
        file = self.workdir / "scheduler.json"
        file.unlink(missing_ok=True)
        local = ["--host", "127.0.0.1", "--no-dashboard"]
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        scheduler = [dask, "scheduler", *local, "--port", "0", "--scheduler-file", str(file)]
        self.processes.append(subprocess.Popen(scheduler, **quiet))  # type: ignore[call-overload]
        deadline = time.monotonic() + 60
        while not file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        self.address = json.loads(file.read_text())["address"]
        worker = [dask, "worker", self.address, *local, "--nthreads", "1", "--memory-limit", "0"]
        for _ in range(self.workers):
            self.processes.append(subprocess.Popen(worker, **quiet))  # type: ignore[call-overload]
        with Client(self.address, timeout="30s") as client:
            client.wait_for_workers(self.workers, timeout=120)
        return self

    def cpu_s(self) -> float:
        """Return the CPU-seconds of the cluster's processes and their children so far."""
        import psutil

        total = 0.0
        for p in self.processes:
            try:
                proc = psutil.Process(p.pid)
                for q in [proc, *proc.children(recursive=True)]:
                    t = q.cpu_times()
                    total += t.user + t.system
            except psutil.Error:
                continue
        return total

    def __exit__(self, *_exc: object) -> None:
        """Stop the workers, then the scheduler."""
        for p in reversed(self.processes):
            p.terminate()
        for p in self.processes:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


@contextmanager
def timed(measure: Measure, extra_cpu: Callable[[], float] | None = None) -> Iterator[None]:
    """Add the wall time and CPU-seconds of the block to ``measure``."""
    cpu0 = children_cpu_s() + (extra_cpu() if extra_cpu else 0.0)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    yield
    measure.wall_s.append(time.perf_counter() - t0)
    measure.cpu_s.append(children_cpu_s() + (extra_cpu() if extra_cpu else 0.0) - cpu0)
    measure.load.append(load0)


def configurations(
    clips: Sequence[Path], work: Path, cluster: DaskCluster | None, threads: Sequence[int]
) -> list[tuple[Measure, Callable[[], None], Callable[[], float] | None]]:
    """Return every configuration: its measure, the function that runs it, extra CPU."""
    names = [str(c) for c in clips]

    def loop() -> None:
        for c in clips:
            run([*VPCLI, "analyze", str(c), "-q", "--force", "--out", str(work / "loop" / c.stem)])

    def batch(key: str, *options: str, env: dict[str, str] | None = None) -> Callable[[], None]:
        return lambda: run(
            [*VPCLI, "batch", *names, "-q", "--force", "--out", str(work / key), *options], env
        )

    configs: list[tuple[Measure, Callable[[], None], Callable[[], float] | None]] = [
        (Measure("loop", "loop of `vpcli analyze`"), loop, None),
        (Measure("jobs1", "`vpcli batch --jobs 1`"), batch("jobs1", "--jobs", "1"), None),
    ]
    for n in threads:
        label = f"`vpcli batch --jobs 2 --threads {n}`"
        configs.append(
            (
                Measure(f"jobs2_t{n}", label),
                batch(f"jobs2_t{n}", "--jobs", "2", "--threads", str(n)),
                None,
            )
        )
    if cluster is not None:
        configs.append(
            (
                Measure("dask", "`vpcli batch --scheduler` (Dask, 2 workers x 1 thread)"),
                batch("dask", "--scheduler", cluster.address),
                cluster.cpu_s,
            )
        )
    return configs


def measure_set(
    clips: Sequence[Path],
    work: Path,
    *,
    repeats: int,
    cluster: DaskCluster | None,
    threads: Sequence[int],
    log: Callable[[str], None],
    only_jobs2: bool = False,
) -> list[Measure]:
    """Measure the configurations over the clips, repeats interleaved."""
    configs = configurations(clips, work, cluster, threads)
    if only_jobs2:
        configs = [c for c in configs if c[0].key.startswith("jobs2_")]
    for k in range(repeats):
        for measure, fn, extra in configs:
            with timed(measure, extra):
                fn()
            log(
                f"repeat {k + 1}/{repeats}  {measure.label:58s} {measure.wall_s[-1]:6.1f} s wall "
                f"{measure.cpu_s[-1]:6.1f} CPU-s  load {measure.load[-1]:.1f}"
            )
    return [m for m, _, _ in configs]


def overhead(
    clip: Path, work: Path, repeats: int, log: Callable[[str], None]
) -> tuple[Measure, Measure]:
    """Return the wall times of ``analyze`` and of a batch of that one input, interleaved."""
    alone = Measure("analyze1", "`vpcli analyze CLIP`")
    one = Measure("batch1", "`vpcli batch CLIP`")
    for _ in range(repeats):
        with timed(alone):
            run([*VPCLI, "analyze", str(clip), "-q", "--force", "--out", str(work / "one" / "a")])
        with timed(one):
            run([*VPCLI, "batch", str(clip), "-q", "--force", "--out", str(work / "one" / "b")])
        log(f"overhead: analyze {alone.wall_s[-1]:.2f} s, batch of 1 {one.wall_s[-1]:.2f} s")
    return alone, one


def section(
    report: list[Measure],
    tuning: list[Measure],
    chosen: int,
    over: tuple[Measure, Measure],
    *,
    clips: int,
    frames: int,
    repeats: int,
    loads: tuple[str, str],
) -> str:
    """Return the Markdown of the batch section."""
    cores = len(os.sched_getaffinity(0))
    by = {m.key: m for m in report}
    loop = by["loop"]
    lines = [
        BATCH_BEGIN,
        "## `vpcli batch`: scaling on this machine",
        "",
        f"{clips} clips of {frames} frames, 640x480 H.264, each analysed with every output"
        " (CSV, MCAP, RRD) at default parameters. Every configuration runs as child processes",
        f"({repeats} repeats, interleaved; medians). CPU-seconds are those of the child processes"
        " (and, for Dask, of the scheduler and worker processes, read with psutil);",
        f"utilisation = CPU-seconds / (wall x {cores} cores). {_machine_state(loads[0])}:"
        " load average (1 min) at the start of each measurement in the"
        " last column; 1/5/15-min load at the start of the section "
        + f"{loads[0]}, at its end {loads[1]}.",
        "",
        "| configuration | wall (s) | CPU-s | utilisation | throughput / loop | load |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for m in report:
        lines.append(
            f"| {m.label} | {m.wall:.1f} | {m.cpu:.1f} | {m.cpu / (m.wall * cores) * 100:.0f} % | "
            f"{loop.wall / m.wall:.2f}x | {', '.join(f'{v:.1f}' for v in m.load)} |"
        )
    j2 = by[f"jobs2_t{chosen}"]
    bound = 1.15 * loop.cpu / cores
    checks = [
        (
            f"`--jobs 2` wall <= 1.15 x loop CPU-s / {cores}",
            f"{j2.wall:.1f} s vs {bound:.1f} s",
            j2.wall <= bound,
        ),
        (
            "`--jobs 2` throughput / loop >= 1.2",
            f"{loop.wall / j2.wall:.2f}",
            loop.wall / j2.wall >= 1.2,
        ),
    ]
    if "dask" in by:
        ratio = loop.wall / by["dask"].wall
        checks.append(("Dask 2 x 1 thread throughput / loop >= 1.2", f"{ratio:.2f}", ratio >= 1.2))
    j1 = by["jobs1"].wall / loop.wall - 1.0
    checks.append(("`--jobs 1` at most 5 % slower than the loop", f"{j1 * 100:+.1f} %", j1 <= 0.05))
    alone, one = over
    extra = one.wall - alone.wall
    checks.append(
        (
            "batch of 1 input costs <= 1 s more than analyze",
            f"{extra:+.2f} s ({alone.wall:.2f} vs {one.wall:.2f} s)",
            extra <= 1.0,
        )
    )
    lines += ["", "| target | measured | |", "|---|---|---|"]
    lines += [f"| {name} | {value} | {'met' if ok else 'NOT met'} |" for name, value, ok in checks]
    lines += [
        "",
        "Threads per job, measured first on a separate tuning set (4 clips of other"
        " textures, same size), `--jobs 2`:",
        "",
        "| threads per job | wall (s) | CPU-s | utilisation |",
        "|---:|---:|---:|---:|",
    ]
    for m in tuning:
        if m.key.startswith("jobs2_t"):
            lines.append(
                f"| {m.key.removeprefix('jobs2_t')} | {m.wall:.1f} | {m.cpu:.1f} | "
                f"{m.cpu / (m.wall * cores) * 100:.0f} % |"
            )
    from vpcli.batch import default_threads

    lines += [
        "",
        f"Faster on the tuning set: {chosen} thread(s) per job (OpenCV's `setNumThreads` and"
        " the decoder's thread count). vpcli's default with several jobs"
        f" (`vpcli.batch.default_threads`): {default_threads(2)}; `--jobs 1` keeps analyze's"
        " own threading. The table above reports both on the other clips.",
        BATCH_END,
    ]
    return "\n".join(lines) + "\n"


def measure_batch(
    work: Path, *, frames: int, repeats: int, dask: bool, log: Callable[[str], None]
) -> str:
    """Render the clips, tune the threads, measure, and return the Markdown section."""
    loads = [" / ".join(f"{v:.1f}" for v in os.getloadavg())]
    log(f"rendering 4 tuning clips and 8 report clips of {frames} frames (cached)")
    tune_clips = [
        make_seeded_clip(work / f"tune-{s}-{frames}.mp4", frames, 100 + s) for s in range(4)
    ]
    clips = [make_seeded_clip(work / f"batch-{s}-{frames}.mp4", frames, s) for s in range(8)]
    log("tuning the threads per job on the tuning set")
    tuning = measure_set(
        tune_clips, work / "tune", repeats=1, cluster=None, threads=(1, 2), log=log, only_jobs2=True
    )
    tuned = {m.key: m.wall for m in tuning if m.key.startswith("jobs2_t")}
    chosen = int(min(tuned, key=lambda k: tuned[k]).removeprefix("jobs2_t"))
    log(f"chosen threads per job: {chosen}")
    threads = sorted({chosen, 1, 2})
    if dask:
        with DaskCluster(work) as cluster:
            report = measure_set(
                clips, work / "report", repeats=repeats, cluster=cluster, threads=threads, log=log
            )
    else:
        report = measure_set(
            clips, work / "report", repeats=repeats, cluster=None, threads=threads, log=log
        )
    over = overhead(clips[0], work, max(3, repeats), log)
    loads.append(" / ".join(f"{v:.1f}" for v in os.getloadavg()))
    return section(
        report,
        tuning,
        chosen,
        over,
        clips=len(clips),
        frames=frames,
        repeats=repeats,
        loads=(loads[0], loads[1]),
    )


def splice(text: str, batch_section: str) -> str:
    """Return the report text with its batch section replaced (or put before the notes)."""
    from speed import NOTES_MARKER  # type: ignore[import-not-found]

    if BATCH_BEGIN in text and BATCH_END in text:
        head, rest = text.split(BATCH_BEGIN, 1)
        tail = rest.split(BATCH_END, 1)[1].lstrip("\n")
        return head + batch_section + ("\n" + tail if tail else "")
    if NOTES_MARKER in text:
        head, tail = text.split(NOTES_MARKER, 1)
        return head.rstrip("\n") + "\n\n" + batch_section + "\n" + NOTES_MARKER + tail
    return text.rstrip("\n") + "\n\n" + batch_section


def kept_section(text: str) -> str:
    """Return the batch section of an existing report ('' when there is none)."""
    if BATCH_BEGIN not in text or BATCH_END not in text:
        return ""
    body = text.split(BATCH_BEGIN, 1)[1].split(BATCH_END, 1)[0]
    return BATCH_BEGIN + body + BATCH_END + "\n"


__all__ = ["kept_section", "measure_batch", "splice"]


def _machine_state(start_load: str) -> str:
    """Say whether other work ran on the machine when the section started."""
    one_minute = float(start_load.split("/")[0])
    if one_minute < 1.0:
        return (
            "The machine was otherwise idle when the section started (the jobs' own load follows)"
        )
    return "**The machine was shared with other sessions during the run**"
