"""Command line: ``python -m server`` (or ``balance-lab``) starts the demo."""

from __future__ import annotations

import argparse
import ipaddress
import logging
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

from server.core.access_token import validate_token
from server.core.errors import BalanceLabError
from server.core.idle import DEFAULT_IDLE_SUSPEND
from server.core.log_limits import limit_client_caused_logs
from server.robot.config import load_robot_config
from server.scenarios.loading import DEFAULT_SCENARIO, scenario_names
from server.sim.pacing import check_factor

if TYPE_CHECKING:  # the simulation process imports this module again (spawn): the
    # servers' imports stay inside the functions, which it does not need
    from server.app.lab import LabConfig


def parse_args(argv: list[str] | None = None) -> LabConfig:
    """The lab's configuration from the command line (exits on invalid flags)."""
    parser = argparse.ArgumentParser(
        prog="balance-lab",
        description="Browser-based humanoid balance lab (TALOS, GIWC balancing).",
    )
    # one flat option list (no argparse groups): --help reads as it always did
    _add_server_arguments(parser)
    _add_simulation_arguments(parser)
    _add_classroom_arguments(parser)
    _add_origin_arguments(parser)
    _add_process_arguments(parser)
    args = parser.parse_args(argv)
    from server.app.lab import LabConfig

    _validate(parser, args)
    logging.basicConfig(
        level=args.log_level.upper(),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    limit_client_caused_logs()  # a client's garbage frames must not fill the disk
    return LabConfig(
        host=args.host,
        api_port=args.api_port,
        viser_port=args.viser_port,
        realtime_factor=args.realtime_factor,
        scenario=args.scenario,
        variant=args.variant,
        auto_reset=args.auto_reset,
        token=args.token,
        root_path=args.root_path.rstrip("/"),
        view_url=args.view_url,
        sim_process=not args.in_process,
        allowed_hosts=tuple(args.allowed_host),
        allowed_origins=tuple(args.allowed_origin),
        idle_suspend=args.idle_suspend,
    )


def _add_server_arguments(parser: argparse.ArgumentParser) -> None:
    """Where the servers listen: --host, --api-port, --viser-port."""
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help=(
            "interface to bind (default 127.0.0.1; 0.0.0.0 exposes the demo to "
            "the network, without authentication)"
        ),
    )
    parser.add_argument(
        "--api-port", type=int, default=8000, help="FastAPI port (default 8000)"
    )
    parser.add_argument(
        "--allowed-host",
        action="append",
        default=[],
        metavar="NAME",
        help=(
            "a Host name the API answers to besides localhost, 127.0.0.1, [::1] "
            "and --host (a reverse proxy's name; repeatable); others get 400"
        ),
    )
    parser.add_argument(
        "--viser-port",
        type=int,
        default=8080,
        help="viser 3-D view port (default 8080)",
    )


def _add_simulation_arguments(parser: argparse.ArgumentParser) -> None:
    """What is simulated: --realtime-factor, --scenario, --variant, --auto-reset."""
    parser.add_argument(
        "--realtime-factor",
        type=float,
        default=1.0,
        help="simulated seconds per wall second; 0 = as fast as possible (default 1.0)",
    )
    parser.add_argument(
        "--scenario",
        default=DEFAULT_SCENARIO,
        choices=scenario_names(),
        help="scenario to load (default standing)",
    )
    parser.add_argument(
        "--variant",
        default="talos",
        choices=list(load_robot_config().variants),
        help="robot model variant (default talos, the stock robot)",
    )
    parser.add_argument(
        "--auto-reset",
        type=float,
        default=None,
        metavar="SECONDS",
        help="reset this many simulated seconds after a fall (default: never)",
    )


def _add_classroom_arguments(parser: argparse.ArgumentParser) -> None:
    """A lecture behind a reverse proxy: --token, --root-path, --view-url."""
    # the token's sources (one flag at most, else LAB_TOKEN; see _read_token):
    # --token shows in `ps`, LAB_TOKEN in /proc/<pid>/environ, a file or standard
    # input in neither
    sources = parser.add_mutually_exclusive_group()
    sources.add_argument(
        "--token",
        default=None,
        metavar="TOKEN",
        help=(
            "shared lecture token: state-changing API requests and the GUI controls "
            "need it, watching does not (default: --token-file, --token-stdin or "
            "$LAB_TOKEN, else no token); visible to every local user in `ps`"
        ),
    )
    sources.add_argument(
        "--token-file",
        default=None,
        metavar="PATH",
        help="read the lecture token from the first line of this file",
    )
    sources.add_argument(
        "--token-stdin",
        action="store_true",
        help="read the lecture token from one line of standard input",
    )
    parser.add_argument(
        "--root-path",
        default="",
        metavar="PREFIX",
        help="URL prefix a reverse proxy serves the API under, e.g. /s01",
    )
    parser.add_argument(
        "--idle-suspend",
        type=float,
        default=DEFAULT_IDLE_SUSPEND,
        metavar="SECONDS",
        help=(
            "suspend the simulation after this many seconds without a viewer or an "
            "API request (GET /api/health does not count); the next one resumes "
            f"it where it stopped; 0 = never (default {DEFAULT_IDLE_SUSPEND:g})"
        ),
    )
    parser.add_argument(
        "--view-url",
        default=None,
        metavar="URL",
        help=(
            "where the landing page links the 3-D view, e.g. view/ behind a reverse "
            "proxy (default: this host at --viser-port)"
        ),
    )


def _add_origin_arguments(parser: argparse.ArgumentParser) -> None:
    """Browsers the 3-D view accepts: --allowed-origin (repeatable)."""
    parser.add_argument(
        "--allowed-origin",
        action="append",
        default=[],
        metavar="ORIGIN",
        help=(
            "another browser origin the 3-D view's websocket accepts, e.g. a "
            "reverse proxy's host name (lab.example.org) or origin "
            "(https://lab.example.org); this machine's are always accepted"
        ),
    )


def _add_process_arguments(parser: argparse.ArgumentParser) -> None:
    """Debugging: --in-process, --log-level."""
    parser.add_argument(
        "--in-process",
        action="store_true",
        help=(
            "run the simulation in the server's own process (debugging); by default "
            "it runs in a child process, off the GIL of the views and the API"
        ),
    )
    parser.add_argument(
        "--log-level", default="info", choices=["debug", "info", "warning", "error"]
    )


def _validate(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Range checks argparse cannot express; ``parser.error`` exits with status 2."""
    try:
        check_factor(args.realtime_factor)
    except ValueError as exc:
        parser.error(f"--{exc}".replace("realtime_factor", "realtime-factor", 1))
    if args.auto_reset is not None and not (0 <= args.auto_reset <= 3600):
        parser.error("--auto-reset must be a delay in [0, 3600] s")
    if not (args.idle_suspend == 0 or 1 <= args.idle_suspend <= 86400):
        parser.error(
            f"--idle-suspend must be 0 (never) or a delay in [1, 86400] s, "
            f"got {args.idle_suspend:g}"
        )
    args.token = _read_token(parser, args)
    _validate_origins(parser, args.allowed_origin)


TOKEN_VARIABLE = "LAB_TOKEN"
"""The environment variable that may carry the lecture token."""


def _read_token(
    parser: argparse.ArgumentParser, args: argparse.Namespace
) -> str | None:
    """The lecture token from --token, --token-file or --token-stdin (the flags
    exclude each other), else from $LAB_TOKEN; None if none is given.

    An empty token is refused (exit 2), never taken for "no token": a deployment
    that meant to set one must not start open. Messages never quote the token.
    """
    if args.token_file is not None:
        source = f"--token-file {args.token_file}"
        try:
            lines = Path(args.token_file).read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            parser.error(f"{source}: cannot read the token file ({exc})")
        token = lines[0].strip() if lines else ""
    elif args.token_stdin:
        source = "--token-stdin"
        if sys.stdin is None:
            parser.error(f"{source}: there is no standard input")
        if sys.stdin.isatty():
            import getpass

            token = getpass.getpass("lecture token: ").strip()
        else:
            token = sys.stdin.readline().strip()
    elif args.token is not None:
        source, token = "--token", args.token
    elif TOKEN_VARIABLE in os.environ:
        source, token = f"${TOKEN_VARIABLE}", os.environ[TOKEN_VARIABLE]
    else:
        return None
    if not token.strip():
        parser.error(
            f"{source}: the lecture token is empty; give 8 to 256 printable ASCII "
            f"characters without spaces, or no token source at all for an open lab"
        )
    try:
        return validate_token(token)
    except BalanceLabError as exc:
        parser.error(f"{source}: {exc}")


def _forget_environment_token() -> None:
    """Drop $LAB_TOKEN from this process's environment once it has been read:
    the simulation process (and anything else started from here) does not inherit
    it, and, best effort (glibc), its value is overwritten where the kernel shows
    the environment the process started with (/proc/<pid>/environ)."""
    if TOKEN_VARIABLE not in os.environ:
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        libc.getenv.restype = ctypes.c_void_p
        libc.getenv.argtypes = [ctypes.c_char_p]
        value = libc.getenv(TOKEN_VARIABLE.encode())
        if value:
            ctypes.memset(value, 0, len(ctypes.string_at(value)))
    except (OSError, AttributeError, TypeError):  # not glibc: the unset must do
        pass
    del os.environ[TOKEN_VARIABLE]  # unsetenv: children no longer inherit it


def _is_loopback(host: str) -> bool:
    """Does ``host`` keep the servers on this machine (127.0.0.0/8, ::1, localhost)?"""
    if host.lower() in ("localhost", "localhost."):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: it may resolve to any interface
        return False


def _warn_if_exposed(host: str, token: str | None, ports: tuple[int, int]) -> None:
    """A loud warning on stderr when the lab listens beyond this machine without
    a token (it still starts: an open lab on a trusted LAN is allowed)."""
    if token is not None or _is_loopback(host):
        return
    bar = "!" * 78
    lines = [
        bar,
        f"WARNING: the lab listens on {host} (ports {ports[0]} and {ports[1]}) "
        "WITHOUT a lecture token.",
        "WARNING: ANYONE ON THE NETWORK who can reach these ports can drive the robot:",
        "WARNING: push it, reset it, pause it, load scenarios and change the "
        "controller.",
        "WARNING: give a token (--token-file PATH, --token-stdin or LAB_TOKEN), or "
        "bind 127.0.0.1.",
        bar,
    ]
    print("\n".join(lines), file=sys.stderr, flush=True)


def _validate_origins(parser: argparse.ArgumentParser, origins: list[str]) -> None:
    """--allowed-origin values are host names or origins (exits otherwise)."""
    from server.view.origin_check import normalise_allowed_origin

    for origin in origins:
        try:
            normalise_allowed_origin(origin)
        except BalanceLabError as exc:
            parser.error(f"--allowed-origin: {exc}")


class _Terminated(Exception):
    """SIGTERM, re-raised by uvicorn after its graceful shutdown."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise _Terminated


def main(argv: list[str] | None = None) -> int:
    import uvicorn

    from server.app.lab import BalanceLab

    config = parse_args(argv)
    _forget_environment_token()
    _warn_if_exposed(config.host, config.token, (config.api_port, config.viser_port))
    try:
        lab = BalanceLab(config)
    except BalanceLabError as exc:
        logging.getLogger("balance-lab").error("%s", exc)
        return 2
    lab.start()
    # uvicorn catches SIGINT/SIGTERM, shuts down, then re-raises the signal to the
    # handler that was there before it: ours, so that lab.stop() still runs.
    signal.signal(signal.SIGTERM, _on_sigterm)
    server = uvicorn.Server(
        uvicorn.Config(
            lab.app,
            host=config.host,
            port=config.api_port,
            log_level="warning",
            root_path=config.root_path,
        )
    )
    dead = _watch_simulation(lab, server)
    try:
        server.run()  # uvicorn owns SIGINT/SIGTERM: it returns after a shutdown
    except (KeyboardInterrupt, _Terminated):
        pass
    finally:
        lab.stop()
    return 1 if dead.is_set() else 0


def _watch_simulation(lab: object, server: object) -> threading.Event:
    """Stop the server (exit code 1) once its simulation is given up for good, so
    a supervisor (Docker, systemd, a hub) restarts the whole lab."""
    dead = threading.Event()

    def watch() -> None:
        while not getattr(server, "should_exit", False):
            if getattr(lab.sim, "given_up", False):  # type: ignore[attr-defined]
                logging.getLogger("balance-lab").error(
                    "the simulation process died too often: stopping the server"
                )
                dead.set()
                server.should_exit = True  # type: ignore[attr-defined]
                return
            time.sleep(0.5)

    threading.Thread(target=watch, name="lab-watch", daemon=True).start()
    return dead


if __name__ == "__main__":
    sys.exit(main())
