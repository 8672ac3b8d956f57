"""``contextnav bench compare A B``: two results files of the same episodes, compared pair by pair.

Each file is the ``results.jsonl`` of a ``bench all`` report (or of ``contextnav run``). Rows are paired
by (split, episode id); only episodes present in both count. Per split it prints SR with a 95% Wilson
interval for each side, the discordant pairs (``b``: success in A only, ``c``: success in B only) with
McNemar's exact two-sided p-value, and the failure causes of each side (bench/attribution.py). Two
configurations judged on the same episodes differ by their discordant pairs; the rest is shared luck.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any


def wilson_interval(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval of a proportion k/n (0, 0 for n = 0)."""
    if n == 0:
        return 0.0, 0.0
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value for discordant counts b and c (binomial, p = 1/2)."""
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def paired(a_rows: list[dict[str, Any]], b_rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per split: n, SR (and interval) of each side, discordant pairs, McNemar p, causes of each side."""
    from bench.attribution import cause_table

    def key(r: dict[str, Any]) -> tuple[str, str]:
        return str(r.get("split", "")), str(r["episode_id"])

    a = {key(r): r for r in a_rows}
    b = {key(r): r for r in b_rows}
    out: dict[str, Any] = {}
    for split in sorted({k[0] for k in a.keys() & b.keys()}):
        ks = sorted(k for k in a.keys() & b.keys() if k[0] == split)
        sa = [bool(a[k]["success"]) for k in ks]
        sb = [bool(b[k]["success"]) for k in ks]
        n, ka, kb = len(ks), sum(sa), sum(sb)
        only_a = sum(x and not y for x, y in zip(sa, sb))
        only_b = sum(y and not x for x, y in zip(sa, sb))
        out[split] = {"episodes": n, "sr_a": ka / n, "sr_b": kb / n, "ci_a": wilson_interval(ka, n),
                      "ci_b": wilson_interval(kb, n), "only_a": only_a, "only_b": only_b,
                      "mcnemar_p": mcnemar_exact(only_a, only_b),
                      "causes_a": cause_table([a[k] for k in ks]), "causes_b": cause_table([b[k] for k in ks])}
    return out


def _read(path: Path) -> list[dict[str, Any]]:
    from bench.closed_loop import read_results
    from contextnav.errors import CliError

    if path.is_dir():
        path = path / "results.jsonl"
    if not path.exists():
        raise CliError(f"{path}: no such results file")
    rows = [r for r in read_results(path) if "episode_id" in r and "success" in r]
    if not rows:
        raise CliError(f"{path}: no result rows")
    return rows


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="pair two results files by episode: SR, intervals, McNemar, causes")
    p.add_argument("a", type=Path, help="results.jsonl (or a bench all report folder): the 'before' side")
    p.add_argument("b", type=Path, help="the same for the 'after' side")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bench.stats import table
    from contextnav.errors import CliError

    res = paired(_read(args.a), _read(args.b))
    if not res:
        raise CliError("the two files share no (split, episode) pair")
    if args.json:
        print(json.dumps(res))
        return 0
    rows = []
    for split, r in res.items():
        rows.append([split, r["episodes"], f"{r['sr_a']:.3f} [{r['ci_a'][0]:.2f}, {r['ci_a'][1]:.2f}]",
                     f"{r['sr_b']:.3f} [{r['ci_b'][0]:.2f}, {r['ci_b'][1]:.2f}]", r["only_a"], r["only_b"],
                     f"{r['mcnemar_p']:.4f}"])
    print(table(["split", "pairs", "SR A [95% CI]", "SR B [95% CI]", "A only", "B only", "McNemar p"], rows))
    causes = sorted({c for r in res.values() for c in (*r["causes_a"], *r["causes_b"])})
    print()
    print(table(["cause"] + [f"{s} {side}" for s in res for side in ("A", "B")],
                [[c] + [res[s][f"causes_{side}"].get(c, 0) for s in res for side in ("a", "b")] for c in causes]))
    return 0
