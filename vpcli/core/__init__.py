"""Pure computation: numpy arrays and parameter records in, result records out."""

from vpcli.core.pipeline import Pipeline
from vpcli.core.records import FrameResult, Layers, MotionCommand, Status

__all__ = ["FrameResult", "Layers", "MotionCommand", "Pipeline", "Status"]
