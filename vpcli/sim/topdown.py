"""The top-down map view of a simulation in a Rerun recording (entities under ``map/``).

The simulator adds :func:`map_view` to the blueprint of the product's Rerun sink
(``RerunSink(..., views=[map_view()])``) and logs these entities through its recording.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import rerun as rr
import rerun.blueprint as rrb

from vpcli.sim.loop import StepRecord
from vpcli.sim.maps import EnvMap

ENTITY_MAP = "map"
"""Root of the top-down map, robot pose and path."""
ENTITY_MAP_IMAGE = "map/image"
"""The environment map (gray: 0 obstacle, 255 floor), pixel coordinates of the map image."""
ENTITY_MAP_ROBOT = "map/robot"
"""The robot: a circle of its radius at its position."""
ENTITY_MAP_HEADING = "map/heading"
"""The robot's heading as an arrow."""
ENTITY_MAP_PATH = "map/path"
"""The path travelled so far."""
ENTITY_MAP_COLLISION = "map/collision"
"""Where the robot touched an obstacle, if it did."""
ENTITY_MAP_MEMORY = "map/memory"
"""The side memory's points: where the robot remembers obstacles standing (sim.memory)."""

MEMORY_COLOUR = (150, 60, 200)
"""The side memory's points, and the robot at a step the memory refused."""


def map_view() -> rrb.Spatial2DView:
    """Return the blueprint view of the map (placed beside the camera and field views)."""
    return rrb.Spatial2DView(name="map", origin=ENTITY_MAP)


class TopDownLogger:
    """Logs the map once and the robot and its path every step."""

    def __init__(self, rec: rr.RecordingStream, env: EnvMap, *, radius_m: float) -> None:
        self.rec = rec
        self.env = env
        self.radius_px = radius_m / env.metres_per_pixel
        self._path: list[tuple[float, float]] = []
        image = np.where(env.occupied, 0, 255).astype(np.uint8)
        rec.log(ENTITY_MAP_IMAGE, rr.Image(image, color_model="L", draw_order=0.0), static=True)

    def log(
        self,
        record: StepRecord,
        *,
        remembered_m: npt.NDArray[np.float64] | None = None,
        refused: bool = False,
    ) -> None:
        """Log one step (call after the recording's time is set), with the side memory's
        points (world frame, metres) when the robot has one."""
        c, r = self.env.to_pixel(record.x_m, record.y_m)
        if remembered_m is not None:
            mpp, rows = self.env.metres_per_pixel, self.env.occupied.shape[0]
            pixels = np.column_stack([remembered_m[:, 0] / mpp, rows - remembered_m[:, 1] / mpp])
            self.rec.log(
                ENTITY_MAP_MEMORY,
                rr.Points2D(pixels, radii=[0.5], colors=[MEMORY_COLOUR], draw_order=2.5),
            )
        self._path.append((c, r))
        self.rec.log(
            ENTITY_MAP_PATH,
            rr.LineStrips2D([self._path], colors=[(30, 90, 230)], radii=[0.6], draw_order=2.0),
        )
        colour = (230, 40, 40) if record.collided else MEMORY_COLOUR if refused else (255, 160, 0)
        self.rec.log(
            ENTITY_MAP_ROBOT,
            rr.Points2D([(c, r)], radii=[self.radius_px], colors=[colour], draw_order=3.0),
        )
        length = 2.0 * self.radius_px
        # map rows grow downwards while world y grows upwards
        vec = (length * math.cos(record.heading_rad), -length * math.sin(record.heading_rad))
        self.rec.log(
            ENTITY_MAP_HEADING,
            rr.Arrows2D(
                origins=[(c, r)], vectors=[vec], colors=[(0, 0, 0)], radii=[0.8], draw_order=4.0
            ),
        )
        if record.collided:
            self.rec.log(
                ENTITY_MAP_COLLISION,
                rr.Points2D(
                    [(c, r)],
                    radii=[self.radius_px * 1.3],
                    colors=[(230, 0, 0)],
                    labels=["collision"],
                    draw_order=5.0,
                ),
            )
