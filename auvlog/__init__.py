"""auvlog: the run record, channels, MCAP, MAVLink link and run folders (layer 2), and
the applications on top of everything: the command line (:mod:`auvlog.cli`) and
campaigns (:mod:`auvlog.campaign`). The layers: docs/architecture.md.
"""

__version__ = "0.1.0"
