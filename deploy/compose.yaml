# The classroom deployment: one lab (simulation + 3-D view + API) per student, one
# reverse proxy in front; only the proxy publishes ports. Not run in the project's
# tests (no Docker daemon there); the proxies' files are: tests/deploy.
#
#   cd deploy
#   mkdir -m 700 -p secrets
#   for s in s01 s02; do python3 -c 'import secrets; print(secrets.token_urlsafe(16))' > secrets/$s.token; done
#   chmod 644 secrets/*.token          # the lab runs as uid 10001 in its container
#   LAB_SITE=lab.example.org docker compose --profile caddy up -d --build
#   # or: NGINX_SERVER_NAME=lab.example.org docker compose --profile nginx up -d --build
#
# Student 1: https://lab.example.org/s01/ (landing page, /s01/docs, /s01/api/...) and
# /s01/view/ (the 3-D view); the teacher gives them secrets/s01.token.
# Add a student: a service s03 like s02 (its --root-path /s03, its secret), and the
# s03 block in Caddyfile or nginx/default.conf.template.
name: balance-lab

x-lab: &lab
  build:
    context: ..
  image: balance-lab
  init: true
  restart: unless-stopped               # the lab exits with 1 when its simulation keeps dying
  cpus: 0.8                             # see "How many simulations per machine" in README.md
  mem_limit: 1g

services:
  s01:
    <<: *lab
    command: [--host, 0.0.0.0, --root-path, /s01, --view-url, view/, --auto-reset, "3",
              --token-file, /run/secrets/s01_token,
              --allowed-host, "${LAB_SITE:-lab.example.org}",     # the Host the proxy passes on
              --allowed-origin, "${LAB_SITE:-lab.example.org}"]   # the page the view is opened from
    secrets: [s01_token]
  s02:
    <<: *lab
    command: [--host, 0.0.0.0, --root-path, /s02, --view-url, view/, --auto-reset, "3",
              --token-file, /run/secrets/s02_token,
              --allowed-host, "${LAB_SITE:-lab.example.org}",     # the Host the proxy passes on
              --allowed-origin, "${LAB_SITE:-lab.example.org}"]   # the page the view is opened from
    secrets: [s02_token]

  caddy:
    profiles: [caddy]
    image: caddy:2
    restart: unless-stopped
    depends_on: [s01, s02]
    ports: ["80:80", "443:443"]
    environment:
      LAB_SITE: ${LAB_SITE:-lab.example.org}   # a public name: Caddy gets the certificate
    volumes:
      - ./Caddyfile:/etc/caddy/Caddyfile:ro
      - caddy_data:/data

  nginx:
    profiles: [nginx]
    image: nginx:1.27
    restart: unless-stopped
    depends_on: [s01, s02]
    ports: ["80:80"]                    # with TLS: "443:443", NGINX_LISTEN "443 ssl", certs
    environment:                        # the image fills /etc/nginx/templates/*.template
      NGINX_LISTEN: "80"
      NGINX_SERVER_NAME: ${NGINX_SERVER_NAME:-_}
      S01_API: s01:8000
      S01_VIEW: s01:8080
      S02_API: s02:8000
      S02_VIEW: s02:8080
    volumes:
      - ./nginx/default.conf.template:/etc/nginx/templates/default.conf.template:ro

secrets:
  s01_token:
    file: ./secrets/s01.token
  s02_token:
    file: ./secrets/s02.token

volumes:
  caddy_data:
