"""``contextnav up [--detach] [--profile clean|realistic]`` and ``contextnav down``: the whole stack as
local processes. ``--profile`` (default ``realistic``) is the perception profile every service starts with
(``CNAV_PERCEPTION_SIM_PROFILE``, :mod:`stack.profiles`); ``run/stack.json`` records it."""

from __future__ import annotations

import argparse

from stack.profiles import DEFAULT_PROFILE, PROFILES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="start every service on loopback (router, sim, parser, perception, "
                                  "mapping, planner)")
    p.add_argument("--detach", action="store_true", help="return once all services are ready")
    p.add_argument("--run-dir", default="run", help="where logs and stack.json go (default: ./run)")
    p.add_argument("--zenoh-port", type=int, default=None, help="router TCP port (default 7447)")
    p.add_argument("--port-offset", type=int, default=0, help="add this to every default HTTP port")
    p.add_argument("--only", nargs="+", default=None, metavar="SERVICE", help="start only these services")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds to wait for each /health")
    p.add_argument("--profile", choices=PROFILES, default=DEFAULT_PROFILE,
                   help=f"perception profile of the simulator and perception (default {DEFAULT_PROFILE})")
    p.add_argument("--ros2", action="store_true", help="also start the ROS 2 face (services/ros2, docs/ros2.md) "
                                                       "for the robot CNAV_ROBOT on domain ROS_DOMAIN_ID")
    p.add_argument("--demo", action="store_true", help="once up, run one demo episode and write its report "
                                                       "to RUN_DIR/demo/ (what `make run` does)")
    p.set_defaults(func=run_up)
    d = sub.add_parser("down", help="stop a stack started with 'up --detach'")
    d.add_argument("--run-dir", default="run")
    d.set_defaults(func=run_down)


def _detach(args: argparse.Namespace) -> int:
    """Run the attached launcher (which supervises and restarts services) in the background and
    return once its stack is ready."""
    import os
    import subprocess
    import sys
    import time
    from pathlib import Path

    from stack.errors import CliError
    from stack.launcher import LaunchError, Stack, _alive

    run_dir = Path(args.run_dir)
    existing = Stack.load(run_dir)
    if existing and (_alive(existing.launcher_pid) or any(_alive(p.pid) for p in existing.procs)):
        raise CliError(f"a stack is already running from {run_dir.resolve()} (contextnav down first)")
    run_dir.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "contextnav.cli", "up", "--run-dir", str(run_dir), "--port-offset",
           str(args.port_offset), "--timeout", str(args.timeout), "--profile", args.profile]
    if args.zenoh_port:
        cmd += ["--zenoh-port", str(args.zenoh_port)]
    if args.only:
        cmd += ["--only", *args.only]
    if args.ros2:
        cmd += ["--ros2"]
    log_path = run_dir / "launcher.log"
    with open(log_path, "ab") as log:
        sup = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                               start_new_session=True, env=dict(os.environ))
    deadline = time.monotonic() + args.timeout * 6
    while time.monotonic() < deadline:
        if sup.poll() is not None:
            tail = [line for line in log_path.read_text(errors="replace").splitlines() if "error" in line.lower()]
            raise CliError(tail[-1].split("error: ", 1)[-1] if tail else f"launcher exited ({sup.returncode}); "
                           f"see {log_path}")
        try:
            stack = Stack.load(run_dir)
        except LaunchError:
            stack = None
        if stack is not None and stack.ready and stack.launcher_pid == sup.pid:
            print(f"stack ready (profile {stack.profile}, supervised by pid {sup.pid}, log {log_path}):")
            for name, url in stack.urls().items():
                print(f"  {name:<11} {url}")
            print(f"detached; stop with: contextnav down --run-dir {args.run_dir}")
            return 0
        time.sleep(0.2)
    sup.terminate()
    raise CliError(f"stack not ready in time; see {log_path}")


def run_up(args: argparse.Namespace) -> int:
    from stack.errors import CliError
    from stack.launcher import START_ORDER, Launcher, LaunchError, stack_ports

    if args.detach:
        return _detach(args)
    import signal

    def _terminate(*_: object) -> None:
        raise KeyboardInterrupt  # unwinds a start in progress through Launcher.up's clean-up

    signal.signal(signal.SIGTERM, _terminate)
    zport, ports = stack_ports(args.port_offset)
    zport = args.zenoh_port or zport
    try:
        services = tuple(args.only or START_ORDER) + (("ros2",) if args.ros2 else ())
        launcher = Launcher(args.run_dir, zport, ports, services,
                            health_timeout_s=args.timeout, profile=args.profile)
        print(f"starting Context-Nav stack (logs in {launcher.run_dir}/logs)", flush=True)
        stack = launcher.up()
    except LaunchError as exc:
        raise CliError(str(exc)) from None
    print(f"stack ready (profile {args.profile}):")
    for name, url in stack.urls().items():
        print(f"  {name:<11} {url}")
    urls = stack.urls()
    print(f"live viewer: {urls['planner']}/" if "planner" in urls else "", flush=True)
    if args.demo and {"sim", "planner"} <= set(urls):
        import os

        from contextnav.demo import run_demo

        print("running one demo episode (watch it in the viewer)...", flush=True)
        try:
            report = run_demo(urls["sim"], urls["planner"], stack.zenoh_endpoint, launcher.run_dir / "demo",
                              token=os.environ.get("CNAV_API_TOKEN"), log=lambda s: print(s, flush=True),
                              profile=args.profile)
            print(f"demo report: {report}", flush=True)
        except Exception as exc:  # the stack stays up for the user even if the demo fails
            print(f"demo episode failed: {exc}", flush=True)
    print("Ctrl-C stops the stack", flush=True)
    try:
        launcher.watch()
    except KeyboardInterrupt:
        pass
    finally:
        print("stopping...", flush=True)
        launcher.down()
        print("stopped")
    return 0


def run_down(args: argparse.Namespace) -> int:
    from stack.launcher import down

    stack = down(args.run_dir)
    if stack is None:
        print(f"no stack running from {args.run_dir}")
        return 0
    print(f"stopped {len(stack.procs)} processes")
    return 0
