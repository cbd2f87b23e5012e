"""vpcli: robot navigation by visual potential, offline, from camera logs.

The Python API (docs/api.md): ``vpcli.analyze(input, out=...)`` writes a run folder as
``vpcli analyze`` does; ``vpcli.frames(input)`` yields the per-frame results in memory.
Its names are imported on first use, so that ``import vpcli`` (and the CLI) start fast.
"""

from __future__ import annotations

import importlib
import logging
import os
from typing import TYPE_CHECKING, Any

# Library code logs to the "vpcli" logger and stays quiet unless the application configures
# logging; the command line installs its own stderr handler (-v/--verbose, --debug).
logging.getLogger("vpcli").addHandler(logging.NullHandler())

# OpenCV prints its own warnings (``[ WARN ] ... TIFFRGBAImageOK``) on stderr; vpcli reports
# every failure itself, so they are off unless the user sets OPENCV_LOG_LEVEL.
os.environ.setdefault("OPENCV_LOG_LEVEL", "OFF")

__version__ = "0.1.0"

if TYPE_CHECKING:
    from vpcli.analysis import OutputOptions
    from vpcli.api import FrameResults, analyze, frames
    from vpcli.config import PipelineParams, load_params
    from vpcli.core.records import FrameResult, Status
    from vpcli.errors import VpcliError
    from vpcli.run import RunSummary
    from vpcli.sinks.control_series import COLUMNS, control_row
    from vpcli.sources import FrameSelection, SourceOptions

_PUBLIC = {
    "analyze": "vpcli.api",
    "frames": "vpcli.api",
    "FrameResults": "vpcli.api",
    "OutputOptions": "vpcli.analysis",
    "PipelineParams": "vpcli.config",
    "load_params": "vpcli.config",
    "FrameResult": "vpcli.core.records",
    "Status": "vpcli.core.records",
    "VpcliError": "vpcli.errors",
    "RunSummary": "vpcli.run",
    "COLUMNS": "vpcli.sinks.control_series",
    "control_row": "vpcli.sinks.control_series",
    "FrameSelection": "vpcli.sources",
    "SourceOptions": "vpcli.sources",
}
"""Each public name and the module that defines it."""

__all__ = [
    "COLUMNS",
    "FrameResult",
    "FrameResults",
    "FrameSelection",
    "OutputOptions",
    "PipelineParams",
    "RunSummary",
    "SourceOptions",
    "Status",
    "VpcliError",
    "__version__",
    "analyze",
    "control_row",
    "frames",
    "load_params",
]


def __getattr__(name: str) -> Any:
    """Import a public name from its module on first use."""
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'vpcli' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """List the module's names, the lazily imported ones included."""
    return sorted({*globals(), *_PUBLIC})
