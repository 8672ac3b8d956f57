#!/usr/bin/env bash
# A Docker engine for the container tests, started only when none answers, and stopped only if started here.
#
#   deploy/docker-engine.sh start   # engine answering `docker info` afterwards (exit 1 with the reason if not)
#   deploy/docker-engine.sh stop    # stops the dockerd that `start` launched (and removes the docker0 bridge,
#                                   # iptables rules and FORWARD policy it left, where they were not there
#                                   # before); a no-op for an engine found running
#   deploy/docker-engine.sh check   # can an engine be had here? start + stop; prints the reason on failure
#
# When no engine answers, Debian's docker.io is installed if dockerd is missing (root only), and dockerd is
# started with a daemon.json written here (not /etc/docker): every network it makes comes from
# CNAV_DOCKER_POOL (default 10.213.0.0/17, /24 each), its default bridge is CNAV_DOCKER_BIP
# (10.213.200.1/24), and a port published without an address binds 127.0.0.1. The engine's image store is
# the default /var/lib/docker, so images and build layers survive for the next run.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
STATE=${CNAV_DOCKER_STATE:-$ROOT/.cache/docker-engine}
POOL=${CNAV_DOCKER_POOL:-10.213.0.0/17}
BIP=${CNAV_DOCKER_BIP:-10.213.200.1/24}
START_TIMEOUT_S=${CNAV_DOCKER_START_TIMEOUT_S:-60}
PIDFILE=$STATE/dockerd.pid
LOG=$STATE/dockerd.log

say() { echo "docker-engine: $*" >&2; }

engine_up() { timeout 10 docker info >/dev/null 2>&1; }

ensure_dockerd() {
  command -v dockerd >/dev/null 2>&1 && return 0
  if [ "$(id -u)" != 0 ]; then
    say "dockerd is not installed and this user is not root (apt-get install docker.io needs root)"
    return 1
  fi
  say "installing Debian's docker.io (dockerd is missing)"
  if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
           docker.io >/dev/null; }; then
    say "apt-get install docker.io failed"
    return 1
  fi
  command -v docker >/dev/null 2>&1 || { say "docker.io installed no docker client"; return 1; }
}

start() {
  if engine_up; then
    if [ -f "$PIDFILE" ] && kill -0 "$(cat "$PIDFILE")" 2>/dev/null; then
      # Started by an earlier `start` of this script: whoever ran that one stops it (`stop`).
      say "the engine an earlier 'start' launched is running (pid $(cat "$PIDFILE")); using it"
    else
      say "an engine is already running; using it (it is not stopped at the end, and its address pools are its own)"
      rm -f "$PIDFILE"
    fi
    return 0
  fi
  command -v docker >/dev/null 2>&1 || ensure_dockerd || return 1
  ensure_dockerd || return 1
  if [ "$(id -u)" != 0 ]; then
    say "no engine answers and starting dockerd needs root"
    return 1
  fi
  # The pool must not overlap a network this host already routes.
  # (A default bridge left by an earlier engine of this script, docker0 or br-*, does not count.)
  local net=${POOL%%/*} clash
  clash=$(ip route 2>/dev/null | grep -v -E ' dev (docker0|br-[0-9a-f]+)( |$)' | grep -F "${net%.*.*}." | head -1 || true)
  if [ -n "$clash" ]; then
    say "CNAV_DOCKER_POOL $POOL may overlap a route of this host: $clash"
    return 1
  fi
  mkdir -p "$STATE"
  cat >"$STATE/daemon.json" <<EOF
{
  "default-address-pools": [{"base": "$POOL", "size": 24}],
  "bip": "$BIP",
  "ip": "127.0.0.1",
  "log-driver": "json-file",
  "log-opts": {"max-size": "10m", "max-file": "2"}
}
EOF
  # What the engine leaves on the host after it stops (its bridge, its iptables chains) is removed by `stop`
  # only if it was not there before.
  if ip link show docker0 >/dev/null 2>&1; then rm -f "$STATE/remove-bridge"; else touch "$STATE/remove-bridge"; fi
  if iptables -S 2>/dev/null | grep -q DOCKER || iptables -t nat -S 2>/dev/null | grep -q DOCKER; then
    rm -f "$STATE/remove-iptables"
  else
    touch "$STATE/remove-iptables"
    iptables -S FORWARD 2>/dev/null | awk '$1 == "-P" {print $3}' >"$STATE/forward-policy" || true
    cat /proc/sys/net/ipv4/ip_forward >"$STATE/ip-forward" 2>/dev/null || true
  fi
  say "starting dockerd (pool $POOL, bridge $BIP, log $LOG)"
  # In the background of a non-interactive shell SIGINT is ignored, so a Ctrl-C reaches the caller's
  # trap (which runs `compose down`, then `stop`) before the engine goes.
  dockerd --config-file "$STATE/daemon.json" --pidfile "$STATE/dockerd.daemon.pid" >"$LOG" 2>&1 &
  echo $! >"$PIDFILE"
  local t0=$SECONDS
  until engine_up; do
    if ! kill -0 "$(cat "$PIDFILE")" 2>/dev/null; then
      say "dockerd exited while starting; last lines of $LOG:"
      tail -n 15 "$LOG" >&2 || true
      rm -f "$PIDFILE"
      return 1
    fi
    if (( SECONDS - t0 > START_TIMEOUT_S )); then
      say "dockerd did not answer within ${START_TIMEOUT_S} s; last lines of $LOG:"
      tail -n 15 "$LOG" >&2 || true
      stop
      return 1
    fi
    sleep 0.5
  done
  say "dockerd ready in $(( SECONDS - t0 )) s (pid $(cat "$PIDFILE"))"
}

# The engine's own iptables rules and chains (DOCKER*), in the filter and nat tables.
remove_iptables() {
  local table rule chain
  for table in filter nat; do
    iptables -t "$table" -S 2>/dev/null | grep -E '^-A ' | grep -E 'DOCKER|docker0|br-[0-9a-f]{12}' | while read -r rule; do
      # shellcheck disable=SC2086  # the rule is a list of arguments
      iptables -t "$table" ${rule/-A/-D} 2>/dev/null || true
    done
    for chain in $(iptables -t "$table" -S 2>/dev/null | awk '$1 == "-N" && $2 ~ /^DOCKER/ {print $2}'); do
      iptables -t "$table" -F "$chain" 2>/dev/null || true
      iptables -t "$table" -X "$chain" 2>/dev/null || true
    done
  done
  # dockerd sets the FORWARD policy to DROP and turns on IPv4 forwarding: put back what was there.
  [ -s "$STATE/forward-policy" ] && iptables -P FORWARD "$(cat "$STATE/forward-policy")" 2>/dev/null || true
  [ -s "$STATE/ip-forward" ] && sysctl -qw net.ipv4.ip_forward="$(cat "$STATE/ip-forward")" 2>/dev/null || true
  rm -f "$STATE/forward-policy" "$STATE/ip-forward"
}

stop() {
  [ -f "$PIDFILE" ] || return 0
  local pid
  pid=$(cat "$PIDFILE")
  rm -f "$PIDFILE"
  kill -0 "$pid" 2>/dev/null || return 0
  say "stopping the dockerd started here (pid $pid)"
  kill -TERM "$pid" 2>/dev/null || true
  local stopped=0
  for _ in $(seq 1 60); do
    kill -0 "$pid" 2>/dev/null || { stopped=1; break; }
    sleep 0.5
  done
  if [ "$stopped" = 0 ]; then
    say "dockerd did not stop within 30 s; killing it"
    kill -KILL "$pid" 2>/dev/null || true
    sleep 1
  fi
  if [ -f "$STATE/remove-bridge" ] && ip link show docker0 >/dev/null 2>&1; then
    ip link delete docker0 2>/dev/null || say "could not remove the bridge docker0"
  fi
  if [ -f "$STATE/remove-iptables" ]; then
    remove_iptables
  fi
  rm -f "$STATE/remove-bridge" "$STATE/remove-iptables"
  say "dockerd stopped; its bridge and iptables rules removed where it made them"
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  check)
    if start; then stop; echo "docker-engine: an engine can be started here"; else exit 1; fi ;;
  *) echo "usage: $0 start|stop|check" >&2; exit 2 ;;
esac
