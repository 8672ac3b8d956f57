"""``contextnav schemas --out DIR``: the JSON Schema of every protocol message, one file each."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("schemas", help="write the JSON Schema of every message model")
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from contextnav.cli import CliError
    from services.common.messages import ALL_MESSAGES, PROTOCOL_VERSION

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"cannot create {out}: {exc.strerror}") from None
    for model in ALL_MESSAGES:
        schema = model.model_json_schema()
        schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        schema["x-protocol-version"] = PROTOCOL_VERSION
        if model.ARRAYS:
            schema["x-arrays"] = {k: {"dtypes": list(d), "rank": r, "required": k in model.REQUIRED_ARRAYS}
                                  for k, (d, r) in model.ARRAYS.items()}
        (out / f"{model.__name__}.schema.json").write_text(json.dumps(schema, indent=2) + "\n")
    print(f"wrote {len(ALL_MESSAGES)} schemas to {out}")
    return 0
