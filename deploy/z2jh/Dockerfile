# The single-user image of a class on JupyterHub (deploy/z2jh/values.yaml): the
# Jupyter docker stacks' minimal-notebook image (JupyterLab and jupyterhub-singleuser,
# as the chart expects) with the balance lab and jupyter-server-proxy added, so each
# student's JupyterLab shows the "Balance lab" launcher (server/app/jupyter_proxy.py).
# The repository's own Dockerfile is the lab alone, without Jupyter: not usable here.
# Not built in the project's CI (no Docker daemon there). Build from the repo root:
#   docker build -f deploy/z2jh/Dockerfile -t registry.example.org/balance-lab-singleuser:0.1.0 .
FROM quay.io/jupyter/minimal-notebook:python-3.11

USER root
# the code read-only for the students (owned by root), the models and scenarios
# beside it (server/core/paths.py finds them from the package's place)
WORKDIR /opt/balance-lab
COPY pyproject.toml constraints.txt README.md ./
COPY server ./server
COPY models ./models
COPY scenarios ./scenarios
COPY web ./web
# the lab's own dependencies pinned as the suite passed with them; Jupyter's stay the
# base image's (the constraints pin the test versions of jupyterlab & co. too, so
# they are left out here)
RUN grep -viE '^(jupyter|notebook|tornado|traitlets|ipykernel|ipython|pyzmq)' \
        constraints.txt > /tmp/lab-constraints.txt \
    && pip install --no-cache-dir -c /tmp/lab-constraints.txt -e ".[jupyter]" \
    && python -m compileall -q server \
    && rm /tmp/lab-constraints.txt
ENV MALLOC_ARENA_MAX=2 \
    BALANCE_LAB_ARGS="--idle-suspend 300"
USER ${NB_UID}
WORKDIR /home/${NB_USER}
