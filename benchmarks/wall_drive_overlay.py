"""Draw the rendered wall drive's plane at a few frames, with and without ``ground.rival_first``.

``python benchmarks/wall_drive_overlay.py --out docs`` writes ``method-wall-drive.png``
(docs/method.md, step 6): the scene of ``benchmarks/quality.py``, processed at the defaults.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import quality

from vpcli.config import PipelineParams
from vpcli.core import Pipeline

FRAMES = (32, 34, 36, 37)
SETTINGS = (("rival_first (default)", {}), ("without rival_first", {"ground.rival_first": False}))


def panels(params: PipelineParams, scene: quality.Scene) -> dict[int, tuple[np.ndarray, ...]]:
    """Return (gray, plane, truth) at the processed size for each frame of FRAMES."""
    pipeline = Pipeline(params, layers=True)
    out = {}
    for k, image in enumerate(scene.images):
        r = pipeline.step(image, frame_index=k, timestamp_ns=k * 100_000_000)
        if k in FRAMES and r is not None and r.layers is not None:
            plane = r.layers.dominant_plane > 0
            size = (plane.shape[1], plane.shape[0])
            truth = cv2.resize(scene.masks[k], size, interpolation=cv2.INTER_NEAREST) > 0
            gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
            out[k] = (cv2.resize(gray, size, interpolation=cv2.INTER_AREA), plane, truth)
    return out


def main(argv: list[str] | None = None) -> int:
    """Render the scene, run both settings and save the picture."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs"))
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    spec = next(s for s in quality.SPECS if s.name == "wall-drive")
    scene = quality.render_scene(spec, 40)
    green, red = np.array([0.1, 0.9, 0.1]), np.array([0.9, 0.1, 0.1])
    fig, axes = plt.subplots(len(SETTINGS), len(FRAMES), figsize=(4 * len(FRAMES), 8.4))
    for i, (label, overrides) in enumerate(SETTINGS):
        found = panels(PipelineParams().with_overrides(overrides), scene)
        for j, k in enumerate(FRAMES):
            gray, plane, truth = found[k]
            rgb = np.stack([gray] * 3, -1).astype(float) / 255.0
            shown = rgb.copy()
            shown[plane] = 0.5 * rgb[plane] + 0.5 * green
            shown[~plane] = 0.6 * rgb[~plane] + 0.4 * red
            iou = float((plane & truth).sum()) / max(1, int((plane | truth).sum()))
            ax = axes[i, j]
            ax.imshow(shown, extent=(0, plane.shape[1], plane.shape[0], 0))
            ax.contour(truth.astype(float), levels=[0.5], colors="yellow", linewidths=1.0)
            ax.set_title(
                f"{label}\nframe {k}: floor {100 * truth.mean():.0f} % of view, IoU {iou:.2f}",
                fontsize=9,
            )
            ax.set_xlabel("x (px)")
            ax.set_ylabel("y (px)")
    handles = [
        Patch(color=green, label="dominant plane"),
        Patch(color=red, label="obstacle"),
        Patch(color="yellow", label="truth (floor) outline"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=3)
    fig.suptitle("Rendered wall drive (benchmarks/quality.py), processed at the defaults")
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    args.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out / "method-wall-drive.png", dpi=80)
    print(f"wrote {args.out / 'method-wall-drive.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
