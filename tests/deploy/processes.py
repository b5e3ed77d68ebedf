"""Real processes for the deployment tests: nginx and Caddy running the files of
deploy/ in front of labs (benchmarks/lab_process.LabProcess), and a raw websocket
viewer of viser. Every process is stopped by its own pid (SIGTERM, then SIGKILL).
"""

from __future__ import annotations

import asyncio
import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import httpx

from benchmarks.lab_process import LabProcess, free_port, stop_process
from benchmarks.viewer_clients import hello

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
NGINX_TEMPLATE = DEPLOY / "nginx" / "default.conf.template"
CADDYFILE = DEPLOY / "Caddyfile"


def clean_environment(**extra: str) -> dict[str, str]:
    """This process's environment without any LAB_TOKEN, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if k != "LAB_TOKEN"}
    env.update(PYTHONUNBUFFERED="1", MALLOC_ARENA_MAX="2")
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p
    )
    env.update(extra)
    return env


def wait_until_up(url: str, timeout: float, proc: subprocess.Popen, log: Path) -> None:
    """Poll ``url`` until it answers 2xx; fail with the log if ``proc`` exits."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(
                f"{proc.args[0]} exited ({proc.returncode}): {log.read_text()[-3000:]}"
            )
        try:
            if httpx.get(url, timeout=2.0).is_success:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise RuntimeError(
        f"{url} not up within {timeout:.0f} s: {log.read_text()[-3000:]}"
    )


def fill_template(text: str, values: dict[str, str]) -> str:
    """``text`` with every ``${NAME}`` replaced by ``values[NAME]`` — as envsubst with
    a list of names does; a name the test does not know is an error."""

    def one(match: re.Match[str]) -> str:
        name = match.group(1)
        if name not in values:
            raise KeyError(f"the template uses ${{{name}}}, the test does not set it")
        return values[name]

    return re.sub(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}", one, text)


def binary(name: str) -> str | None:
    """The path of a proxy binary (Debian puts nginx in /usr/sbin), or None."""
    return shutil.which(name) or next(
        (p for p in (f"/usr/sbin/{name}", f"/usr/bin/{name}") if Path(p).exists()),
        None,
    )


class Proxy:
    """nginx or Caddy on a free port in front of two labs, from deploy/'s files."""

    def __init__(self, kind: str, workdir: Path, labs: dict[str, LabProcess]) -> None:
        self.kind = kind
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.workdir = workdir
        workdir.mkdir(parents=True, exist_ok=True)
        workdir.chmod(0o755)  # nginx's workers (user nobody under root) write here
        self.log_path = workdir / "proxy.log"
        upstreams: dict[str, str] = {}
        for name, lab in labs.items():
            upstreams[f"{name.upper()}_API"] = f"127.0.0.1:{lab.api_port}"
            upstreams[f"{name.upper()}_VIEW"] = f"127.0.0.1:{lab.viser_port}"
        exe = binary(kind)
        assert exe is not None
        if kind == "nginx":
            self.args, self.env = self._nginx(exe, upstreams), clean_environment()
        else:
            self.args = [
                exe,
                "run",
                "--config",
                str(CADDYFILE),
                "--adapter",
                "caddyfile",
            ]
            self.env = clean_environment(
                **upstreams,
                LAB_SITE=f"http://127.0.0.1:{self.port}",
                CADDY_ADMIN=f"127.0.0.1:{free_port()}",
                XDG_DATA_HOME=str(workdir / "data"),
                XDG_CONFIG_HOME=str(workdir / "config"),
                HOME=str(workdir),
            )
        self.proc: subprocess.Popen | None = None

    def _nginx(self, exe: str, upstreams: dict[str, str]) -> list[str]:
        """The shipped template filled in, included by a minimal main config."""
        site = self.workdir / "lab.conf"
        site.write_text(
            fill_template(
                NGINX_TEMPLATE.read_text(),
                {
                    "NGINX_LISTEN": f"127.0.0.1:{self.port}",
                    "NGINX_SERVER_NAME": "_",
                    **upstreams,
                },
            )
        )
        w = self.workdir
        main = w / "nginx.conf"
        main.write_text(
            f"pid {w}/nginx.pid;\n"
            f"error_log {w}/error.log info;\n"
            "worker_processes 1;\n"
            "events { worker_connections 256; }\n"
            "http {\n"
            f"    access_log {w}/access.log;\n"
            f"    client_body_temp_path {w}/client_body;\n"
            f"    proxy_temp_path {w}/proxy;\n"
            f"    fastcgi_temp_path {w}/fastcgi;\n"
            f"    uwsgi_temp_path {w}/uwsgi;\n"
            f"    scgi_temp_path {w}/scgi;\n"
            f"    include {site};\n"
            "}\n"
        )
        return [exe, "-p", str(w), "-e", str(w / "error.log"), "-c", str(main),
                "-g", "daemon off;"]  # fmt: skip

    def start(self, timeout: float = 30.0) -> Proxy:
        with self.log_path.open("wb") as log:
            self.proc = subprocess.Popen(
                self.args, cwd=self.workdir, env=self.env, stdout=log, stderr=log
            )
        wait_until_up(f"{self.url}/", timeout, self.proc, self.log_path)
        return self

    def logs(self) -> str:
        """The proxy's own output and, for nginx, its access and error logs."""
        text = self.log_path.read_text(errors="replace")
        for name in ("access.log", "error.log"):
            path = self.workdir / name
            if path.exists():
                text += path.read_text(errors="replace")
        return text

    def stop(self) -> None:
        stop_process(self.proc)


def viser_stream(
    url: str, seconds: float, headers: dict[str, str] | None = None
) -> list[tuple[float, bytes]]:
    """Every message a raw viser websocket client at ``url`` (ws://...) receives in
    ``seconds``, with the subprotocol a browser sends (``viser-v<version>``), each
    with its arrival time since the connection opened [s]; ``headers``: extra
    handshake headers (a hub's session cookie)."""
    import viser
    import websockets

    async def run() -> list[tuple[float, bytes]]:
        received: list[tuple[float, bytes]] = []
        async with websockets.connect(
            url,
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,
            compression=None,
            open_timeout=30,
            additional_headers=headers,
        ) as ws:
            await ws.send(hello())
            start = time.monotonic()
            deadline = start + seconds
            while (left := deadline - time.monotonic()) > 0:
                try:
                    message = await asyncio.wait_for(ws.recv(), timeout=left)
                except TimeoutError:
                    break
                data = message if isinstance(message, bytes) else message.encode()
                received.append((time.monotonic() - start, data))
        return received

    return asyncio.run(run())
