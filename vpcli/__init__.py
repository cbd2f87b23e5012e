"""vpcli: robot navigation by visual potential, offline, from camera logs."""

import logging
import os

# Library code logs to the "vpcli" logger and stays quiet unless the application configures
# logging; the command line installs its own stderr handler (-v/--verbose, --debug).
logging.getLogger("vpcli").addHandler(logging.NullHandler())

# OpenCV prints its own warnings (``[ WARN ] ... TIFFRGBAImageOK``) on stderr; vpcli reports
# every failure itself, so they are off unless the user sets OPENCV_LOG_LEVEL.
os.environ.setdefault("OPENCV_LOG_LEVEL", "OFF")

__version__ = "0.1.0"
