#!/usr/bin/env bash
# The container files, tested end to end on a Debian machine, as root, with no image registry:
#
#   1. install Debian's docker.io, docker-compose (v1) and debootstrap (when missing);
#   2. start dockerd by hand when no engine answers (no systemd needed), wait for `docker info`;
#   3. make the base image with debootstrap (bookworm, python3 and python3-venv), cached as a tarball;
#   4. download the wheels on the host, for the base image's Python version (cached);
#   5. build pug:local offline (docker/Dockerfile);
#   6. `pug run` in one container: exit 0 when the robot reaches its target;
#   7. the compose file's three containers until they are healthy and the robot arrives, then stop them;
#   8. the log in the volume: complete, with the arrival, owned by the image's user;
#   9. the fleet's compose file: a router, a planner service and two robots, until both arrive through
#      the router and every container is healthy, then stop them;
# then remove what it started (containers, the compose project and its volume, dockerd) on every exit.
#
#   bash scripts/test-containers.sh          exit 0: passed; 77: skipped (no engine can run here); else failed
#
# docker/README.md follows these steps one by one.  Environment:
#   PUG_DEBIAN_MIRROR  the mirror debootstrap reads (default: the host's, else http://deb.debian.org/debian)
#   PUG_DEBIAN_SUITE   the base image's Debian release (bookworm)
#   PUG_SKIP_CONTAINERS=1   skip (exit 77) without trying
set -euo pipefail
cd "$(dirname "$0")/.."

SKIP=77
SUITE="${PUG_DEBIAN_SUITE:-bookworm}"
BASE="local/${SUITE}-python"
IMAGE="pug:test"                           # its own tag (compose.yaml reads PUG_IMAGE)
PROJECT="pugtest"                          # its own compose project: never touches a user's `docker` one
CACHE="docker/cache"                       # listed in .gitignore: the base image's tarball, dockerd's log
WHEELS="docker/wheels"                     # ignored by its own .gitignore
DOCKER=/usr/bin/docker                     # Debian's client: it builds without buildx
RUN_NAME="pugtest-run"
export PUG_IMAGE="$IMAGE" PUG_BASE="$BASE" PUG_PIP_ARGS="--no-index --find-links /wheels"

phases=()
started_dockerd=""
ms() { date +%s%3N; }
t0=$(ms)
mark=$t0

say() { printf '[test-containers] %s\n' "$*"; }
skip() { say "SKIP: $*"; exit "$SKIP"; }
fail() { say "FAILED: $*"; exit 1; }
seconds() { printf '%d.%d' $(($1 / 1000)) $(($1 % 1000 / 100)); }
phase() {  # phase NAME: the time since the previous phase ended goes to NAME
  local now
  now=$(ms)
  phases+=("$(printf '%-28s %7s s' "$1" "$(seconds $((now - mark)))")")
  mark=$now
}
# `until_ok SECONDS DESCRIPTION COMMAND...`: retry COMMAND until it succeeds, at most SECONDS
until_ok() {
  local limit=$1 what=$2 end
  shift 2
  end=$(($(date +%s) + limit))
  until "$@" >/dev/null 2>&1; do
    [ "$(date +%s)" -lt "$end" ] || { say "no $what after $limit s"; return 1; }
    sleep 1
  done
}

compose() { docker-compose --project-name "$PROJECT" --file docker/compose.yaml "$@"; }
fleet() { docker-compose --project-name "${PROJECT}fleet" --file docker/compose.fleet.yaml "$@"; }
# `tools ARGS...`: a `pug` command in a one-off container on the log volume; compose's progress lines go
# to a file, shown if the command fails
tools() {
  compose run --rm -T --no-deps tools "$@" 2>"$CACHE/tools.err" || { cat "$CACHE/tools.err" >&2; return 1; }
}

exec 3>&1 4>&2  # the script's own output: a trap may run while a command's output goes elsewhere
cleanup() {
  local rc=$?
  set +e
  trap - EXIT INT TERM
  exec 1>&3 2>&4
  if [ -n "${have_engine:-}" ]; then
    if [ "$rc" -ne 0 ] && [ "$rc" -ne "$SKIP" ]; then
      say "container logs, for the failure:"
      compose logs --no-color --tail 40 2>&1 | sed 's/^/    /'
      [ -n "${fleet_up:-}" ] && fleet logs --no-color --tail 20 2>&1 | sed 's/^/    /'
    fi
    $DOCKER rm --force "$RUN_NAME" >/dev/null 2>&1
    compose down --volumes --remove-orphans --timeout 10 >/dev/null 2>&1
    [ -n "${fleet_up:-}" ] && fleet down --volumes --remove-orphans --timeout 10 >/dev/null 2>&1
  fi
  [ -n "${rootfs:-}" ] && rm -rf "$rootfs"
  if [ -n "$started_dockerd" ]; then
    say "stopping dockerd (pid $started_dockerd)"
    kill -TERM "$started_dockerd" 2>/dev/null
    for _ in $(seq 30); do kill -0 "$started_dockerd" 2>/dev/null || break; sleep 1; done
    kill -0 "$started_dockerd" 2>/dev/null && kill -KILL "$started_dockerd"
    wait "$started_dockerd" 2>/dev/null
  fi
  [ ${#phases[@]} -eq 0 ] && exit "$rc"  # skipped before anything ran
  phase "cleanup"
  say "phases:"
  printf '    %s\n' "${phases[@]}"
  printf '    %-28s %7s s\n' "total" "$(seconds $(($(ms) - t0)))"
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

[ "${PUG_SKIP_CONTAINERS:-}" = 1 ] && skip "PUG_SKIP_CONTAINERS=1"
[ "$(uname -s)" = Linux ] || skip "a Linux host is needed (this is $(uname -s))"
[ "$(id -u)" = 0 ] || skip "root is needed to install and start a container engine"

# ---- 1. the tools, from the Debian archive
need=()
[ -x "$DOCKER" ] || need+=(docker.io)
command -v docker-compose >/dev/null || need+=(docker-compose)
command -v debootstrap >/dev/null || need+=(debootstrap)
if [ ${#need[@]} -gt 0 ]; then
  command -v apt-get >/dev/null || skip "no apt-get to install ${need[*]}"
  say "installing ${need[*]}"
  { apt-get update -q && DEBIAN_FRONTEND=noninteractive \
      apt-get install -y -q --no-install-recommends "${need[@]}"; } >"/tmp/pug-test-containers-apt.log" 2>&1 \
    || { tail -5 /tmp/pug-test-containers-apt.log; skip "cannot install ${need[*]} (log above)"; }
fi
phase "install engine and tools"

# ---- 2. the engine: one that answers, else dockerd started here (and stopped on exit)
mkdir -p "$CACHE"
if ! $DOCKER info >/dev/null 2>&1; then
  say "starting dockerd (its log: $CACHE/dockerd.log)"
  dockerd >"$CACHE/dockerd.log" 2>&1 &
  started_dockerd=$!
  end=$(($(date +%s) + 60))
  until $DOCKER info >/dev/null 2>&1; do
    kill -0 "$started_dockerd" 2>/dev/null || { tail -5 "$CACHE/dockerd.log"; started_dockerd=""; \
      skip "dockerd cannot run here (log above)"; }
    [ "$(date +%s)" -lt "$end" ] || { tail -5 "$CACHE/dockerd.log"; skip "dockerd did not answer in 60 s"; }
    sleep 1
  done
fi
have_engine=1
say "engine: $($DOCKER version --format 'server {{.Server.Version}}, client {{.Client.Version}}'),\
 $(docker-compose version --short 2>/dev/null | head -1 | sed 's/^/compose /')"
# leftovers of an earlier run that did not get to clean up
$DOCKER rm --force "$RUN_NAME" >/dev/null 2>&1 || true
compose down --volumes --remove-orphans --timeout 10 >/dev/null 2>&1 || true
phase "start engine"

# ---- 3. the base image: Debian with Python, made by debootstrap (no registry), cached as a tarball
if ! $DOCKER image inspect "$BASE" >/dev/null 2>&1; then
  tarball="$CACHE/$SUITE-python.tar"
  if [ ! -s "$tarball" ]; then
    mirror="${PUG_DEBIAN_MIRROR:-}"
    if [ -z "$mirror" ] && [ -f /etc/apt/sources.list.d/debian.sources ]; then
      mirror=$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources)
    fi
    mirror="${mirror:-http://deb.debian.org/debian}"
    rootfs=$(mktemp -d /tmp/pug-rootfs.XXXXXX)
    say "debootstrap $SUITE from $mirror"
    debootstrap --variant=minbase --include=python3,python3-venv "$SUITE" "$rootfs" "$mirror" \
      >"$CACHE/debootstrap.log" 2>&1 || { tail -5 "$CACHE/debootstrap.log"; fail "debootstrap (log above)"; }
    # what an image does not need: downloaded packages, package lists, documentation
    rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/* \
      "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/locale/*
    tar -C "$rootfs" -c . >"$tarball.part" && mv "$tarball.part" "$tarball"
    rm -rf "$rootfs"
    rootfs=""
  fi
  say "importing $tarball as $BASE"
  $DOCKER import - "$BASE" <"$tarball" >/dev/null
fi
py=$($DOCKER run --rm --network none "$BASE" python3 -c 'import sys; print("%d.%d" % sys.version_info[:2])')
say "base image $BASE: Python $py"
phase "base image"

# ---- 4. the wheels, downloaded on the host for the base image's Python (pip cannot verify TLS in a build)
reqs=$(python3 - <<'EOF'
import tomllib
with open("pyproject.toml", "rb") as f:
    p = tomllib.load(f)
print(" ".join([*p["build-system"]["requires"], "wheel", *p["project"]["dependencies"]]))
EOF
)
stamp="$WHEELS/.downloaded"
want="python $py: $reqs"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  say "downloading wheels for Python $py: $reqs"
  rm -f "$WHEELS"/*.whl
  # shellcheck disable=SC2086  # one word per requirement
  python3 -m pip download --quiet --disable-pip-version-check --only-binary=:all: --python-version "$py" \
    -d "$WHEELS" $reqs
  echo "$want" >"$stamp"
fi
say "$(find "$WHEELS" -name '*.whl' | wc -l) wheels, $(du -sh "$WHEELS" | cut -f1)"
phase "wheels"

# ---- 5. the image, offline
say "building $IMAGE"
DOCKER_BUILDKIT=0 $DOCKER build --quiet -f docker/Dockerfile -t "$IMAGE" \
  --build-arg BASE="$BASE" --build-arg PIP_ARGS="--no-index --find-links /wheels" . >/dev/null
size=$($DOCKER image inspect "$IMAGE" --format '{{.Size}}')
base_size=$($DOCKER image inspect "$BASE" --format '{{.Size}}')
say "$IMAGE: $((size / 1000000)) MB ($((base_size / 1000000)) MB of it the base image)"
$DOCKER run --rm --network none --entrypoint sh "$IMAGE" -c '! test -e /src && ! test -e /wheels' \
  || fail "the image still holds /src or /wheels"
phase "build image"

# ---- 6. `pug run` in one container: sim, agent and logger as processes, until the robot arrives
say "pug run in one container"
timeout 180 $DOCKER run --name "$RUN_NAME" --rm --network none "$IMAGE" run --quiet --timeout 90 \
  || fail "pug run in a container did not reach its target"
phase "pug run in a container"

# ---- 7. three containers from the compose file, until each is healthy and the robot arrives
compose up --detach --no-build >/dev/null 2>&1 || { compose up --detach --no-build; fail "compose up"; }
services=(logger agent sim)
ids=()
for s in "${services[@]}"; do ids+=("$(compose ps -q "$s")"); done
arrived() {  # the simulator's status says so (its value `arrived`)
  local reply
  reply=$(compose exec -T sim pug status --check sim --json --mode client --no-multicast-scouting \
    --connect tcp/127.0.0.1:7447) && [[ "$reply" == *'"arrived": "O3"'* ]]
}
healthy() {  # healthy ID...: every container given is
  [ "$($DOCKER inspect --format '{{.State.Health.Status}}' "$@" | sort -u)" = healthy ]
}
wait_healthy() {  # wait_healthy WHAT ID...: until every container given is healthy; else say why, fail
  local what=$1
  shift
  until_ok 120 "healthy state of $what" healthy "$@" || {
    $DOCKER inspect --format '{{.Name}} {{.State.Health.Status}}: {{range .State.Health.Log}}{{.Output}}{{end}}' "$@"
    fail "a container of $what is not healthy"
  }
}
stopped_cleanly() {  # stopped_cleanly WHAT ID...: every container given exited 0
  local codes
  codes=$($DOCKER inspect --format '{{.State.ExitCode}}' "${@:2}" | sort -u)
  [ "$codes" = 0 ] || fail "$1 stopped with exit codes $(echo "$codes" | tr '\n' ' ')"
}
until_ok 120 "arrival at O3 in the compose run" arrived || fail "the robot did not arrive"
phase "compose up to arrival"
wait_healthy "all three containers" "${ids[@]}"
say "logger, agent and sim: healthy"
phase "compose healthy"
compose stop --timeout 20 >/dev/null 2>&1
stopped_cleanly "the daemons" "${ids[@]}"
phase "compose stop"

# ---- 8. the log in the volume
volume="${PROJECT}_logs"
where=$($DOCKER volume inspect --format '{{.Mountpoint}}' "$volume")
owner=$(stat -c %u "$where/R1.mcap")
[ "$owner" = 1000 ] || fail "$where/R1.mcap is owned by uid $owner, not the image's user (1000)"
stats=$(tools log stats --json /logs/R1.mcap) || fail "pug log stats on the volume"
STATS="$stats" python3 - <<'EOF' || fail "the log in the volume"
import json, os
s = json.loads(os.environ["STATS"])
assert s["complete"], f"the log is not complete: {s['problem']}"
need = {"pug/R1/percepts", "pug/R1/control", "pug/R1/events"}
missing = need - set(s["topics"])
assert not missing, f"topics missing from the log: {sorted(missing)}"
print(f"[test-containers] the log: {s['messages']} messages on {len(s['topics'])} topics, complete")
EOF
events=$(tools log show /logs/R1.mcap --topic pug/R1/events) || fail "pug log show on the volume"
[[ "$events" == *"arrival"* ]] || fail "no arrival event in the log"
say "the log $where/R1.mcap (uid $owner) holds the arrival"
phase "log in the volume"

# ---- 9. the fleet: two robots share one planner service through a router
compose down --volumes --remove-orphans --timeout 10 >/dev/null 2>&1
fleet_up=1
fleet up --detach --no-build >/dev/null 2>&1 || { fleet up --detach --no-build; fail "fleet up"; }
fleet_services=(router planner agent-r1 sim-r1 agent-r2 sim-r2)
fleet_ids=()
for s in "${fleet_services[@]}"; do fleet_ids+=("$(fleet ps -q "$s")"); done
fleet_arrived() {  # each robot's simulator says so, asked through the router
  local robot reply
  for robot in R1 R2; do
    reply=$(fleet exec -T "sim-${robot,,}" pug status --check sim --robot "$robot" --json --mode client \
      --no-multicast-scouting --connect tcp/router:7447) || return 1
    [[ "$reply" == *'"arrived": "O3"'* ]] || return 1
  done
}
until_ok 180 "arrival of R1 and R2 at O3 in the fleet" fleet_arrived || fail "a robot of the fleet did not arrive"
phase "fleet up to arrival"
wait_healthy "the fleet's six containers" "${fleet_ids[@]}"
planned=$(fleet exec -T planner pug status --check planner --robot fleet --json --mode client \
  --no-multicast-scouting --connect tcp/router:7447) || fail "the planner's status"
PLANNED="$planned" python3 - <<'EOF' || fail "the planner did not serve both robots"
import json, os
s = json.loads(os.environ["PLANNED"])
values = next(m["values"] for m in s if m["process"] == "planner")
assert values["robots"] >= 2, f"the planner served {values['robots']} robot(s)"
print(f"[test-containers] the fleet's planner answered {values.get('requests_answered', 0.0):g} requests of "
      f"{values['robots']:g} robots")
EOF
say "router, planner and two robots: arrived and healthy"
fleet stop --timeout 20 >/dev/null 2>&1
stopped_cleanly "the fleet's daemons" "${fleet_ids[@]}"
phase "fleet"
say "PASSED"
