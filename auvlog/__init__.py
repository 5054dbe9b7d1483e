"""auvlog: shared core (channels, MCAP, MAVLink link, run folders, CLI).

Imports neither :mod:`sim` nor :mod:`replay`; the CLI loads them lazily.
"""

__version__ = "0.1.0"
