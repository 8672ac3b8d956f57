"""``contextnav serve SERVICE``: run one service (or the Zenoh router) in this process."""

from __future__ import annotations

import argparse
import importlib

SERVICE_NAMES = ("router", "sim", "llm_parser", "perception", "mapping", "planner")
ALIASES = {"parser": "llm_parser"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run one service in the foreground")
    p.add_argument("service", choices=SERVICE_NAMES + tuple(ALIASES))
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    name = ALIASES.get(args.service, args.service)
    if name == "router":
        from contextnav.router import main as router_main

        return router_main()
    module = importlib.import_module(f"services.{name}.service")
    module.main()
    return 0
