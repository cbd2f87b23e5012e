"""Outputs: CSV, MCAP and Rerun; each a context manager that finalises its file."""
