"""``contextnav up [--detach]`` and ``contextnav down``: the whole stack as local processes."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="start every service on loopback (router, sim, parser, perception, "
                                  "mapping, planner)")
    p.add_argument("--detach", action="store_true", help="return once all services are ready")
    p.add_argument("--run-dir", default="run", help="where logs and stack.json go (default: ./run)")
    p.add_argument("--zenoh-port", type=int, default=None, help="router TCP port (default 7447)")
    p.add_argument("--port-offset", type=int, default=0, help="add this to every default HTTP port")
    p.add_argument("--only", nargs="+", default=None, metavar="SERVICE", help="start only these services")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds to wait for each /health")
    p.set_defaults(func=run_up)
    d = sub.add_parser("down", help="stop a stack started with 'up --detach'")
    d.add_argument("--run-dir", default="run")
    d.set_defaults(func=run_down)


def run_up(args: argparse.Namespace) -> int:
    from contextnav.cli import CliError
    from contextnav.launcher import START_ORDER, LaunchError, Launcher
    from services.common.settings import DEFAULT_PORTS, DEFAULT_ZENOH_PORT

    ports = {k: v + args.port_offset for k, v in DEFAULT_PORTS.items()}
    zport = args.zenoh_port or DEFAULT_ZENOH_PORT + args.port_offset
    try:
        launcher = Launcher(args.run_dir, zport, ports, tuple(args.only or START_ORDER),
                            health_timeout_s=args.timeout)
        print(f"starting Context-Nav stack (logs in {launcher.run_dir}/logs)", flush=True)
        stack = launcher.up()
    except LaunchError as exc:
        raise CliError(str(exc)) from None
    print("stack ready:")
    for name, url in stack.urls().items():
        print(f"  {name:<11} {url}")
    if args.detach:
        print(f"detached; stop with: contextnav down --run-dir {args.run_dir}")
        return 0
    print("Ctrl-C stops the stack")
    try:
        launcher.watch()
    finally:
        print("stopping...", flush=True)
        launcher.down()
        print("stopped")
    return 0


def run_down(args: argparse.Namespace) -> int:
    from contextnav.launcher import down

    stack = down(args.run_dir)
    if stack is None:
        print(f"no stack running from {args.run_dir}")
        return 0
    print(f"stopped {len(stack.procs)} processes")
    return 0
