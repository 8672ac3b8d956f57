"""``contextnav bench NAME``: benchmarks that print tables (``--json`` for one JSON object).

Each module in ``bench/`` with a ``register(subparsers)`` function adds one NAME.
"""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    import bench
    from contextnav.cli import _discover

    p = sub.add_parser("bench", help="run a benchmark (bus, sim, parser, mapping, perception, verify, ...)")
    bsub = p.add_subparsers(dest="bench", metavar="NAME", required=True)
    for mod in _discover(bench):
        if hasattr(mod, "register"):
            mod.register(bsub)
