# The balance lab in a container: the same install as `make demo`, bound to 0.0.0.0
# inside the container (publish the ports to choose who can reach it).
#   docker build -t balance-lab .
#   docker run --rm -p 127.0.0.1:8000:8000 -p 127.0.0.1:8080:8080 balance-lab
FROM python:3.11-slim-bookworm

RUN apt-get update && apt-get install -y --no-install-recommends make \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml constraints.txt README.md Makefile ./
COPY server ./server
COPY models ./models
COPY scenarios ./scenarios
COPY web ./web
RUN make install

# MALLOC_ARENA_MAX: glibc's per-thread malloc arenas grew RSS in steps when
# scenarios were loaded again and again (+19 % over 9 rounds, live objects constant);
# two arenas keep it flat (benchmarks/bench_load.py soak).
ENV PYTHONUNBUFFERED=1 MALLOC_ARENA_MAX=2
EXPOSE 8000 8080
HEALTHCHECK --interval=30s --timeout=5s CMD .venv/bin/python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"
CMD ["make", "demo", "ARGS=--host 0.0.0.0 --api-port 8000 --viser-port 8080"]
