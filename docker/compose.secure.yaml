# The three containers of compose.yaml, secured: mutual TLS and access control per role.
#
#   docker compose -f docker/compose.secure.yaml up --build      (Ctrl-C stops all three)
#   docker compose -f docker/compose.secure.yaml run --rm tools status --robot R1 \
#       --config /secure/tools.json5 --connect tls/agent:7447
#
# The one-off service `secure` makes the profile first (`pug secure init`: an authority, a certificate
# and key per role, a Zenoh configuration per role) in the `secure` volume, and keeps it on later runs;
# the authority's key goes to the `ca` volume, which no daemon mounts.  The certificates name each
# service (--host), since a peer checks the name it connects to.  Each daemon mounts `secure` read-only
# and runs with --config /secure/<role>.json5 and tls/ endpoints: it only links with peers holding a
# certificate of that authority, and takes from each only what its role may send (docs/security.md).
# No --insecure: protected mode accepts the listen on tls/0.0.0.0 because the configuration is secured.
# Every container here sees every role's key in the one `secure` volume: on separate machines, give
# each only its own files (ca.pem, ROLE.pem, ROLE.key, ROLE.json5).  Each daemon's health check is a
# `pug status --check` with the tools role, over TLS to its own service name (which its certificate
# names); a daemon that exits with an error is restarted.
x-pug: &pug
  image: pug:local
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

x-health: &health             # as in compose.yaml; each check runs with the tools role over TLS
  interval: 10s
  timeout: 10s
  retries: 3
  start_period: 30s

x-after-secure: &after-secure
  secure:
    condition: service_completed_successfully

services:
  secure:
    <<: *pug
    command: [secure, init, /secure, --keep, --ca-key, /ca/ca.key,
              --host, logger, --host, agent, --host, sim]
    volumes: [secure:/secure, ca:/ca]

  logger:
    <<: *pug
    command: [log, record, --robot, R1, --out, /logs/R1.mcap, --config, /secure/log.json5,
              --mode, peer, --no-multicast-scouting, --listen, "tls/0.0.0.0:7447"]
    volumes: [secure:/secure:ro, logs:/logs]
    depends_on: *after-secure
    restart: on-failure
    healthcheck:
      <<: *health
      test: [CMD, pug, status, --check, log, --robot, R1, --timeout, "5", --config, /secure/tools.json5,
             --mode, client, --no-multicast-scouting, --connect, "tls/logger:7447"]

  agent:
    <<: *pug
    command: [agent, --robot, R1, --config, /secure/agent.json5,
              --mode, peer, --no-multicast-scouting, --listen, "tls/0.0.0.0:7447",
              --connect, "tls/logger:7447"]
    volumes: [secure:/secure:ro]
    depends_on:
      <<: *after-secure
      logger: {condition: service_started}
    restart: on-failure
    healthcheck:
      <<: *health
      test: [CMD, pug, status, --check, agent, --robot, R1, --timeout, "5", --config, /secure/tools.json5,
             --mode, client, --no-multicast-scouting, --connect, "tls/agent:7447"]

  sim:
    <<: *pug
    command: [sim, --robot, R1, --config, /secure/sim.json5,
              --mode, peer, --no-multicast-scouting, --listen, "tls/0.0.0.0:7447",
              --connect, "tls/logger:7447", --connect, "tls/agent:7447"]
    volumes: [secure:/secure:ro]
    depends_on:
      <<: *after-secure
      logger: {condition: service_started}
      agent: {condition: service_started}
    restart: on-failure
    healthcheck:
      <<: *health
      test: [CMD, pug, status, --check, sim, --robot, R1, --timeout, "5", --config, /secure/tools.json5,
             --mode, client, --no-multicast-scouting, --connect, "tls/sim:7447"]

  tools:                      # one-off commands: `run --rm tools log show /logs/R1.mcap`
    <<: *pug
    profiles: [tools]
    volumes: [secure:/secure:ro, logs:/logs]

networks:
  pug: {}

volumes:
  logs: {}
  secure: {}
  ca: {}
