"""JupyterHub as a real process for tests/deploy/test_jupyterhub.py: the hub with
its proxy configurable-http-proxy (npm), a local spawner that starts each user's
Jupyter server as a process of this user (SimpleLocalProcessSpawner), and the
test authenticator (DummyAuthenticator with one shared password). Users log in
through the hub's own login form, as a browser does.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import httpx
import tomllib

from benchmarks.lab_process import free_port, stop_process
from tests.deploy.processes import ROOT, clean_environment, wait_until_up

PASSWORD = "classroom-test-password"
ENTRY_GROUP = "jupyter_serverproxy_servers"


def hub_proxy_binary() -> str | None:
    """configurable-http-proxy (``make test`` installs it with npm)."""
    return shutil.which("configurable-http-proxy")


def entry_point_path(workdir: Path) -> Path | None:
    """A folder that declares pyproject.toml's jupyter-server-proxy entry point,
    for a checkout whose editable install predates it (pip reads the entry points
    at install time); None when the installed package already declares it."""
    from importlib.metadata import entry_points

    if entry_points(group=ENTRY_GROUP, name="balance-lab"):
        return None
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    entries = project["project"]["entry-points"][ENTRY_GROUP]
    info = workdir / "entry" / "balance_lab_entry-0.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: balance-lab-entry\nVersion: 0.0\n"
    )
    (info / "entry_points.txt").write_text(
        f"[{ENTRY_GROUP}]\n"
        + "".join(f"{name} = {value}\n" for name, value in entries.items())
    )
    return info.parent


class Hub:
    """JupyterHub on a free port of 127.0.0.1 with ``users``."""

    def __init__(self, workdir: Path, users: tuple[str, ...]) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.workdir = workdir
        self.users = users
        self.log_path = workdir / "hub.log"
        for user in users:
            (workdir / "home" / user).mkdir(parents=True)
        bindir = Path(sys.executable).parent
        config = workdir / "jupyterhub_config.py"
        config.write_text(
            "c = get_config()  # noqa\n"
            f"c.JupyterHub.bind_url = {self.url + '/'!r}\n"
            f"c.JupyterHub.hub_bind_url = 'http://127.0.0.1:{free_port()}'\n"
            f"c.ConfigurableHTTPProxy.api_url = 'http://127.0.0.1:{free_port()}'\n"
            f"c.ConfigurableHTTPProxy.command = [{hub_proxy_binary()!r}]\n"
            "c.ConfigurableHTTPProxy.should_start = True\n"
            f"c.JupyterHub.db_url = 'sqlite:///{workdir}/hub.sqlite'\n"
            f"c.JupyterHub.cookie_secret_file = '{workdir}/cookie_secret'\n"
            f"c.JupyterHub.pid_file = '{workdir}/hub.pid'\n"
            "c.JupyterHub.cleanup_servers = True\n"
            "c.JupyterHub.authenticator_class = 'dummy'\n"
            f"c.DummyAuthenticator.password = {PASSWORD!r}\n"
            f"c.Authenticator.allowed_users = {set(users)!r}\n"
            "c.JupyterHub.spawner_class = 'simple'\n"
            f"c.SimpleLocalProcessSpawner.home_dir_template = "
            f"{str(workdir / 'home' / '{username}')!r}\n"
            f"c.Spawner.cmd = [{str(bindir / 'jupyterhub-singleuser')!r}]\n"
            # CI runs as root; Jupyter refuses root without --allow-root
            "c.Spawner.args = ['--ServerApp.open_browser=False', '--allow-root']\n"
            "c.Spawner.start_timeout = 120\n"
            "c.Spawner.http_timeout = 120\n"
            "c.Spawner.default_url = '/lab'\n"
            # a lab that sleeps after 30 s unused, so a slow test never leaves two
            # simulations running for nothing
            "c.Spawner.environment = {'BALANCE_LAB_ARGS': '--idle-suspend 30'}\n"
        )
        extra = entry_point_path(workdir)
        env = clean_environment(HOME=str(workdir))
        path = [str(bindir), os.environ.get("PATH", "")]
        env["PATH"] = os.pathsep.join(path)
        if extra is not None:
            env["PYTHONPATH"] = os.pathsep.join([str(extra), env["PYTHONPATH"]])
        self.env = env
        self.args = [str(bindir / "jupyterhub"), "-f", str(config)]
        self.proc: subprocess.Popen | None = None

    def start(self, timeout: float = 90.0) -> Hub:
        with self.log_path.open("wb") as log:
            self.proc = subprocess.Popen(
                self.args, cwd=self.workdir, env=self.env, stdout=log, stderr=log
            )
        wait_until_up(f"{self.url}/hub/health", timeout, self.proc, self.log_path)
        return self

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def stop(self) -> None:
        """SIGTERM: the hub stops the users' servers (cleanup_servers), which stop
        their labs; whatever is left of its tree is killed by pid."""
        stop_process(self.proc, timeout=30.0)

    def login(self, user: str) -> httpx.Client:
        """An HTTP client with the user's hub session, logged in by the form."""
        client = httpx.Client(base_url=self.url, timeout=60.0, follow_redirects=True)
        page = client.get("/hub/login")
        page.raise_for_status()
        xsrf = re.search(r'name="_xsrf"\s+value="([^"]+)"', page.text)
        form = {"username": user, "password": PASSWORD}
        if xsrf:
            form["_xsrf"] = xsrf.group(1)
        # not followed: the hub would redirect to /hub/spawn and start the server
        answer = client.post("/hub/login", data=form, follow_redirects=False)
        assert answer.status_code == 302, (answer.status_code, answer.text[-500:])
        assert any(c.name == "jupyterhub-session-id" for c in client.cookies.jar)
        return client

    def start_server(self, client: httpx.Client, user: str, timeout: float) -> None:
        """Start the user's Jupyter server through the hub's REST API, with the
        user's own session (the hub's xsrf cookie as the header), and wait until
        the hub says it is ready."""
        xsrf = client.cookies.get("_xsrf", path="/hub/") or ""
        headers = {"X-XSRFToken": xsrf, "Referer": f"{self.url}/hub/home"}
        answer = client.post(f"/hub/api/users/{user}/server", headers=headers)
        assert answer.status_code in (201, 202), (answer.status_code, answer.text)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            model = client.get(f"/hub/api/users/{user}", headers=headers).json()
            server = model.get("servers", {}).get("")
            if server and server.get("ready"):
                return
            time.sleep(0.5)
        raise AssertionError(
            f"{user}'s server not ready in {timeout} s: {self.log()[-3000:]}"
        )
