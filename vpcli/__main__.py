"""Run the command-line interface with ``python -m vpcli``."""

from vpcli.cli import main

main()
