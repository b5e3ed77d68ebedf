# Two commands do all the set-up on a fresh machine:
#   make demo   install everything into .venv/ and start the demo (localhost)
#   make test   install everything (plus test extras, Debian chromium, nginx, caddy) and run the suite
# Other targets: make bench, make lint, make clean.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
ARGS ?=

.PHONY: demo test bench lint chromium hub-proxy install install-test clean

demo: $(STAMP)
	$(PY) -m server $(ARGS)

# the suite on both cores of a CI machine (pytest-xdist; a file's tests stay on one
# worker, so its lab fixtures are shared); WORKERS=0 runs it in this process
WORKERS ?= 2
test: $(TEST_STAMP) chromium hub-proxy
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -n $(WORKERS) --dist loadfile $(ARGS)

bench: $(TEST_STAMP)
	$(PY) -m benchmarks $(ARGS)

lint: $(TEST_STAMP)
	$(VENV)/bin/lint-imports
	$(VENV)/bin/ruff check server tests benchmarks
	$(VENV)/bin/ruff format --check server tests benchmarks

install: $(STAMP)
install-test: $(TEST_STAMP)

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml constraints.txt | $(VENV)/bin/python
	$(PY) -m pip install --quiet -c constraints.txt -e .
	touch $@

$(TEST_STAMP): pyproject.toml constraints.txt | $(VENV)/bin/python
	$(PY) -m pip install --quiet -c constraints.txt -e ".[test]"
	touch $(STAMP) $@

# Debian packages the tests run: chromium for the browser tests (never `playwright
# install`: no downloads), nginx and caddy for the reverse-proxy tests (tests/deploy).
# Only the missing ones are installed (nginx lives in /usr/sbin, often off PATH).
TEST_DEBS := chromium nginx caddy
chromium:
	@missing=""; for p in $(TEST_DEBS); do \
	  command -v $$p >/dev/null 2>&1 || [ -x /usr/sbin/$$p ] || missing="$$missing $$p"; \
	done; \
	[ -z "$$missing" ] || { \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing >/dev/null; }

# JupyterHub's proxy, configurable-http-proxy (npm: Node comes with Debian's nodejs),
# for tests/deploy/test_jupyterhub.py; installed only when it is missing.
CHP_VERSION := 5.3.0
hub-proxy:
	@command -v configurable-http-proxy >/dev/null 2>&1 || { \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  command -v npm >/dev/null 2>&1 || { $$SUDO apt-get update -qq && \
	    DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq nodejs npm >/dev/null; }; \
	  $$SUDO npm install -g --silent configurable-http-proxy@$(CHP_VERSION); }

clean:
	rm -rf $(VENV) .pytest_cache test-artifacts *.egg-info
