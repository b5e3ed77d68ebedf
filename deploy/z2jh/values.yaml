# zero-to-jupyterhub (the JupyterHub Helm chart) values for a class on the balance
# lab: every student logs in to the hub, gets their own Jupyter server in their own
# pod (KubeSpawner), and in it their own lab behind the "Balance lab" launcher
# (jupyter-server-proxy: /user/<name>/balance-lab/, the 3-D view at
# /user/<name>/proxy/<port>/). NOT RUN HERE: no Kubernetes cluster on the project's
# machines; what is tested is the same lab under JupyterHub with a local spawner
# (tests/deploy/test_jupyterhub.py). Install:
#   helm upgrade --install balance-lab jupyterhub/jupyterhub -f deploy/z2jh/values.yaml
# Every figure below says where it comes from (README, "Classroom deployment" and
# "Class on JupyterHub"; measured on the project's 2-core Intel Xeon VM).

hub:
  config:
    JupyterHub:
      # the name students type: the lab accepts it as Host and Origin
      # (server/app/jupyter_proxy.py passes it as --allowed-host/--allowed-origin)
      public_url: https://hub.example.org
      # the campus login goes here (e.g. authenticator_class: generic-oauth and
      # its settings, with Authenticator.allowed_users or the campus groups):
      # never the test authenticators a fresh chart or the tests use

singleuser:
  image:
    # deploy/z2jh/Dockerfile: the Jupyter minimal-notebook image + this package
    # and jupyter-server-proxy (the repository's Dockerfile has no Jupyter)
    name: registry.example.org/balance-lab-singleuser
    tag: "0.1.0"
  # JupyterLab opens on its launcher, with the "Balance lab" tile; use
  # "/balance-lab/" to open each student's lab at once
  defaultUrl: /lab
  extraEnv:
    # the lab suspends after 5 min without a viewer or a request (0.2 % of a core
    # for the server, 0.05 % for the simulation while suspended: bench_idle), and
    # resumes within 0.1-0.3 s on the next viewer or request
    BALANCE_LAB_ARGS: "--idle-suspend 300"
    MALLOC_ARENA_MAX: "2"
  cpu:
    # an active lab at real time, nobody watching: 0.21 core per simulated
    # second with 8 labs on a 2-core Intel Xeon VM, 0.13-0.15 on an AMD EPYC VM
    # (up to 12 labs); with its student's 3-D view open 0.34-0.37 core (Intel)
    # and 0.24-0.31 (AMD) (bench_capacity 2026-12-18 and 2026-12-24, README "How
    # many labs per machine"); watched and scripted (20 viewers + 50 requests/s)
    # 0.70-0.84 core (bench_load, earlier); the Jupyter server itself is idle
    # most of the time.
    # The guarantee is the watched figure; the limit lets a lab catch up.
    guarantee: 0.4
    limit: 1.0
  memory:
    # a lab's RSS: 593 MiB suspended (server 142 + simulation 330 + two analysis
    # workers 121: bench_idle), 515-550 MiB for server + simulation after a 300 s
    # soak of every action (README Tests); the Jupyter server with JupyterLab
    # and jupyter-server-proxy 92 MiB (measured idle); an equilibrium analysis
    # may take more for a moment
    guarantee: 1G
    limit: 2G
  storage:
    # the lab keeps nothing on disk; the student's notebooks do
    capacity: 1Gi
  startTimeout: 300

# stop the Jupyter servers (and the labs in them) of students gone for an hour;
# proxied requests and the 3-D view's websocket count as activity
# (jupyter-server-proxy reports them to the hub). Between 5 min and 1 h an unused
# lab only holds its memory: it is suspended (BALANCE_LAB_ARGS above).
cull:
  enabled: true
  timeout: 3600
  every: 300

scheduling:
  userScheduler:
    enabled: true   # pack the pods on few nodes (the chart's default)
