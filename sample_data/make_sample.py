"""Regenerate ``sample_data/room/``: a 5 s simulator clip with its ground-truth masks.

Run from the repository root: ``python sample_data/make_sample.py``. The robot runs the
visual-potential controller in closed loop (no errors) in ``maps/room.png`` for 50 steps
at 10 frames/s, 320x240, from a start pose that has the room's square box ahead on the
left. Writes ``camera.mp4`` (H.264), ``masks/<frame>.png`` (255 floor, 0 not floor) with
``masks/index.csv`` (frame index, timestamp_ns), and ``trajectory.csv``. Deterministic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vpcli.files import write_text_atomic
from vpcli.sim.files import MaskWriter, VideoWriter, trajectory_csv
from vpcli.sim.loop import SimParams, frame_timestamp_ns, run, sim_pipeline_params
from vpcli.sim.maps import Pose, load_map

HERE = Path(__file__).resolve().parent
STEPS = 50
DT_S = 0.1
START = Pose(2.2, 1.5, 0.75)
CLIP_SETTINGS: dict[str, object] = {
    "ground.select": "largest",
    "flow.direction": "forward",
    "confidence.fb_check": False,
    "confidence.texture_min": 0.0,
    "confidence.photometric": False,
    "plane.min_fraction": 0.5,
    "control.spot_turn_deg": 180.0,
    "control.force_speed_gain": 0.0,
}
"""The simulator's pipeline defaults the clip was made with (before 2026-12-15: the largest
plane and the paper's control law, without a turn on the spot), kept so that the clip and
the golden analysis made from it stay the same."""


def main() -> None:
    """Render the clip."""
    env = load_map(HERE / "maps" / "room.png")
    out = HERE / "room"
    masks_dir = out / "masks"
    masks_dir.mkdir(parents=True, exist_ok=True)
    for old in masks_dir.glob("*.png"):
        old.unlink()
    sim = SimParams(steps=STEPS, dt_s=DT_S, fallback="keep")
    params = sim_pipeline_params().with_overrides(CLIP_SETTINGS)
    records = []
    with VideoWriter(out / "camera.mp4", dt_s=DT_S) as video, MaskWriter(masks_dir) as masks:
        for step in run(env, sim, params, rng=np.random.default_rng(0), start=START):
            records.append(step.record)
            if step.frame is not None:
                k = step.record.step
                video.write(step.frame.image, k)
                masks.write(step.frame.floor_mask, k, frame_timestamp_ns(k, DT_S))
    write_text_atomic(out / "trajectory.csv", trajectory_csv(records))
    collided = records[-1].collided
    print(f"wrote {out}: {len(records)} frames, collided={collided}")


if __name__ == "__main__":
    main()
