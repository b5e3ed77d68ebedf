"""The zero-to-jupyterhub files (deploy/z2jh/) hold together with the package:
they cannot run here (no Kubernetes, no Docker daemon), so what can be checked
without them is: the values parse, request no more than they limit, open the
launcher, cull idle servers and name the image the Dockerfile builds, and that
image installs the extra that carries jupyter-server-proxy, whose entry point
names an importable function."""

from __future__ import annotations

import importlib
import re

import tomllib
import yaml

from tests.deploy.processes import ROOT

Z2JH = ROOT / "deploy" / "z2jh"


def _bytes(quantity: str) -> float:
    number, unit = re.fullmatch(r"([0-9.]+)([KMGT]?)i?", quantity).groups()
    return float(number) * 1024 ** "_KMGT".index(unit or "_")


def test_values_request_within_limits_open_the_launcher_and_cull() -> None:
    values = yaml.safe_load((Z2JH / "values.yaml").read_text())
    user = values["singleuser"]
    assert 0 < user["cpu"]["guarantee"] <= user["cpu"]["limit"]
    assert 0 < _bytes(user["memory"]["guarantee"]) <= _bytes(user["memory"]["limit"])
    assert user["defaultUrl"] in ("/lab", "/balance-lab/")
    assert "--idle-suspend" in user["extraEnv"]["BALANCE_LAB_ARGS"]
    assert values["cull"]["enabled"] and values["cull"]["timeout"] > 0
    dockerfile = (Z2JH / "Dockerfile").read_text()
    assert user["image"]["name"] in dockerfile  # the build line names the image
    assert re.search(r"^FROM quay\.io/jupyter/", dockerfile, re.M)


def test_the_image_installs_the_proxy_and_the_entry_point_resolves() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert '".[jupyter]"' in (Z2JH / "Dockerfile").read_text()
    assert any(
        d.startswith("jupyter-server-proxy")
        for d in project["optional-dependencies"]["jupyter"]
    )
    target = project["entry-points"]["jupyter_serverproxy_servers"]["balance-lab"]
    module, function = target.split(":")
    settings = getattr(importlib.import_module(module), function)()
    command = settings["command"](port=8123, base_url="/user/alice/")
    assert command[command.index("--api-port") + 1] == "8123"
    assert command[command.index("--root-path") + 1] == "/user/alice/balance-lab"
    view_port = command[command.index("--viser-port") + 1]
    assert command[command.index("--view-url") + 1] == f"../proxy/{view_port}/"
    assert settings["launcher_entry"]["title"] == "Balance lab"
