"""auvlog: shared core (channels, MCAP, MAVLink link, run folders, CLI).

Imports neither :mod:`sim` nor :mod:`replay`; the CLI loads them lazily. The applications
on top of everything (the ``*_cmd`` command modules, :mod:`auvlog.campaign`) live here
too but are not imported by the core.
"""

__version__ = "0.1.0"
