"""Host names as the lab compares them: the API's ``Host`` check
(server/api/request_guard.py) and the 3-D view's ``Origin`` check
(server/view/origin_check.py) read and compare names the same way.

Public API: :data:`LOCAL_HOSTS`, :data:`WILDCARD_HOSTS`, :func:`normalized_host`,
:func:`host_of`, :func:`is_ip`.
"""

from __future__ import annotations

import ipaddress

LOCAL_HOSTS = ("localhost", "127.0.0.1", "::1")
"""Names every lab answers to (this machine)."""
WILDCARD_HOSTS = ("", "0.0.0.0", "::")
"""Bind hosts meaning every interface: not names a client would use."""


def normalized_host(name: str) -> str:
    """A host name as compared: lower case, no trailing dot, IPv6 without
    brackets."""
    host = name.strip().lower().rstrip(".")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    return host


def host_of(text: str) -> str:
    """The name part of ``host``, ``host:port``, ``[v6]``, ``[v6]:port`` or a bare
    IPv6 address, normalized ("" for none)."""
    text = text.strip()
    if text.startswith("["):
        end = text.find("]")
        return normalized_host(text[1:end] if end > 0 else text)
    if text.count(":") == 1:  # host:port (a bare IPv6 address has more colons)
        text = text.split(":", 1)[0]
    return normalized_host(text)


def is_ip(host: str) -> bool:
    """Is ``host`` an IP address literal (v4 or v6, without brackets)?"""
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True
