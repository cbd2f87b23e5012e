"""Ground-normal benchmark: camera pitch from a fitted floor homography, against parallax.

Renders floor drives with the simulator's renderer (camera heights 0.15 and 0.4 m, pitch
5 to 40 degrees, steps of 2 mm to 12 cm a frame, straight and turning), measures DIS flow
(preset medium) between consecutive frames, fits a RANSAC homography to the flow on the
true floor pixels of the lower image, and decomposes it with the true intrinsics
(``vpcli.core.camera.plane_normal`` with no parallax limit). The floor's homography is
fitted on truth so that this measures the decomposition, not the choice of the ground;
pairs whose fitted homography is more than 1 px (median) from the true one are counted as
flow failures (large steps of a low camera: displacements DIS does not follow).

``DEFAULT_MIN_PARALLAX_PX`` (2 px, set before this benchmark) is checked on texture seed 0
(the smallest parallax bin edge from which the 90th percentile of the pitch error stays
under 4 degrees in every bin) and reported on texture seed 1.

Run from the repository root::

    python benchmarks/normal.py --out docs           # the full run (a few minutes)
    python benchmarks/normal.py --quick --out /tmp/n  # smoke test

Writes ``benchmarks-normal.md`` and ``benchmarks-normal.json`` (every pair) into ``--out``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from vpcli.core.camera import DEFAULT_MIN_PARALLAX_PX, plane_normal  # noqa: E402
from vpcli.sim.maps import CameraParams, EnvMap, Pose  # noqa: E402
from vpcli.sim.render import Renderer, camera_intrinsics, floor_homography  # noqa: E402

BINS_PX = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 1e9)
LIMIT_DEG = 4.0
"""The limit is the parallax from which the 90th percentile of the pitch error is under this."""
MAX_FIT_ERROR_PX = 1.0
"""Pairs whose fitted homography is further than this from the true one (median over the
floor pixels) are counted as flow failures, not decomposition errors."""


def open_floor(height_m: float, pitch_deg: float, seed: int) -> EnvMap:
    """Return an empty 40 m map, robot in the middle, with the given camera and texture."""
    n = 400
    return EnvMap(
        name="floor",
        occupied=np.zeros((n, n), bool),
        metres_per_pixel=0.1,
        start=Pose(20.0, 20.0, 0.3),
        camera=CameraParams(height_m=height_m, pitch_deg=pitch_deg),
        texture_seed=seed,
    )


def measure(renderer: Renderer, step_m: float, turn_rad: float) -> dict[str, Any]:
    """Return the pitch error and parallax of one rendered pair."""
    env = renderer.env
    s = env.start
    f0 = renderer.render(s)
    f1 = renderer.render(
        Pose(
            s.x_m + step_m * math.cos(s.heading_rad),
            s.y_m + step_m * math.sin(s.heading_rad),
            s.heading_rad + turn_rad,
        )
    )
    cam = env.camera
    flow = cv2.DISOpticalFlow.create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(
        f0.image, f1.image, None
    )
    floor = f0.floor_mask > 0
    floor[: int(cam.height_px * 0.45)] = False
    ys, xs = np.mgrid[4 : cam.height_px - 4 : 6, 4 : cam.width_px - 4 : 6]
    keep = floor[ys, xs]
    pts = np.stack([xs[keep], ys[keep]], axis=1).astype(np.float32)
    row: dict[str, Any] = {
        "height_m": cam.height_m,
        "pitch_deg": cam.pitch_deg,
        "step_m": step_m,
        "turn_rad": turn_rad,
        "seed": env.texture_seed,
    }
    if len(pts) < 8:
        return {**row, "result": "no floor"}
    h, inliers = cv2.findHomography(pts, pts + flow[ys[keep], xs[keep]], cv2.RANSAC, 0.5)
    k = camera_intrinsics(cam).matrix()
    if h is None:
        return {**row, "result": "no fit"}
    c, si = math.cos(turn_rad), math.sin(turn_rad)
    move = np.array([[c, si, -c * step_m], [-si, c, si * step_m], [0.0, 0.0, 1.0]])
    hf = floor_homography(cam)
    truth = hf @ move @ np.linalg.inv(hf)
    fitted = cv2.perspectiveTransform(pts[None].astype(np.float64), h)[0]
    exact = cv2.perspectiveTransform(pts[None].astype(np.float64), truth)[0]
    row["fit_error_px"] = float(np.median(np.linalg.norm(fitted - exact, axis=1)))
    if row["fit_error_px"] > MAX_FIT_ERROR_PX:
        return {**row, "result": "flow failed"}
    result = plane_normal(h, k, pts[inliers.ravel() > 0], min_parallax_px=0.0)
    if result is None:
        return {**row, "result": "none"}
    return {
        **row,
        "result": "ok",
        "parallax_px": result.parallax_px,
        "pitch_error_deg": abs(math.degrees(result.pitch_rad) - cam.pitch_deg),
        "roll_error_deg": abs(math.degrees(result.roll_rad)),
    }


def bin_table(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Return per-parallax-bin counts and pitch error percentiles."""
    out = []
    for lo, hi in itertools.pairwise(BINS_PX):
        errs = [
            r["pitch_error_deg"]
            for r in rows
            if r["result"] == "ok" and lo <= r["parallax_px"] < hi
        ]
        out.append(
            {
                "from_px": lo,
                "to_px": hi,
                "pairs": len(errs),
                "median_deg": float(np.median(errs)) if errs else None,
                "p90_deg": float(np.percentile(errs, 90)) if errs else None,
                "max_deg": float(np.max(errs)) if errs else None,
            }
        )
    return out


def choose_limit(table: list[dict[str, Any]]) -> float | None:
    """Return the lower edge of the first bin from which every bin's p90 is under LIMIT_DEG."""
    for i, b in enumerate(table):
        rest = [t for t in table[i:] if t["pairs"]]
        if rest and all(t["p90_deg"] < LIMIT_DEG for t in rest):
            return float(b["from_px"])
    return None


def above(rows: list[dict[str, Any]], limit: float) -> dict[str, Any]:
    """Return how the well-fitted pairs at or above a parallax limit fare."""
    ok = [r for r in rows if r["result"] == "ok" and r["parallax_px"] >= limit]
    errs = [r["pitch_error_deg"] for r in ok]
    return {
        "pairs": len(ok),
        "of": len(rows),
        "median_deg": float(np.median(errs)) if errs else None,
        "p90_deg": float(np.percentile(errs, 90)) if errs else None,
        "max_deg": float(np.max(errs)) if errs else None,
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write the report; return the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    heights = (0.4,) if args.quick else (0.15, 0.4)
    pitches = (28.0,) if args.quick else (5.0, 15.0, 28.0, 40.0)
    steps = (0.01, 0.06) if args.quick else (0.002, 0.005, 0.01, 0.02, 0.04, 0.08, 0.12)
    turns = (0.0,) if args.quick else (0.0, 0.03, -0.03)
    started = time.perf_counter()
    rows = []
    for seed in (0, 1):
        for h in heights:
            for p in pitches:
                renderer = Renderer(open_floor(h, p, seed))
                rows += [measure(renderer, s, t) for s in steps for t in turns]
    elapsed = time.perf_counter() - started
    by_seed = {seed: [r for r in rows if r["seed"] == seed] for seed in (0, 1)}
    tables = {seed: bin_table(by_seed[seed]) for seed in (0, 1)}
    chosen = choose_limit(tables[0])
    report = {
        "pairs": len(rows),
        "elapsed_s": elapsed,
        "load": os.getloadavg(),
        "machine": platform.platform(),
        "chosen_min_parallax_px": chosen,
        "default_min_parallax_px": DEFAULT_MIN_PARALLAX_PX,
        "bins": {str(k): v for k, v in tables.items()},
        "at_default": {str(s): above(by_seed[s], DEFAULT_MIN_PARALLAX_PX) for s in (0, 1)},
        "flow_failed": {
            str(s): sum(r["result"] == "flow failed" for r in by_seed[s]) for s in (0, 1)
        },
        "failed_where": sorted(
            {
                f"{r['height_m']:g} m high, {100 * r['step_m']:g} cm steps"
                for r in rows
                if r["result"] == "flow failed"
            }
        ),
        "rows": rows,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "benchmarks-normal.json").write_text(json.dumps(report, indent=1) + "\n")
    (args.out / "benchmarks-normal.md").write_text(markdown(report))
    print(markdown(report))
    return 0


def _f(v: float | None) -> str:
    return "–" if v is None else f"{v:.2f}"


def markdown(report: dict[str, Any]) -> str:
    """Return the report as Markdown."""
    lines = [
        "# Ground normal: camera pitch from a fitted floor homography",
        "",
        "Measured by `python benchmarks/normal.py --out docs` (see its docstring for the scenes):",
        f"{report['pairs']} rendered frame pairs in {report['elapsed_s']:.0f} s "
        f"(load average {report['load'][0]:.1f} on 2 cores shared with other sessions).",
        "",
        "Pitch error by parallax bin (degrees; seed 0 chooses the limit, seed 1 reports it):",
        "",
        "| parallax (px) | pairs s0 | median s0 | p90 s0 | max s0 | pairs s1 | median s1 | p90 s1 | max s1 |",  # noqa: E501
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for b0, b1 in zip(report["bins"]["0"], report["bins"]["1"], strict=True):
        hi = "∞" if b0["to_px"] > 1e8 else f"{b0['to_px']:g}"
        lines.append(
            f"| {b0['from_px']:g}–{hi} | {b0['pairs']} | {_f(b0['median_deg'])} | "
            f"{_f(b0['p90_deg'])} | {_f(b0['max_deg'])} | {b1['pairs']} | "
            f"{_f(b1['median_deg'])} | {_f(b1['p90_deg'])} | {_f(b1['max_deg'])} |"
        )
    chosen = report["chosen_min_parallax_px"]
    d = report["at_default"]
    failed = report["flow_failed"]
    lines += [
        "",
        f"Flow failures (fitted homography over {MAX_FIT_ERROR_PX:g} px from the true one, "
        f"not in the table): seed 0 {failed['0']}, seed 1 {failed['1']} of "
        f"{report['pairs'] // 2} pairs each, at {'; '.join(report['failed_where'])}.",
        "",
        f"Chosen on seed 0: the smallest bin edge from which the 90th percentile stays under "
        f"{LIMIT_DEG:g}°: **{_f(chosen)} px**; the default `DEFAULT_MIN_PARALLAX_PX` is "
        f"{report['default_min_parallax_px']:g} px.",
        "",
        "At the default limit (well-fitted pairs kept of all pairs, pitch error median / p90 /"
        " max):",
        f"- seed 0: {d['0']['pairs']} of {d['0']['of']}, {_f(d['0']['median_deg'])} / "
        f"{_f(d['0']['p90_deg'])} / {_f(d['0']['max_deg'])}°",
        f"- seed 1: {d['1']['pairs']} of {d['1']['of']}, {_f(d['1']['median_deg'])} / "
        f"{_f(d['1']['p90_deg'])} / {_f(d['1']['max_deg'])}°",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
