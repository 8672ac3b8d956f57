"""``contextnav serve SERVICE``: run one service (or the Zenoh router) in this process."""

from __future__ import annotations

import argparse
import importlib

SERVICE_NAMES = ("router", "sim", "llm_parser", "perception", "mapping", "planner", "ros2")
ALIASES = {"parser": "llm_parser"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run one service in the foreground")
    p.add_argument("service", choices=SERVICE_NAMES + tuple(ALIASES))
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.common.bus import BusSettings
    from services.common.settings import SettingsError, load_settings
    from stack.errors import CliError

    name = ALIASES.get(args.service, args.service)
    if name == "router":
        from contextnav.router import RouterSettings
        from contextnav.router import main as router_main

        try:
            return router_main(load_settings(RouterSettings))
        except SettingsError as exc:
            raise CliError(str(exc)) from None
    module = importlib.import_module(f"services.{name}.service")
    settings_cls = importlib.import_module(f"services.{name}.settings").Settings
    # The bus settings are read again inside the service's startup, where a bad CNAV_ZENOH_* would end
    # in uvicorn's traceback: check them here first so the user gets one line.
    try:
        settings = load_settings(settings_cls)
        load_settings(BusSettings)
    except SettingsError as exc:
        raise CliError(str(exc)) from None
    module.main(settings)
    return 0
