"""The lab as a ``jupyter-server-proxy`` server of a student's Jupyter server.

JupyterHub gives every student a Jupyter server behind the hub's login; with
jupyter-server-proxy installed next to this package, that server lists a *Balance
lab* launcher (pyproject.toml: the ``jupyter_serverproxy_servers`` entry point
``balance-lab`` → :func:`setup_balance_lab`). Opening it starts the student's own
``python -m server`` on first use and proxies ``/user/<name>/balance-lab/`` to
its API port (the landing page, ``/docs``, ``/api/...``).

jupyter-server-proxy gives a server one port (``{port}``). The lab's 3-D view is
viser's own server on a second port, so :func:`lab_command` picks a free one and
the landing page links the view through jupyter-server-proxy's port route,
``/user/<name>/proxy/<viser port>/`` (localhost ports are allowed there by
default), websocket included. Both routes sit behind the Jupyter server's own
authentication: only the student (and the hub's admins) reach them.

The hub forwards the browser's ``Host`` and ``Origin`` unchanged; when the hub
has a public URL (``JUPYTERHUB_PUBLIC_URL``, set by the spawner from the hub's
``public_url``), its host name is passed as ``--allowed-host`` and
``--allowed-origin``. ``BALANCE_LAB_ARGS`` adds options (split like a shell line),
e.g. ``--idle-suspend 600``.
"""

from __future__ import annotations

import os
import shlex
import socket
import sys
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

NAME = "balance-lab"
"""The server's name: its path under the user's URL and the entry point's name."""
TITLE = "Balance lab"
ICON = Path(__file__).with_name("balance_lab_icon.svg")
START_TIMEOUT = 180.0
"""Seconds jupyter-server-proxy waits for the lab to answer (it loads the robot
models and starts its simulation process: ~10–20 s, more on a loaded machine)."""


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def public_names(public_url: str | None) -> list[str]:
    """``--allowed-host`` / ``--allowed-origin`` for the hub's public URL (none
    when it is only a path, as when the hub has no ``public_url`` set)."""
    if not public_url:
        return []
    parts = urlsplit(public_url)
    if not parts.hostname:
        return []
    origin = f"{parts.scheme or 'https'}://{parts.netloc}"
    return ["--allowed-host", parts.hostname, "--allowed-origin", origin]


def lab_command(port: int, base_url: str) -> list[str]:
    """The command jupyter-server-proxy runs (it fills in ``port`` and
    ``base_url``, the user's server prefix such as ``/user/alice/``)."""
    view_port = _free_port()
    prefix = base_url.rstrip("/") + "/" + NAME
    return [
        sys.executable,
        "-m",
        "server",
        "--api-port",
        str(port),
        "--viser-port",
        str(view_port),
        "--root-path",
        prefix,
        # from /user/<name>/balance-lab/ to /user/<name>/proxy/<view port>/
        "--view-url",
        f"../proxy/{view_port}/",
        "--log-level",
        "warning",
        *public_names(os.environ.get("JUPYTERHUB_PUBLIC_URL")),
        *shlex.split(os.environ.get("BALANCE_LAB_ARGS", "")),
    ]


def setup_balance_lab() -> dict[str, Any]:
    """jupyter-server-proxy's server settings for the lab (the entry point)."""
    return {
        "command": lab_command,
        "timeout": START_TIMEOUT,
        "absolute_url": False,  # the prefix is stripped; --root-path restores it
        "new_browser_tab": True,
        "launcher_entry": {
            "enabled": True,
            "title": TITLE,
            "icon_path": str(ICON),
            "category": "Notebook",
        },
    }
