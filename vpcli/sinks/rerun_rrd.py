"""Rerun sink: writes an analysis as an ``.rrd`` recording with a blueprint.

The recording has two timelines, :data:`TIMELINE_FRAME` (sequence: the frame index) and
:data:`TIMELINE_TIME` (timestamp: the frame's ``timestamp_ns`` on the input's time base),
and the entities named by the ``ENTITY_*`` constants; ``docs/rerun.md`` describes them.
The file is written under ``<path>.part`` and renamed to ``path`` once its footer is
written, so a file under the final name is always complete.
"""

from __future__ import annotations

import contextlib
import io
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from PIL import Image as PILImage

from vpcli.closing import ClosedOnExit
from vpcli.config import PipelineParams, params_to_toml
from vpcli.core.records import FloatArray, FrameResult, ImageU8, Layers, Status
from vpcli.errors import OutputError
from vpcli.files import part_path, publish
from vpcli.sinks.display import (
    ARROW_QUANTUM_PX,
    FORCE_ARROW_FRACTION_PER_UNIT,
    FORCE_ARROW_MAX_FRACTION,
    display_vectors,
    encode_jpeg,
    force_arrow,
    shown_fields,
)

APPLICATION_ID = "vpcli"
"""Rerun application id of every vpcli recording."""

TIMELINE_FRAME = "frame"
"""Sequence timeline: ``FrameResult.frame_index``."""
TIMELINE_TIME = "time"
"""Timestamp timeline: ``FrameResult.timestamp_ns`` (nanoseconds, the input's time base)."""

ENTITY_CAMERA = "camera"
"""Root of the camera view: image, dominant plane and control force."""
ENTITY_IMAGE = "camera/image"
"""The processed gray image, JPEG-encoded."""
ENTITY_PLANE = "camera/plane"
"""The dominant plane as a 1-bit palette PNG: green (translucent) plane, red obstacle."""
ENTITY_FORCE = "camera/force"
"""The control force p̄ as one arrow from the image centre."""
ENTITY_FIELD = "field"
"""Root of the vector fields, sampled on the display grid."""
ENTITY_GRADIENT = "field/gradient"
"""Gradient field g of the smoothed plane (repulsive), Arrows2D."""
ENTITY_POTENTIAL = "field/potential"
"""Potential field p (g minus the planar flow on the plane), Arrows2D."""
ENTITY_PLANAR_FLOW = "field/planar_flow"
"""Planar flow û of the fitted plane motion, Arrows2D."""
ENTITY_FORCE_X = "plots/force/force_x"
"""Control force, x component (a gap where the status is not ok)."""
ENTITY_FORCE_Y = "plots/force/force_y"
"""Control force, y component (a gap where the status is not ok)."""
ENTITY_THETA = "plots/theta_rad"
"""Angle of the control force from the robot's front, CCW positive (radians; gap if not ok)."""
ENTITY_TRANSLATION = "plots/motion/translation_m"
"""Translation command T (metres per frame; a gap where the status is not ok)."""
ENTITY_ROTATION = "plots/motion/rotation_rad"
"""Rotation command R, CCW positive (radians per frame; a gap where the status is not ok)."""
ENTITY_PLANE_FRACTION = "plots/plane_fraction"
"""Fraction of the image covered by the dominant plane (0..1)."""
ENTITY_PARAMS = "params"
"""The pipeline parameters as a TOML text document (static)."""

JPEG_QUALITY = 40
"""JPEG quality of the camera image (0..100); chosen with benchmarks/rrd_size.py (docs/rerun.md)."""
OBSTACLE_RGBA = (230, 40, 40, 100)
"""Colour of obstacle pixels in the plane overlay (RGBA)."""
PLANE_RGBA = (40, 210, 90, 56)
"""Colour of dominant-plane pixels in the plane overlay (RGBA)."""
__all__ = ["ARROW_QUANTUM_PX", "FORCE_ARROW_FRACTION_PER_UNIT", "FORCE_ARROW_MAX_FRACTION"]

_FLUSH_TIMEOUT_S = 60.0
_SERIES: tuple[tuple[str, str, tuple[int, int, int]], ...] = (
    (ENTITY_FORCE_X, "force_x", (230, 120, 30)),
    (ENTITY_FORCE_Y, "force_y", (40, 140, 230)),
    (ENTITY_THETA, "θ (rad)", (200, 60, 200)),
    (ENTITY_TRANSLATION, "T (m per frame)", (40, 180, 80)),
    (ENTITY_ROTATION, "R (rad per frame)", (220, 60, 60)),
    (ENTITY_PLANE_FRACTION, "plane fraction", (120, 120, 120)),
)


class RerunSink(ClosedOnExit):
    """Writes FrameResults with their layers to an ``.rrd`` file; a context manager."""

    def __init__(
        self,
        path: Path,
        *,
        recording_name: str,
        params: PipelineParams,
        views: Sequence[rrb.View] = (),
        images_every: int = 1,
    ) -> None:
        """Open ``<path>.part`` for writing and log the static parts and the blueprint.

        ``images_every`` N logs the image layers (camera image, plane, fields) of every N-th
        written frame only, starting with the first; the force arrow and plots keep every frame.
        ``views`` are more views of the first row, after the camera and field views: a caller
        that logs its own entities through :attr:`recording` shows them there (the simulator's
        map).
        """
        if images_every < 1:
            raise ValueError("images_every must be at least 1")
        self.path = Path(path)
        self.part_path = part_path(self.path)
        self.params = params
        self.views = tuple(views)
        self.images_every = images_every
        self._closed = False
        self._written = 0
        self._origins: FloatArray | None = None
        try:
            self.part_path.unlink(missing_ok=True)
            # No time-based flushing: chunk boundaries then depend on the data alone.
            self._rec = rr.RecordingStream(
                APPLICATION_ID,
                batcher_config=rr.ChunkBatcherConfig(
                    flush_tick=1e6, flush_num_bytes=1 << 20, flush_num_rows=1 << 30
                ),
            )
            self._rec.set_log_time_enabled(False)
            self._rec.save(self.part_path)
            self._rec.send_recording_name(recording_name)
            self._blueprint_sent = False  # sent with the first frame, framed on its image
            self._log_static()
        except Exception as exc:
            self._abandon()
            raise OutputError(f"cannot write {self.path}: {exc}") from None

    def __enter__(self) -> RerunSink:
        """Return the open sink."""
        return self

    @property
    def recording(self) -> rr.RecordingStream:
        """The recording stream, for a caller's own entities (the simulator's ``map/...``)."""
        return self._rec

    def blueprint(self, image_size: tuple[int, int] | None = None) -> rrb.Blueprint:
        """Return the layout: camera and field views (and :attr:`views`), then the time series.

        With ``image_size`` (width, height) the camera and field views are framed on the
        image, so arrows reaching past its border do not shrink it in its panel.
        """
        bounds = None
        if image_size is not None:
            w, h = image_size
            bounds = rrb.VisualBounds2D(x_range=[0.0, float(w)], y_range=[0.0, float(h)])
        camera = rrb.Spatial2DView(name="camera", origin=ENTITY_CAMERA, visual_bounds=bounds)
        field = rrb.Spatial2DView(
            name="potential field",
            origin="/",
            contents=[f"+ /{ENTITY_PLANE}", f"+ /{ENTITY_FIELD}/**"],
            visual_bounds=bounds,
        )
        spatial: list[rrb.View] = [camera, field, *self.views]
        plots = [
            rrb.TimeSeriesView(name="control force", origin="plots/force"),
            rrb.TimeSeriesView(name="θ (rad)", contents=[f"+ /{ENTITY_THETA}"]),
            rrb.TimeSeriesView(name="T (m per frame)", contents=[f"+ /{ENTITY_TRANSLATION}"]),
            rrb.TimeSeriesView(name="R (rad per frame)", contents=[f"+ /{ENTITY_ROTATION}"]),
            rrb.TimeSeriesView(name="plane fraction", contents=[f"+ /{ENTITY_PLANE_FRACTION}"]),
        ]
        return rrb.Blueprint(
            rrb.Vertical(
                rrb.Horizontal(*spatial),
                rrb.Horizontal(*plots),
                row_shares=[3, 1],
            ),
            rrb.TimePanel(timeline=TIMELINE_FRAME),
            collapse_panels=False,
        )

    def set_time(self, frame_index: int, timestamp_ns: int) -> None:
        """Set both timelines for the data logged next."""
        self._rec.set_time(TIMELINE_FRAME, sequence=int(frame_index))
        self._rec.set_time(TIMELINE_TIME, timestamp=np.datetime64(int(timestamp_ns), "ns"))

    def write(self, result: FrameResult) -> None:
        """Log one frame: image, plane, fields, force arrow and the scalar series."""
        if self._closed:
            raise OutputError(f"cannot write {self.path}: the sink is closed")
        layers = result.layers
        if layers is None:
            raise ValueError("RerunSink needs results with layers (Pipeline(layers=True))")
        try:
            if not self._blueprint_sent:
                h, w = layers.image.shape[:2]
                self._send_blueprint((w, h))
            self.set_time(result.frame_index, result.timestamp_ns)
            if self._written % self.images_every == 0:
                self._log_images(layers)
                self._log_fields(layers)
            self._log_force(result, layers)
            self._log_scalars(result)
        except Exception as exc:
            raise OutputError(f"cannot write {self.path}: {exc}") from None
        self._written += 1

    def close(self) -> None:
        """Flush, write the footer and rename the file into place; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            try:
                if not self._blueprint_sent:
                    self._send_blueprint(None)
                self._rec.flush(timeout_sec=_FLUSH_TIMEOUT_S)
            finally:
                self._rec.disconnect()  # closes the file sink: writes the footer
            publish(self.path)
        except Exception as exc:
            raise OutputError(f"cannot write {self.path}: {exc}") from None

    def _send_blueprint(self, image_size: tuple[int, int] | None) -> None:
        """Send the blueprint (once), active and default."""
        self._rec.send_blueprint(self.blueprint(image_size), make_active=True, make_default=True)
        self._blueprint_sent = True

    def _abandon(self) -> None:
        """Close the stream after a failed open and remove the partial file."""
        self._closed = True
        rec = getattr(self, "_rec", None)
        if rec is not None:
            with contextlib.suppress(Exception):  # best effort on an error path
                rec.disconnect()
        self.part_path.unlink(missing_ok=True)

    def _log_static(self) -> None:
        """Log the annotation context, draw orders, colours, series styles and parameters."""
        rec = self._rec
        rec.log(ENTITY_IMAGE, rr.EncodedImage.from_fields(draw_order=0.0), static=True)
        rec.log(ENTITY_PLANE, rr.EncodedImage.from_fields(draw_order=1.0), static=True)
        field_styles = (
            (ENTITY_PLANAR_FLOW, (70, 160, 255), 2.0),
            (ENTITY_GRADIENT, (255, 170, 40), 3.0),
            (ENTITY_POTENTIAL, (255, 255, 255), 4.0),
        )
        for entity, color, order in field_styles:
            rec.log(
                entity,
                rr.Arrows2D.from_fields(colors=[color], radii=[0.6], draw_order=order),
                static=True,
            )
        rec.log(
            ENTITY_FORCE,
            rr.Arrows2D.from_fields(
                colors=[(255, 230, 0)], radii=[2.5], draw_order=10.0, show_labels=True
            ),
            static=True,
        )
        for entity, name, color in _SERIES:
            rec.log(entity, rr.SeriesLines(colors=[color], names=[name]), static=True)
        rec.log(
            ENTITY_PARAMS,
            rr.TextDocument(params_to_toml(self.params), media_type="text/plain"),
            static=True,
        )

    def _log_images(self, layers: Layers) -> None:
        """Log the gray image as JPEG and the dominant plane as a palette PNG."""
        jpeg = encode_jpeg(layers.image, JPEG_QUALITY)
        self._rec.log(ENTITY_IMAGE, rr.EncodedImage.from_fields(blob=jpeg, media_type="image/jpeg"))
        png = plane_png(layers.dominant_plane)
        self._rec.log(ENTITY_PLANE, rr.EncodedImage.from_fields(blob=png, media_type="image/png"))

    def _log_fields(self, layers: Layers) -> None:
        """Log the planar flow, gradient and potential arrows; origins only when they change."""
        origins, vectors, _scale = shown_fields(layers, self.params.field.grid_step_px)
        new_grid = self._origins is None or not np.array_equal(origins, self._origins)
        for entity, name in (
            (ENTITY_PLANAR_FLOW, "planar_flow"),
            (ENTITY_GRADIENT, "gradient"),
            (ENTITY_POTENTIAL, "potential"),
        ):
            if new_grid:
                self._rec.log(
                    entity, rr.Arrows2D.from_fields(vectors=vectors[name], origins=origins)
                )
            else:
                self._rec.log(entity, rr.Arrows2D.from_fields(vectors=vectors[name]))
        self._origins = origins

    def _log_force(self, result: FrameResult, layers: Layers) -> None:
        """Log the control force as one arrow from the image centre, labelled with theta."""
        h, w = layers.image.shape[:2]
        fx, fy, theta = _force(result)
        label = (
            f"θ {math.degrees(theta):+.1f}°, |p| {math.hypot(fx, fy):.2f}"
            if result.status is Status.OK
            else str(result.status.value)
        )
        dx, dy = force_arrow(fx, fy, w, h)
        self._rec.log(
            ENTITY_FORCE,
            rr.Arrows2D.from_fields(
                origins=[(w / 2.0, h / 2.0)],
                vectors=display_vectors(np.array([[dx, dy]], np.float32), 1.0),
                labels=[label],
            ),
        )

    def _log_scalars(self, result: FrameResult) -> None:
        """Log the force, theta, T, R and plane fraction series; a gap in the first four unless ok.

        A frame without a command (status not ok) logs a ``Clear`` on the force, θ, T and R
        series, which breaks their lines: such frames are never drawn as "go straight" (0).
        """
        cmd = result.command
        if result.status is Status.OK:
            command = (cmd.force_x, cmd.force_y, cmd.theta_rad, cmd.translation_m, cmd.rotation_rad)
            for (entity, _, _), value in zip(_SERIES[:5], command, strict=True):
                self._rec.log(entity, rr.Scalars(_finite(value)))
        else:
            for entity, _, _ in _SERIES[:5]:
                self._rec.log(entity, rr.Clear(recursive=False))
        self._rec.log(ENTITY_PLANE_FRACTION, rr.Scalars(_finite(result.plane_fraction)))


def _finite(value: float) -> float:
    """Return value, or 0.0 when it is NaN or infinite."""
    return float(value) if math.isfinite(value) else 0.0


def _force(result: FrameResult) -> tuple[float, float, float]:
    """Return the plotted (force_x, force_y, theta_rad): zeros unless the status is ok."""
    if result.status is not Status.OK:
        return 0.0, 0.0, 0.0
    cmd = result.command
    return _finite(cmd.force_x), _finite(cmd.force_y), _finite(cmd.theta_rad)


def plane_png(plane: ImageU8) -> bytes:
    """Return the plane as a 1-bit palette PNG: PLANE_RGBA where set, OBSTACLE_RGBA elsewhere."""
    image = PILImage.fromarray((plane > 0).astype(np.uint8), mode="P")
    image.putpalette([*OBSTACLE_RGBA[:3], *PLANE_RGBA[:3]])
    out = io.BytesIO()
    image.save(
        out,
        format="PNG",
        bits=1,
        optimize=True,
        transparency=bytes([OBSTACLE_RGBA[3], PLANE_RGBA[3]]),
    )
    return out.getvalue()
