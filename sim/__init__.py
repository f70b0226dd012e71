"""Simulation drivers, backends, reports and the ``siftrtl`` command line."""
