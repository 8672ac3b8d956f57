"""``contextnav relations --json FILE`` / ``--batch``: check spatial relations from viewpoints.

FILE holds ``{"relations": [[ref, tgt, rtype], ...], "instances": {name: {"center": [x, y], "z": h}}}``
(metres; no room map, so every viewpoint counts as in the room). Prints ``{"accepted", "viewpoint",
"per_relation"}``. ``--batch`` reads one such object per stdin line and writes one result per line; a bad
line gets ``{"error": "..."}`` on its output line and a non-zero exit at the end.
"""

from __future__ import annotations

import argparse
import json
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("relations", help="check relation triples against instance centres (Eq. 5 viewpoints)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--json", dest="json_file", metavar="FILE", help="one query object in a JSON file ('-' = stdin)")
    src.add_argument("--batch", action="store_true", help="JSON lines on stdin, one result line each")
    p.set_defaults(func=run)


def _check(obj: object) -> dict:
    from services.planner.relations import check_named

    if not isinstance(obj, dict):
        raise ValueError("expected a JSON object with 'relations' and 'instances'")
    rels, insts = obj.get("relations"), obj.get("instances")
    if not isinstance(rels, list):
        raise ValueError("relations: expected a list of [ref, tgt, rtype]")
    if not isinstance(insts, dict):
        raise ValueError("instances: expected an object name -> {center, z}")
    return check_named(rels, insts)


def run(args: argparse.Namespace) -> int:
    from contextnav.cli import CliError

    if args.batch:
        bad = 0
        for n, line in enumerate(sys.stdin, 1):
            if not line.strip():
                continue
            try:
                out = _check(json.loads(line))
            except (ValueError, json.JSONDecodeError) as exc:
                bad += 1
                out = {"error": f"line {n}: {exc}"}
            print(json.dumps(out), flush=True)
        if bad:
            raise CliError(f"{bad} input line(s) could not be checked")
        return 0
    try:
        text = sys.stdin.read() if args.json_file == "-" else open(args.json_file, encoding="utf-8").read()
    except OSError as exc:
        raise CliError(f"cannot read {args.json_file}: {exc.strerror}") from None
    try:
        out = _check(json.loads(text))
    except json.JSONDecodeError as exc:
        raise CliError(f"{args.json_file}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except ValueError as exc:
        raise CliError(f"{args.json_file}: {exc}") from None
    print(json.dumps(out))
    return 0
