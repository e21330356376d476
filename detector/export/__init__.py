"""Recordings in other tools' formats: ROS 2 bags (MCAP), plain CSV, TSB-AD's CSV.

``faultbed export`` (``detector/cli/export.py``) is the command line over these
modules; the formats, topics, units, origin and timestamps are in ``docs/export.md``.
"""
