"""``contextnav parse``: turn goal text into a ParsedGoal (JSON), one caption or a JSONL batch.

    contextnav parse --target dresser "the white dresser with a mirror on top, next to the bed"
    contextnav parse --batch < goals.jsonl > parsed.jsonl   # lines {"target", "text"} or
                                                            # {"target", "intrinsic_text", "extrinsic_text"}

Runs the parser in this process (no service needed); ``--backend llm`` uses the endpoint from
``CNAV_LLM_PARSER_LLM_URL`` / ``_LLM_MODEL``.
"""

from __future__ import annotations

import argparse
import json
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("parse", help="parse a goal caption into a structured goal (ParsedGoal JSON)")
    p.add_argument("text", nargs="?", help="goal caption (omit with --batch)")
    p.add_argument("--target", help="target category (inferred from the text when omitted)")
    p.add_argument("--intrinsic-text", help="InstanceNav-style intrinsic description")
    p.add_argument("--extrinsic-text", help="InstanceNav-style extrinsic/context description")
    p.add_argument("--backend", choices=("rules", "llm"), help="parser backend (default: the setting)")
    p.add_argument("--batch", action="store_true", help="read JSONL goals on stdin, write JSONL on stdout")
    p.add_argument("--indent", type=int, default=None, help="pretty-print single results")
    p.set_defaults(func=run)


def _goal(obj: dict, where: str):
    from contextnav.cli import CliError
    from services.llm_parser.goal_text import GoalText, GoalTextError

    allowed = {"text", "target", "intrinsic_text", "extrinsic_text", "backend"}
    extra = set(obj) - allowed - {"id", "expected"}
    if extra:
        raise CliError(f"{where}: unknown field(s) {sorted(extra)}")
    try:
        return GoalText.build(text=obj.get("text"), target=obj.get("target"),
                              intrinsic_text=obj.get("intrinsic_text"), extrinsic_text=obj.get("extrinsic_text"))
    except GoalTextError as exc:
        raise CliError(f"{where}: {exc}") from None


def run(args: argparse.Namespace) -> int:
    from contextnav.cli import CliError
    from services.llm_parser.goal_text import GoalTextError
    from services.llm_parser.parser import GoalParser

    parser = GoalParser()

    def parse_one(goal, backend):
        try:
            return parser.parse(goal, backend)
        except GoalTextError as exc:
            raise CliError(str(exc)) from None

    if args.batch:
        if args.text:
            raise CliError("--batch reads stdin; do not pass TEXT as well")
        for n, line in enumerate(sys.stdin, 1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as exc:
                raise CliError(f"line {n}: invalid JSON ({exc.msg})") from None
            if not isinstance(obj, dict):
                raise CliError(f"line {n}: expected a JSON object")
            goal = _goal(obj, f"line {n}")
            out = parse_one(goal, obj.get("backend") or args.backend)
            sys.stdout.write(out.model_dump_json() + "\n")
            sys.stdout.flush()
        return 0
    if not (args.text or args.intrinsic_text or args.extrinsic_text):
        raise CliError("give TEXT (or --intrinsic-text/--extrinsic-text), or use --batch")
    goal = _goal({"text": args.text, "target": args.target, "intrinsic_text": args.intrinsic_text,
                  "extrinsic_text": args.extrinsic_text}, "arguments")
    out = parse_one(goal, args.backend)
    print(out.model_dump_json(indent=args.indent))
    return 0
