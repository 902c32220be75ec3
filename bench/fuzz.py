"""The boundary under fuzzed payloads: what became of 100,000 hostile payloads per message type.

    python bench/fuzz.py [--count N] [--seed S] [--quick] [--json]

Each payload of ``pug_agent.transport.fuzz`` (random bytes, mutated valid messages, nesting up to
msgpack's own limit and past it, huge arrays, maps and strings, NaN and infinity, integers at msgpack's
edges, unknown keys) goes through the receivers' own path (``Counters.admit``, with the order check for
percepts and controls, as the agent and the simulator do).  The first table says, per message type, how
many were accepted, rejected (by code), and escaped as an exception (must be 0), and whether every one
was counted; the second what decoding a valid message costs, the full boundary beside a bare
``msgpack.unpackb`` and the nesting check alone, measured side by side in this run.

Exit 1 if anything escaped, if an accepted message does not encode back to itself, or if a payload was
not counted.  Times are wall-clock on this machine and move with its load: compare columns of one run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import msgpack

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.transport import codec, fuzz  # noqa: E402


def fuzz_table(count: int, seed: int) -> list[fuzz.Result]:
    return [fuzz.run(kind, count, seed) for kind in codec.KINDS]


def _per_call_us(fn: Any, n: int) -> float:
    best = float("inf")
    for _ in range(5):  # the best of five runs: the least disturbed by the other processes
        start = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - start) / n)
    return best * 1e6


def cost_rows(n: int) -> list[dict[str, Any]]:
    rows = []
    for kind in codec.KINDS:
        payload = codec.encode(fuzz.sample(kind))
        obj = msgpack.unpackb(payload)
        bare = _per_call_us(lambda p=payload: msgpack.unpackb(p), n)
        depth = _per_call_us(lambda o=obj: codec._check_depth(o), n)
        full = _per_call_us(lambda k=kind, p=payload: codec.decode(k, p), n)
        rows.append(
            {"kind": kind, "bytes": len(payload), "unpackb_us": bare, "depth_us": depth, "decode_us": full}
        )
    return rows


def print_tables(results: list[fuzz.Result], costs: list[dict[str, Any]]) -> None:
    kinds = [r.kind for r in results]
    codes = [c for c in codec.REJECTS if any(c in r.rejected for r in results)]
    rows: list[tuple[str, list[str]]] = [
        ("payloads", [f"{r.payloads:,}" for r in results]),
        ("accepted", [f"{r.accepted:,}" for r in results]),
        *((f"rejected: {c}", [f"{r.rejected.get(c, 0):,}" for r in results]) for c in codes),
        ("rejected in all", [f"{sum(r.rejected.values()):,}" for r in results]),
        ("escaped (must be 0)", [f"{r.escaped}" for r in results]),
        ("internal (must be 0)", [f"{r.rejected.get('internal', 0)}" for r in results]),
        ("accepted, not faithful (0)", [f"{r.unfaithful}" for r in results]),
        ("counted = payloads", ["yes" if r.counted == r.payloads else "NO" for r in results]),
        ("time (s)", [f"{r.seconds:.1f}" for r in results]),
        ("per payload (us)", [f"{r.seconds / max(1, r.payloads) * 1e6:.0f}" for r in results]),
    ]
    head = f"{'':<28}" + "".join(f"{k:>11}" for k in kinds)
    print(head)
    print("-" * len(head))
    for name, cells in rows:
        print(f"{name:<28}" + "".join(f"{c:>11}" for c in cells))
    print()
    head = f"{'valid message':<14}{'bytes':>7}{'unpackb':>11}{'depth check':>13}{'decode':>10}"
    head += f"{'decode/unpackb':>16}"
    print(head)
    print("-" * len(head))
    for c in costs:
        print(
            f"{c['kind']:<14}{c['bytes']:>7}{c['unpackb_us']:>9.1f}us{c['depth_us']:>11.1f}us"
            f"{c['decode_us']:>8.1f}us{c['decode_us'] / c['unpackb_us']:>15.1f}x"
        )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--count", type=int, default=100_000, metavar="N", help="payloads per type (100,000)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="the fuzzer's seed (0)")
    p.add_argument("--quick", action="store_true", help="10,000 payloads per type (a smoke run)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    count = 10_000 if args.quick else args.count
    results = fuzz_table(count, args.seed)
    costs = cost_rows(2_000 if args.quick else 10_000)
    if args.json:
        out = {"seed": args.seed, "fuzz": [vars(r) for r in results], "decode_cost": costs}
        print(json.dumps(out, indent=2))
    else:
        print(f"fuzzed payloads per message type (seed {args.seed}); the machine may be shared\n")
        print_tables(results, costs)
    bad = [r.kind for r in results if r.escaped or r.unfaithful or r.counted != r.payloads]
    bad += [r.kind for r in results if r.rejected.get("internal")]
    if bad:
        print(f"FAILED: {', '.join(sorted(set(bad)))}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
