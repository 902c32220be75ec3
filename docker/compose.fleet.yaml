# A fleet: two robots that share one planner service through a Zenoh router.
#
#   docker-compose -f docker/compose.fleet.yaml up --build     (Compose v1; `docker compose` with the v2 plugin)
#   docker-compose -f docker/compose.fleet.yaml run --rm tools status --robot fleet --connect tcp/router:7447
#   docker-compose -f docker/compose.fleet.yaml down
#
# `pug router` listens on 7447; every other daemon is its Zenoh client (--mode client --connect
# tcp/router:7447) and listens nowhere, so a robot, a planner or a second planner is added by adding a
# service, with no endpoint to change elsewhere.  `pug planner --service fleet` serves motion and task
# planning on pug/fleet/plan/*; each agent asks it (--planner-at fleet) instead of starting a planner of
# its own.  Its knowledge must be the agents' (the image's robot2d): a planner with other knowledge
# refuses, and the agent says so and falls back (docs/runtime.md, "Planning in processes").  A second
# planner with the same --service also serves it: each query is answered by one of them, which Zenoh
# picks (uncomment planner-2; no balancing is promised).  Every robot has its own
# topics (pug/R1/..., pug/R2/...) and its own simulator; both start in the Figure 1 world.
#
# Not secured (--insecure: the router listens beyond loopback); only on a private network such as this
# bridge network.  The health checks ask each daemon's status through the router.
x-pug: &pug
  image: ${PUG_IMAGE:-pug:local}
  build:
    context: ..
    dockerfile: docker/Dockerfile
    args:
      BASE: ${PUG_BASE:-python:3.11-slim}
      PIP_ARGS: ${PUG_PIP_ARGS:-}
  pull_policy: build
  init: true
  stop_grace_period: 10s
  networks: [pug]
  restart: on-failure

x-health: &health
  interval: 10s
  timeout: 10s
  retries: 3
  start_period: 30s

services:
  router:
    <<: *pug
    command: [router, --robot, fleet, --listen, "tcp/0.0.0.0:7447", --no-multicast-scouting, --insecure]
    healthcheck:
      <<: *health
      test: [CMD, pug, status, --check, router, --robot, fleet, --timeout, "5",
             --mode, client, --no-multicast-scouting, --connect, "tcp/127.0.0.1:7447"]

  planner:
    <<: *pug
    command: [planner, --service, fleet,
              --mode, client, --no-multicast-scouting, --connect, "tcp/router:7447"]
    depends_on: [router]
    healthcheck:
      <<: *health
      test: [CMD, pug, status, --check, planner, --robot, fleet, --timeout, "5",
             --mode, client, --no-multicast-scouting, --connect, "tcp/router:7447"]

  # planner-2:                 # a second planner of the same service: Zenoh picks one per query
  #   <<: *pug
  #   command: [planner, --service, fleet,
  #             --mode, client, --no-multicast-scouting, --connect, "tcp/router:7447"]
  #   depends_on: [router]

  agent-r1:
    <<: *pug
    command: [agent, --robot, R1, --planner-at, fleet,
              --mode, client, --no-multicast-scouting, --connect, "tcp/router:7447"]
    depends_on: [router, planner]
    healthcheck:
      <<: *health
      test: [CMD, pug, status, --check, agent, --robot, R1, --timeout, "5",
             --mode, client, --no-multicast-scouting, --connect, "tcp/router:7447"]

  sim-r1:
    <<: *pug
    command: [sim, --robot, R1,
              --mode, client, --no-multicast-scouting, --connect, "tcp/router:7447"]
    depends_on: [router, agent-r1]
    healthcheck:
      <<: *health
      test: [CMD, pug, status, --check, sim, --robot, R1, --timeout, "5",
             --mode, client, --no-multicast-scouting, --connect, "tcp/router:7447"]

  agent-r2:
    <<: *pug
    command: [agent, --robot, R2, --planner-at, fleet,
              --mode, client, --no-multicast-scouting, --connect, "tcp/router:7447"]
    depends_on: [router, planner]
    healthcheck:
      <<: *health
      test: [CMD, pug, status, --check, agent, --robot, R2, --timeout, "5",
             --mode, client, --no-multicast-scouting, --connect, "tcp/router:7447"]

  sim-r2:
    <<: *pug
    command: [sim, --robot, R2,
              --mode, client, --no-multicast-scouting, --connect, "tcp/router:7447"]
    depends_on: [router, agent-r2]
    healthcheck:
      <<: *health
      test: [CMD, pug, status, --check, sim, --robot, R2, --timeout, "5",
             --mode, client, --no-multicast-scouting, --connect, "tcp/router:7447"]

  tools:
    <<: *pug
    profiles: [tools]
    restart: "no"

networks:
  pug: {}
