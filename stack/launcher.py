"""Start the whole stack as local processes on loopback (the ``docker compose`` topology without Docker).

Order: the Zenoh router first, then sim, parser, perception, mapping, planner; each must answer
``GET /health`` with 200 before the next starts. Stopping goes in reverse order, SIGTERM first and
SIGKILL after a grace period. A detached stack is described by ``RUN_DIR/stack.json`` so that
``contextnav down`` finds it. Perception can run as N replicas (``perception_replicas`` or
``CNAV_PERCEPTION_REPLICAS``): processes ``perception``, ``perception-1``, ... that share the fleet by
liveliness (docs/reliability.md, "Perception replicas"). While attached (``watch``, in the main thread) or from a background thread
(``supervise``, for callers such as ``contextnav run`` that do their own work meanwhile), a service that
dies is restarted with bounded retries and exponential back-off, and the reason is logged. So is one that
hangs (a SIGSTOPped process, a stuck GPU call: its own threads stop too, so only something outside it can
notice): a service whose ``GET /health`` has given no answer at all (any status is an answer) for
``hang_restart_s`` (``CNAV_HANG_RESTART_S``, default 30 s, 0 = off) is killed and restarted. The router
has no HTTP face and a stopped one still accepts TCP connections, so it is watched for exits only.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import httpx

from services.common.settings import DEFAULT_PORTS, DEFAULT_ZENOH_PORT, LOOPBACK
from stack.profiles import PROFILE_ENV, PROFILES

log = logging.getLogger("stack.launcher")

START_ORDER: tuple[str, ...] = ("sim", "llm_parser", "perception", "mapping", "planner")
# Started only when asked for (``up --ros2``), after the planner whose /goals they post to.
OPTIONAL_SERVICES: tuple[str, ...] = ("ros2",)
HANG_ENV = "CNAV_HANG_RESTART_S"
DEFAULT_HANG_RESTART_S = 30.0
ENV_PREFIX = {"sim": "SIM", "llm_parser": "LLM_PARSER", "perception": "PERCEPTION", "mapping": "MAPPING",
              "planner": "PLANNER", "ros2": "ROS2"}


class LaunchError(RuntimeError):
    """The stack could not be started or stopped (reason in the text)."""


@dataclass
class Proc:
    name: str
    pid: int
    port: int
    log: str
    restarts: int = 0


@dataclass
class Stack:
    run_dir: str
    zenoh_endpoint: str
    procs: list[Proc] = field(default_factory=list)
    launcher_pid: int = 0
    ready: bool = False
    profile: str | None = None      # the perception profile its services were started with (None: unset)

    def save(self) -> None:
        path = Path(self.run_dir) / "stack.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(asdict(self), indent=2))
        os.replace(tmp, path)

    @classmethod
    def load(cls, run_dir: str | Path) -> "Stack | None":
        path = Path(run_dir) / "stack.json"
        if not path.exists():
            return None
        try:
            data = json.loads(path.read_text())
            return cls(data["run_dir"], data["zenoh_endpoint"], [Proc(**p) for p in data["procs"]],
                       int(data.get("launcher_pid", 0)), bool(data.get("ready", False)), data.get("profile"))
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise LaunchError(f"{path} is unreadable ({exc}); remove it after checking no stack runs") from None

    def urls(self) -> dict[str, str]:
        return {p.name: f"http://{LOOPBACK}:{p.port}" for p in self.procs if p.name != "router"}


def port_free(port: int, host: str = LOOPBACK) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port the OS reports free right now (for tests and side-by-side stacks)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def free_port_offset(lo: int = 2000, hi: int = 50000, tries: int = 100) -> int:
    """An offset (multiple of 10) that frees the router port and every default HTTP port at once."""
    import random

    wanted = [DEFAULT_ZENOH_PORT, *DEFAULT_PORTS.values()]
    for _ in range(tries):
        off = random.randrange(lo, hi, 10)
        if all(port_free(p + off) for p in wanted):
            return off
    raise LaunchError(f"no free block of loopback ports with an offset in [{lo}, {hi})")


def stack_ports(offset: int) -> tuple[int, dict[str, int]]:
    """The router port and every service's HTTP port of a stack shifted by ``offset``."""
    return DEFAULT_ZENOH_PORT + offset, {k: v + offset for k, v in DEFAULT_PORTS.items()}


def _tcp_open(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.3)
        return s.connect_ex((LOOPBACK, port)) == 0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie child of ours counts as gone
        done, _ = os.waitpid(pid, os.WNOHANG)
        return done == 0
    except ChildProcessError:
        return True


class Launcher:
    """Starts, watches and stops the stack's processes."""

    def __init__(self, run_dir: str | Path = "run", zenoh_port: int = DEFAULT_ZENOH_PORT,
                 ports: dict[str, int] | None = None, services: tuple[str, ...] = START_ORDER,
                 extra_env: dict[str, str] | None = None, health_timeout_s: float = 120.0,
                 max_restarts: int = 3, profile: str | None = None, perception_replicas: int | None = None,
                 hang_restart_s: float | None = None):
        """``profile``: the perception profile (:data:`PROFILES`) every service is started with, as
        :data:`PROFILE_ENV`; None leaves that variable as the environment has it (the services' own
        default when unset). ``perception_replicas``: perception processes (liveliness-assigned robots).
        ``hang_restart_s``: restart a service whose /health has not answered for this long, s (None:
        :data:`HANG_ENV` or :data:`DEFAULT_HANG_RESTART_S`; 0: never)."""
        self.run_dir = Path(run_dir).resolve()
        self.zenoh_port = zenoh_port
        self.ports = {**DEFAULT_PORTS, **(ports or {})}
        known = START_ORDER + OPTIONAL_SERVICES
        unknown = [s for s in services if s not in known]
        if unknown:
            raise LaunchError(f"unknown service(s) {unknown}; known: {', '.join(known)}")
        self.services = tuple(s for s in known if s in services)
        if profile is not None and profile not in PROFILES:
            raise LaunchError(f"unknown profile {profile!r}; known: {', '.join(PROFILES)}")
        # The simulator reads its own CNAV_SIM_SENSOR_PROFILE before the shared variable: a profile asked for
        # here sets both, so a stray one in the caller's environment cannot make the rows' label a lie.
        chosen = {PROFILE_ENV: profile, "CNAV_SIM_SENSOR_PROFILE": profile} if profile is not None else {}
        self.extra_env = {**(extra_env or {}), **chosen}
        self.health_timeout_s = health_timeout_s
        self.max_restarts = max_restarts
        self.replicas = _replica_count(perception_replicas)
        self.hang_restart_s = _hang_restart_s(hang_restart_s)
        self._answered: dict[str, float] = {}     # process name -> monotonic time of its last /health answer
        self._polled: dict[str, float] = {}
        # Replica 0 keeps the name and port "perception" (URLs of tools that talk to perception);
        # the others get free ports, recorded in stack.json like every process.
        self._replica_of: dict[str, tuple[str, int]] = {}
        if "perception" in self.services and self.replicas > 1:
            for i in range(1, self.replicas):
                self.ports[f"perception-{i}"] = free_port()
            self._replica_of = {("perception" if i == 0 else f"perception-{i}"): ("perception", i)
                                for i in range(self.replicas)}
        self.stack = Stack(str(self.run_dir), f"tcp/{LOOPBACK}:{zenoh_port}", launcher_pid=os.getpid(),
                           profile=self.extra_env.get(PROFILE_ENV, os.environ.get(PROFILE_ENV)))
        self._popen: dict[str, subprocess.Popen] = {}
        self._given_up: set[str] = set()
        self._halt = threading.Event()            # set by down(): no more restarts
        self._supervisor: threading.Thread | None = None
        self._say: Callable[[str], None] = lambda text: print(text, flush=True)

    # ---- environment ----------------------------------------------------------------------------
    @property
    def sim_episodes_dir(self) -> Path:
        return self.run_dir / "sim-episodes"

    def env_for(self, name: str) -> dict[str, str]:
        env = dict(os.environ)
        env.update({
            "CNAV_ZENOH_MODE": "client",
            "CNAV_ZENOH_CONNECT": self.stack.zenoh_endpoint,
            "CNAV_ROUTER_PORT": str(self.zenoh_port),
            "PYTHONUNBUFFERED": "1",
        })
        # Generated episode sets outlive a restarted simulator (emptied by up(): a fresh stack starts clean).
        env.setdefault("CNAV_SIM_EPISODES_DIR", str(self.sim_episodes_dir))
        for svc, prefix in ENV_PREFIX.items():
            env[f"CNAV_{prefix}_HTTP_HOST"] = LOOPBACK
            env[f"CNAV_{prefix}_HTTP_PORT"] = str(self.ports[svc])
            env[f"CNAV_{prefix}_URL"] = f"http://{LOOPBACK}:{self.ports[svc]}"
        env.update(self.extra_env)
        return env

    def proc_names(self) -> tuple[str, ...]:
        """The processes ``up`` starts after the router, in order (perception replicas side by side)."""
        out: list[str] = []
        for svc in self.services:
            out += [n for n, (s, _) in self._replica_of.items() if s == svc] or [svc]
        return tuple(out)

    def _env_of_proc(self, name: str) -> tuple[str, dict[str, str]]:
        """The service a process runs and its environment."""
        if name not in self._replica_of:
            return name, self.env_for(name)
        svc, i = self._replica_of[name]
        env = self.env_for(svc)
        env.setdefault("CNAV_PERCEPTION_REPLICA_MODE", "liveliness")
        env.update({"CNAV_PERCEPTION_REPLICA_ID": name, "CNAV_PERCEPTION_REPLICA_INDEX": str(i),
                    "CNAV_PERCEPTION_REPLICA_COUNT": str(self.replicas),
                    "CNAV_PERCEPTION_HTTP_PORT": str(self.ports[name])})
        return svc, env

    # ---- start ----------------------------------------------------------------------------------
    def _spawn(self, name: str) -> Proc:
        logs = self.run_dir / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        log_path = logs / f"{name}.log"
        fh = open(log_path, "ab")
        service, env = self._env_of_proc(name)
        cmd = [sys.executable, "-m", "contextnav.cli", "serve", service]
        popen = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 env=env, start_new_session=True, cwd=os.getcwd())
        fh.close()
        self._popen[name] = popen
        port = self.zenoh_port if name == "router" else self.ports[name]
        return Proc(name, popen.pid, port, str(log_path))

    def _wait_ready(self, proc: Proc, progress: bool) -> None:
        deadline = time.monotonic() + self.health_timeout_s
        url = f"http://{LOOPBACK}:{proc.port}/health"
        last = "no answer"
        while time.monotonic() < deadline:
            if self._halt.is_set() and self.stack.ready:
                raise LaunchError(f"{proc.name}: the stack is being stopped")
            popen = self._popen.get(proc.name)
            if popen is not None and popen.poll() is not None:
                raise LaunchError(f"{proc.name} exited with code {popen.returncode} while starting; "
                                  f"see {proc.log}: {_tail(proc.log)}")
            if proc.name == "router":
                if _tcp_open(proc.port):
                    return
            else:
                try:
                    r = httpx.get(url, timeout=1.0)
                    if r.status_code == 200:
                        return
                    last = f"{r.status_code} {r.text[:200]}"
                except httpx.HTTPError as exc:
                    last = type(exc).__name__
            time.sleep(0.2)
        raise LaunchError(f"{proc.name} not ready after {self.health_timeout_s:.0f} s ({last}); see {proc.log}")

    def _check_ports(self) -> None:
        busy = [f"{n}:{p}" for n, p in [("router", self.zenoh_port)] + [(s, self.ports[s]) for s in self.proc_names()]
                if not port_free(p)]
        if busy:
            raise LaunchError(f"ports already in use: {', '.join(busy)} (is a stack already up? try "
                              f"'contextnav down')")

    def up(self, progress: bool = True) -> Stack:
        existing = Stack.load(self.run_dir)
        if existing and any(_alive(p.pid) for p in existing.procs):
            raise LaunchError(f"a stack is already running from {self.run_dir} (contextnav down first)")
        self._check_ports()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self.env_for("sim")["CNAV_SIM_EPISODES_DIR"] == str(self.sim_episodes_dir):
            shutil.rmtree(self.sim_episodes_dir, ignore_errors=True)    # the last stack's generated sets
        try:
            for name in ("router",) + self.proc_names():
                t0 = time.monotonic()
                proc = self._spawn(name)
                self.stack.procs.append(proc)
                self.stack.save()
                self._wait_ready(proc, progress)
                if progress:
                    where = self.stack.zenoh_endpoint if name == "router" else f"http://{LOOPBACK}:{proc.port}"
                    print(f"  {name:<11} ready  {where}  ({time.monotonic() - t0:.1f} s, pid {proc.pid})",
                          flush=True)
        except BaseException:
            self.down()
            raise
        self.stack.ready = True
        self.stack.save()
        return self.stack

    # ---- watch ----------------------------------------------------------------------------------
    def watch(self, stop_after_s: float | None = None) -> None:
        """Block, restarting crashed services (bounded, with back-off) until interrupted."""
        stopping = {"flag": False}

        def _stop(*_: object) -> None:
            stopping["flag"] = True

        old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
        t_end = None if stop_after_s is None else time.monotonic() + stop_after_s
        try:
            while not stopping["flag"] and (t_end is None or time.monotonic() < t_end):
                self._check_once()
                time.sleep(0.2)
        finally:
            for s, h in old.items():
                signal.signal(s, h)

    def _check_once(self) -> None:
        """Restart every service that has exited or hangs (one pass)."""
        for proc in list(self.stack.procs):
            if self._halt.is_set():
                return
            popen = self._popen.get(proc.name)
            if popen is None or proc.name in self._given_up:
                continue
            if popen.poll() is not None:
                self.restart(proc, f"exited with code {popen.returncode}")
            elif (silent_s := self._silent_s(proc)) is not None:
                _signal_group(proc.pid, signal.SIGKILL)
                try:
                    popen.wait(timeout=10.0)
                except subprocess.TimeoutExpired:
                    log.error("%s (pid %d) did not die on SIGKILL", proc.name, proc.pid)
                self.restart(proc, f"hung: /health unanswered for {silent_s:.1f} s (killed)")

    def _silent_s(self, proc: Proc) -> float | None:
        """Seconds ``proc`` has not answered /health when that exceeds ``hang_restart_s``; else None. Polls
        at most every fifth of that time (a hung process costs the pass one request timeout)."""
        if not self.hang_restart_s or proc.name == "router":
            return None
        now = time.monotonic()
        self._answered.setdefault(proc.name, now)
        period_s = min(2.0, self.hang_restart_s / 5)
        if now - self._polled.get(proc.name, 0.0) >= period_s:
            self._polled[proc.name] = now
            try:
                httpx.get(f"http://{LOOPBACK}:{proc.port}/health", timeout=period_s)
                self._answered[proc.name] = time.monotonic()
            except httpx.HTTPError:
                pass
        silent_s = time.monotonic() - self._answered[proc.name]
        return silent_s if silent_s > self.hang_restart_s else None

    def supervise(self, say: Callable[[str], None] | None = None, every_s: float = 0.2) -> threading.Thread:
        """Restart crashed services from a daemon thread until :meth:`down` (no signal handlers, so it
        works beside a caller's own main loop). ``say`` receives the one-line restart notices."""
        if self._supervisor is not None and self._supervisor.is_alive():
            return self._supervisor
        if say is not None:
            self._say = say

        def loop() -> None:
            while not self._halt.wait(every_s):
                try:
                    self._check_once()
                except Exception:    # the supervisor must outlive one failed restart
                    log.exception("supervisor pass failed")

        self._supervisor = threading.Thread(target=loop, name="launcher-supervisor", daemon=True)
        self._supervisor.start()
        return self._supervisor

    def restarts(self) -> dict[str, int]:
        """Restarts so far per process name."""
        return {p.name: p.restarts for p in self.stack.procs}

    def restart(self, proc: Proc, why: str) -> None:
        if proc.restarts >= self.max_restarts:
            log.error("%s %s; gave up after %d restarts", proc.name, why, proc.restarts)
            self._say(f"  {proc.name} {why}; gave up after {proc.restarts} restarts")
            self._given_up.add(proc.name)
            return
        delay = min(8.0, 0.5 * 2 ** proc.restarts)
        log.warning("%s %s; restarting in %.1f s (attempt %d/%d)", proc.name, why, delay, proc.restarts + 1,
                    self.max_restarts)
        self._say(f"  {proc.name} {why}; restarting (attempt {proc.restarts + 1}/{self.max_restarts})")
        if self._halt.wait(delay):
            return
        fresh = self._spawn(proc.name)
        proc.pid, proc.restarts = fresh.pid, proc.restarts + 1
        self.stack.save()
        try:
            self._wait_ready(proc, False)
        except LaunchError as exc:
            log.error("restart of %s failed: %s", proc.name, exc)
        self._answered[proc.name] = time.monotonic()      # its silence counts from the restart

    # ---- stop -----------------------------------------------------------------------------------
    def down(self, grace_s: float = 5.0) -> list[str]:
        self._halt.set()
        sup = self._supervisor
        if sup is not None and sup.is_alive() and sup is not threading.current_thread():
            sup.join(timeout=grace_s + 5.0)
        return stop_stack(self.stack, grace_s)


def _hang_restart_s(given: float | None) -> float:
    if given is None:
        raw = os.environ.get(HANG_ENV, "").strip()
        try:
            given = float(raw) if raw else DEFAULT_HANG_RESTART_S
        except ValueError:
            raise LaunchError(f"{HANG_ENV}={raw!r}: not a number of seconds") from None
    if not given >= 0:      # also refuses NaN
        raise LaunchError(f"hang restart time {given!r} s: must be >= 0 (0 = never)")
    return float(given)


def _replica_count(given: int | None) -> int:
    """Perception replicas to start: ``given``, else ``CNAV_PERCEPTION_REPLICAS``, else 1."""
    raw: object = given if given is not None else os.environ.get("CNAV_PERCEPTION_REPLICAS", "1")
    try:
        n = int(str(raw))
    except ValueError:
        raise LaunchError(f"CNAV_PERCEPTION_REPLICAS: {raw!r} is not an integer") from None
    if not 1 <= n <= 16:
        raise LaunchError(f"perception replicas: {n} outside 1..16")
    return n


def _tail(path: str, n: int = 300) -> str:
    try:
        text = Path(path).read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return (text[-1] if text else "")[:n]


def _signal_group(pid: int, sig: int) -> None:
    try:
        os.killpg(pid, sig)
    except (ProcessLookupError, PermissionError):
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass


def stop_stack(stack: Stack, grace_s: float = 5.0) -> list[str]:
    """Stop every process of ``stack`` in reverse start order; returns the names that needed SIGKILL.

    A detached stack has a supervising launcher process: it is told to stop first (so it does not
    restart what we stop), then whatever is left is stopped here.
    """
    killed = []
    sup = stack.launcher_pid
    if sup and sup != os.getpid() and _alive(sup):
        try:
            os.kill(sup, signal.SIGTERM)
        except ProcessLookupError:
            pass
        deadline = time.monotonic() + grace_s * (len(stack.procs) + 1)
        while _alive(sup) and time.monotonic() < deadline:
            time.sleep(0.05)
    for proc in reversed(stack.procs):
        if not _alive(proc.pid):
            continue
        _signal_group(proc.pid, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        while _alive(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        if _alive(proc.pid):
            _signal_group(proc.pid, signal.SIGKILL)
            killed.append(proc.name)
            deadline = time.monotonic() + 2.0
            while _alive(proc.pid) and time.monotonic() < deadline:
                time.sleep(0.05)
    path = Path(stack.run_dir) / "stack.json"
    if path.exists():
        path.unlink()
    return killed


def down(run_dir: str | Path = "run", grace_s: float = 5.0) -> Stack | None:
    stack = Stack.load(run_dir)
    if stack is None:
        return None
    stop_stack(stack, grace_s)
    return stack
