"""Command line: ``python -m server`` (or ``balance-lab``) starts the demo."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from typing import TYPE_CHECKING

from server.core.access_token import validate_token
from server.core.errors import BalanceLabError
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
        allowed_origins=tuple(args.allowed_origin),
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
    parser.add_argument(
        "--token",
        default=os.environ.get("LAB_TOKEN") or None,
        metavar="TOKEN",
        help=(
            "shared lecture token: state-changing API requests and the GUI controls "
            "need it, watching does not (default: $LAB_TOKEN, else no token)"
        ),
    )
    parser.add_argument(
        "--root-path",
        default="",
        metavar="PREFIX",
        help="URL prefix a reverse proxy serves the API under, e.g. /s01",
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
    if args.token is not None:
        try:
            validate_token(args.token)
        except BalanceLabError as exc:
            parser.error(f"--token: {exc}")
    _validate_origins(parser, args.allowed_origin)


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
