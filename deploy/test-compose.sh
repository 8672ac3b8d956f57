#!/usr/bin/env bash
# `make test-compose`: the container stack end to end on this machine, leaving nothing behind.
#
# 1. A Docker engine: the one that answers, else dockerd started here (deploy/docker-engine.sh: Debian's
#    docker.io installed when missing, address pools pinned to CNAV_DOCKER_POOL, default 10.213.0.0/17).
# 2. The image, offline (deploy/build-offline.sh: mmdebstrap base + host wheelhouse, cached in .cache/offline).
# 3. tests/e2e/test_compose.py (pytest -m compose): compose up with the CPU override, a user's session from
#    the host, faults, compose down -v, nothing left.
# On exit, however it exits, the compose project is taken down and a dockerd started here is stopped.
# Figures: .cache/offline/build-times.json and artifacts/compose/report.json (printed at the end).
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
cd "$ROOT"
PY=${PY:-$ROOT/.venv/bin/python}
export CNAV_COMPOSE_PROJECT=${CNAV_COMPOSE_PROJECT:-cnavtest}
export CNAV_DOCKER_POOL=${CNAV_DOCKER_POOL:-10.213.0.0/17}
STARTED_ENGINE=0

cleanup() {
  local rc=$?
  trap - EXIT INT TERM
  if timeout 10 docker info >/dev/null 2>&1; then
    # The test takes its project down itself; this covers a run killed before its own clean-up.
    if [ -n "$(docker ps -aq --filter "label=com.docker.compose.project=$CNAV_COMPOSE_PROJECT" 2>/dev/null)" ] \
       || [ -n "$(docker network ls -q --filter "label=com.docker.compose.project=$CNAV_COMPOSE_PROJECT" 2>/dev/null)" ] \
       || [ -n "$(docker volume ls -q --filter "label=com.docker.compose.project=$CNAV_COMPOSE_PROJECT" 2>/dev/null)" ]; then
      echo "test-compose: taking down what is left of project $CNAV_COMPOSE_PROJECT" >&2
      "$COMPOSE" -p "$CNAV_COMPOSE_PROJECT" -f deploy/docker-compose.yml -f deploy/docker-compose.cpu.yml \
        down -v --remove-orphans --timeout 10 >/dev/null 2>&1 || true
    fi
  fi
  if [ "$STARTED_ENGINE" = 1 ]; then
    deploy/docker-engine.sh stop || true
  fi
  exit "$rc"
}

COMPOSE=$("$PY" -c 'import compose, pathlib; print(pathlib.Path(compose.__file__).with_name("docker-compose"))')
[ -x "$COMPOSE" ] || { echo "test-compose: no Compose v2 binary at $COMPOSE (make install brings compose-go)" >&2; exit 1; }

trap cleanup EXIT
trap 'exit 130' INT TERM
if ! timeout 10 docker info >/dev/null 2>&1; then
  STARTED_ENGINE=1
fi
deploy/docker-engine.sh start
# An engine found running has pools of its own, unless an earlier `docker-engine.sh start` launched it.
[ "$STARTED_ENGINE" = 1 ] || [ -f "${CNAV_DOCKER_STATE:-$ROOT/.cache/docker-engine}/dockerd.pid" ] || unset CNAV_DOCKER_POOL

t0=$(date +%s)
deploy/build-offline.sh
echo "test-compose: image ready in $(( $(date +%s) - t0 )) s" >&2

"$PY" -m pytest -m compose -p no:cacheprovider -q -s tests/e2e/test_compose.py ${PYTEST_ARGS:-}
echo "test-compose: build figures: $(cat .cache/offline/build-times.json)" >&2
