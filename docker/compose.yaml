# Simulator, agent and logger as three containers talking over Zenoh.
#
#   docker-compose -f docker/compose.yaml up --build       (Compose v1; `docker compose` with the v2 plugin)
#   docker-compose -f docker/compose.yaml ps               (each daemon's health: `pug status --check`)
#   docker-compose -f docker/compose.yaml run --rm tools log stats /logs/R1.mcap
#   docker-compose -f docker/compose.yaml run --rm tools status --connect tcp/agent:7447   (every process:
#       a tool is a Zenoh client, and the daemon it connects to answers for all it is linked to)
#   docker-compose -f docker/compose.yaml down             (stops and removes them; the log volume stays)
#
# Zenoh peers, multicast scouting off, explicit endpoints by service name: every service listens on
# 7447 in its own container and connects to the ones listed before it, so the three form a full mesh
# (Zenoh peers do not relay for each other).  Peers retry a connect that fails, so start order does not
# matter.  The daemons keep running after the robot arrives, until stopped.  The log is written to the
# `logs` volume.  Each daemon's health check asks it, as a Zenoh client on its own listening endpoint,
# whether it answers with healthy loops; a daemon that exits with an error is restarted.
#
# Not secured: anyone on the `pug` network could publish controls.  Each daemon passes --insecure, since
# protected mode refuses to listen beyond loopback without a security configuration; that is acceptable
# only because this bridge network is private to the project.  compose.secure.yaml is the secured
# variant (mutual TLS and access control per role, docs/security.md).
x-pug: &pug
  image: ${PUG_IMAGE:-pug:local}      # the script of the tests builds its own tag
  build:
    context: ..
    dockerfile: docker/Dockerfile
    args:
      BASE: ${PUG_BASE:-python:3.11-slim}
      PIP_ARGS: ${PUG_PIP_ARGS:-}
  pull_policy: build          # no registry is needed once the base image is there
  init: true                  # forwards SIGTERM and SIGINT, so every daemon stops cleanly
  stop_grace_period: 10s
  networks: [pug]

x-health: &health             # the timing of every daemon's health check (its `test` is per daemon)
  interval: 10s
  timeout: 10s
  retries: 3
  start_period: 30s

services:
  logger:
    <<: *pug
    # a new file per start: /logs/R1.mcap, then R1-1.mcap, R1-2.mcap, ... (never one over another);
    # after a crash, `run --rm tools log recover /logs/R1-N.mcap` makes a cut log complete
    command: [log, record, --robot, R1, --out, /logs/R1.mcap,
              --insecure, --mode, peer, --no-multicast-scouting, --listen, "tcp/0.0.0.0:7447"]
    volumes: [logs:/logs]
    restart: on-failure
    healthcheck:
      <<: *health
      test: [CMD, pug, status, --check, log, --robot, R1, --timeout, "5",
             --mode, client, --no-multicast-scouting, --connect, "tcp/127.0.0.1:7447"]

  agent:
    <<: *pug
    command: [agent, --robot, R1,
              --insecure, --mode, peer, --no-multicast-scouting, --listen, "tcp/0.0.0.0:7447",
              --connect, "tcp/logger:7447"]
    depends_on: [logger]
    restart: on-failure
    healthcheck:
      <<: *health
      test: [CMD, pug, status, --check, agent, --robot, R1, --timeout, "5",
             --mode, client, --no-multicast-scouting, --connect, "tcp/127.0.0.1:7447"]

  sim:
    <<: *pug
    command: [sim, --robot, R1,
              --insecure, --mode, peer, --no-multicast-scouting, --listen, "tcp/0.0.0.0:7447",
              --connect, "tcp/logger:7447", --connect, "tcp/agent:7447"]
    depends_on: [logger, agent]
    restart: on-failure
    healthcheck:
      <<: *health
      test: [CMD, pug, status, --check, sim, --robot, R1, --timeout, "5",
             --mode, client, --no-multicast-scouting, --connect, "tcp/127.0.0.1:7447"]

  tools:                      # one-off commands on the logs: `run --rm tools log show /logs/R1.mcap`
    <<: *pug
    profiles: [tools]
    volumes: [logs:/logs]

networks:
  pug: {}

volumes:
  logs: {}
