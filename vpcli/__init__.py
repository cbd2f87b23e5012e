"""vpcli: robot navigation by visual potential, offline, from camera logs."""

__version__ = "0.1.0"
