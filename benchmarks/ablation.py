"""What each piece of the ground finder and the flow confidence is worth, one switched off.

Runs the defaults, then the defaults with one piece off (docs/method.md, "Finding the
ground"), over the real clips of ../shared/realdata (benchmarks/realdata.py's measures) and
the rendered scenes of benchmarks/quality.py (mean IoU, worst scene, turn direction), and
writes docs/benchmarks-ablation.md.

    python benchmarks/ablation.py --out docs     # every frame; writes the page
    python benchmarks/ablation.py --quick        # a few frames per clip and scene, prints only

Without ../shared/realdata the real-footage columns are left out.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import quality
import realdata

from vpcli.config import PipelineParams

PIECES: dict[str, dict[str, object]] = {
    "defaults": {},
    "without the ground region": {"ground.use_region": False},
    "without continuity": {"ground.continuity": False},
    "without the horizon": {"ground.horizon": False},
    "without the vanishing-line cut": {"ground.vanishing_line_margin": 1.0},
    "without the normal": {"ground.normal": False},
    "telling inliers by the whole flow": {"ground.translational_parallax": False},
    "without the rival": {"ground.rival": False},
    "without the rival first": {"ground.rival_first": False},
    "ties by the share of the view": {"ground.tie_break": "share"},
    "without the prewarp": {"flow.prewarp": False},
    "the prewarp by the last pair's ground": {"flow.prewarp_lag_pairs": 1},
    "without the forward-backward check": {"confidence.fb_check": False},
    "without the texture check": {"confidence.texture_min": 0.0},
    "without the photometric test": {"confidence.photometric": False},
    "without the enclosed untrusted patches": {"confidence.enclosed_share": 0.0},
    "without the patches beyond the ground": {"plane.beyond_share": 0.0},
    "the largest plane instead of the ground": {"ground.select": "largest"},
}
"""The settings compared: the defaults, and each with one piece switched off."""

REAL_COLUMNS = (
    ("camvid", "iou_ground", "CamVid IoU ground"),
    ("camvid", "iou_road", "CamVid IoU road"),
    ("dashcam", "lane_plane", "dashcam lane plane"),
    ("dashcam", "sky_plane", "dashcam sky plane"),
    ("openbot", "lower_plane", "OpenBot lower half plane"),
    ("openbot", "top_plane", "OpenBot top rows plane"),
)


@dataclass
class Row:
    """The figures of one setting."""

    setting: str
    overrides: dict[str, object]
    real: dict[str, dict[str, float]] = field(default_factory=dict)
    """clip -> measure -> mean, plus 'ok' (share of frames with status ok)."""
    scenes_mean_iou: float = 0.0
    worst_scene: str = ""
    worst_scene_iou: float = 0.0
    turn_right: int = 0
    turn_frames: int = 0
    frames_per_s: float = 0.0
    """The core pipeline on the rendered scenes: 1 / the median time of a step."""


def measure(
    pieces: dict[str, dict[str, object]],
    *,
    real_limit: int | None,
    scene_frames: int,
    log: bool = True,
) -> list[Row]:
    """Run every setting over the real clips (when present) and the rendered scenes."""
    scenes = [
        quality.render_scene(spec, scene_frames) for spec in quality.SPECS if not spec.held_out
    ]
    clips = realdata.CLIPS if realdata.REALDATA.is_dir() else ()
    rows = []
    for name, overrides in pieces.items():
        params = PipelineParams().with_overrides(overrides)
        row = Row(name, dict(overrides))
        for clip in clips:
            acc, _ = realdata.run_clip(params, clip, limit=real_limit, overlay_at=-1)
            row.real[clip.name] = {k: acc.mean(k) for k in acc.measures}
            row.real[clip.name]["ok"] = acc.share_ok()
        per_scene = [quality.run_setting(params, s) for s in scenes]
        row.scenes_mean_iou = float(np.mean([r.mean_iou for r in per_scene]))
        worst = min(per_scene, key=lambda r: r.mean_iou)
        row.worst_scene, row.worst_scene_iou = worst.scene, worst.mean_iou
        row.turn_right = sum(r.turn_right for r in per_scene)
        row.turn_frames = sum(r.turn_frames for r in per_scene)
        steps = [t for r in per_scene for t in r.step_s]
        row.frames_per_s = 1.0 / float(np.median(steps)) if steps else 0.0
        rows.append(row)
        if log:
            real = " ".join(
                f"{c}:{m}={row.real[c][m]:.3f}" for c, m, _ in REAL_COLUMNS if c in row.real
            )
            print(
                f"{name:42s} {real} scenes={row.scenes_mean_iou:.3f} "
                f"worst={row.worst_scene}:{row.worst_scene_iou:.3f} "
                f"turn={row.turn_right}/{row.turn_frames}",
                flush=True,
            )
    return rows


def _processed(width_px: int, height_px: int) -> str:
    """Return the size the default pipeline processes a frame of this size at."""
    from vpcli.core import Pipeline

    scale = Pipeline(PipelineParams()).scale_for(width_px)
    return f"{round(width_px * scale)}x{round(height_px * scale)}"


def markdown(rows: list[Row], command: str) -> str:
    """Return the page: the table and how to read it."""
    real = [c for c in REAL_COLUMNS if rows and c[0] in rows[0].real]
    head = ["setting", *(label for _, _, label in real)]
    head += ["rendered mean IoU", "worst scene", "turn right", "frames/s"]
    lines = [
        "# What each piece is worth (`benchmarks/ablation.py`)",
        "",
        f"Produced by `{command}` on {time.strftime('%Y-%m-%d')}; machine: {realdata.machine()}.",
        "",
        "The defaults, then the defaults with one piece of the ground finder or of the flow",
        "confidence switched off (the pieces: [method.md](method.md#finding-the-ground); the",
        "parameters: [parameters.md](parameters.md)). Real footage: the clips and measures",
        "of [benchmarks.md](benchmarks.md#real-footage-benchmarksrealdatapy) (shares of the",
        "frames' pixels; the sky box and the OpenBot top rows should be low, the rest high).",
        f"Rendered: the {sum(not s.held_out for s in quality.SPECS)} scenes of "
        "`benchmarks/quality.py` (not its held-out ones), 40 frames each, mean IoU against",
        "the renderer's exact floor masks, and the turn direction where it is clear;",
        "frames/s: the core pipeline alone on the rendered scenes (320x240 processed at "
        f"{_processed(320, 240)}),",
        "1 / the median step, on a shared machine, the settings one after another: rows that",
        "do about the same work (without the normal, without the vanishing-line cut) show",
        "the noise, which can reach a fifth; only large ratios between rows mean much. The",
        "clips are not a held-out set (see benchmarks.md): read the rows as what each piece",
        "does, not as figures on unseen footage.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for row in rows:
        cells = [row.setting]
        cells += [f"{row.real[c][m]:.3f}" for c, m, _ in real]
        cells.append(f"{row.scenes_mean_iou:.3f}")
        cells.append(f"{row.worst_scene} ({row.worst_scene_iou:.3f})")
        share = row.turn_right / row.turn_frames if row.turn_frames else 0.0
        cells.append(f"{row.turn_right}/{row.turn_frames} ({100 * share:.1f} %)")
        cells.append(f"{row.frames_per_s:.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Settings (each over the defaults):",
        "",
    ]
    for row in rows[1:]:
        given = ", ".join(f"`{k} = {json.dumps(v)}`" for k, v in row.overrides.items())
        lines.append(f"- {row.setting}: {given}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the ablation; return the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="docs folder: writes benchmarks-ablation.md")
    parser.add_argument("--quick", action="store_true", help="6 frames per clip and scene")
    parser.add_argument("--json", type=Path, help="also write the figures as JSON")
    parser.add_argument(
        "--only", help="comma-separated setting names (default: all; see PIECES)", default=""
    )
    args = parser.parse_args(argv)
    pieces = PIECES
    if args.only:
        names = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = [n for n in names if n not in PIECES]
        if unknown:
            parser.error(f"unknown settings {unknown}; known: {list(PIECES)}")
        pieces = {n: PIECES[n] for n in names}
    rows = measure(
        pieces, real_limit=6 if args.quick else None, scene_frames=6 if args.quick else 40
    )
    if args.json is not None:
        args.json.write_text(json.dumps([r.__dict__ for r in rows], indent=2) + "\n")
    if args.out is not None and not args.quick:
        given = argv if argv is not None else sys.argv[1:]
        command = "python benchmarks/ablation.py " + shlex.join(given)
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "benchmarks-ablation.md").write_text(markdown(rows, command), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
