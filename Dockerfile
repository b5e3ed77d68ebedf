# The balance lab in a container: the same install as `make demo`, run as a non-root
# user, bound to 0.0.0.0 inside the container (publish the ports to choose who can
# reach it). Not built in the project's CI (no Docker daemon there).
#   docker build -t balance-lab .
#   docker run --rm -p 127.0.0.1:8000:8000 -p 127.0.0.1:8080:8080 balance-lab
#   docker run ... balance-lab --host 0.0.0.0 --token-file /run/secrets/token   # flags
FROM python:3.11-slim-bookworm

RUN apt-get update && apt-get install -y --no-install-recommends make \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --create-home --uid 10001 --user-group lab

WORKDIR /app
COPY pyproject.toml constraints.txt README.md Makefile ./
COPY server ./server
COPY models ./models
COPY scenarios ./scenarios
COPY web ./web
# installed as root, so the lab's user can read the code but not change it;
# compiled now, since that user cannot write __pycache__ under /app
RUN make install && .venv/bin/python -m compileall -q server

# MALLOC_ARENA_MAX: glibc's per-thread malloc arenas grew RSS in steps when
# scenarios were loaded again and again (+19 % over 9 rounds, live objects constant);
# two arenas keep it flat (benchmarks/bench_load.py soak).
ENV PYTHONUNBUFFERED=1 MALLOC_ARENA_MAX=2
USER lab
EXPOSE 8000 8080
# /api/health is 200 while the simulation runs, 503 while it does not; loading
# TALOS and starting the simulation process takes a few seconds (more on a loaded
# machine), so failures in the first minute do not count. Keep the API on 8000.
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["/app/.venv/bin/python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4)"]
ENTRYPOINT ["/app/.venv/bin/python", "-m", "server"]
CMD ["--host", "0.0.0.0", "--api-port", "8000", "--viser-port", "8080"]
