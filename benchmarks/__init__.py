"""Benchmarks: scripts that print figures (speed, memory); none of them is a test.

Run them through the ``stare bench`` command, e.g. ``stare bench parser``.
"""
