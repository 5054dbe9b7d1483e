"""Network addresses: loopback by default, and the HOST:PORT form of the command line.

Every socket of the project binds ``LOOPBACK`` unless told otherwise (a SIL pair, the
ground-station link, the Rerun servers); another address is the user's explicit choice.
"""

from __future__ import annotations

import ipaddress

#: Where every socket binds by default.
LOOPBACK = "127.0.0.1"


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def parse_hostport(text: str) -> tuple[str, int]:
    """``"127.0.0.1:14550"`` or ``"udp:127.0.0.1:14550"`` -> (host, port)."""
    t = text.removeprefix("udp:").removeprefix("udpout:")
    host, _, port = t.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)
