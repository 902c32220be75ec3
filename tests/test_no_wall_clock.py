"""No test asserts a wall-clock duration or rate: those belong to bench/, where they are measured.

A grep-level check over the suite's own source.  It flags an ``assert`` that orders (``<``, ``>=``, ...)
a reading of a real clock (``time.monotonic``, ``time.perf_counter``, ``time.time``) or a value
computed from one in the same function, and an ``assert`` on a loop's rate, jitter or overruns outside
a test driven by a fake clock.  Timeouts passed to waits are fine: they bound a failure and are never
asserted; so are stamps from ``time.time()`` compared for equality inside messages.
"""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parent
CLOCKS = {"monotonic", "perf_counter", "monotonic_ns", "perf_counter_ns", "time", "time_ns"}
ORDER = (ast.Lt, ast.LtE, ast.Gt, ast.GtE)
LOOP_FIGURES = {"rate_hz", "overruns", "jitter_median_ms", "jitter_p99_ms", "jitter_max_ms", "max_late_ms"}


def _reads_clock(node: ast.AST) -> bool:
    return any(
        isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr in CLOCKS
        for n in ast.walk(node)
    )


def _names(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}


def _targets(node: ast.Assign | ast.AugAssign | ast.AnnAssign) -> set[str]:
    targets = node.targets if isinstance(node, ast.Assign) else [node.target]
    return {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}


def _clocked(func: ast.AST) -> set[str]:
    """Names in ``func`` assigned from a real clock, directly or through other such names."""
    assigns = [n for n in ast.walk(func) if isinstance(n, (ast.Assign, ast.AugAssign, ast.AnnAssign))]
    tainted: set[str] = set()
    changed = True
    while changed:
        changed = False
        for a in assigns:
            if a.value is None:
                continue
            if _reads_clock(a.value) or _names(a.value) & tainted:
                new = _targets(a) - tainted
                if new:
                    tainted |= new
                    changed = True
    return tainted


def _orders_time(node: ast.AST, tainted: set[str]) -> bool:
    return any(
        isinstance(n, ast.Compare)
        and any(isinstance(op, ORDER) for op in n.ops)
        and (_reads_clock(n) or bool(_names(n) & tainted))
        for n in ast.walk(node)
    )


def _loop_figure(node: ast.AST) -> bool:
    for n in ast.walk(node):
        key = n.slice if isinstance(n, ast.Subscript) else None
        if isinstance(key, ast.Constant) and key.value in LOOP_FIGURES:
            return True
        if isinstance(n, ast.Attribute) and n.attr in LOOP_FIGURES:
            return True
    return False


def violations(source: str, name: str) -> list[str]:
    tree = ast.parse(source, name)
    fake_clock = "FakeClock" in source
    out = []
    for func in ast.walk(tree):
        if not isinstance(func, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        tainted = _clocked(func)
        for node in ast.walk(func):
            if not isinstance(node, ast.Assert):
                continue
            if _orders_time(node.test, tainted):
                out.append(f"{name}:{node.lineno}: asserts a wall-clock time")
            elif not fake_clock and _loop_figure(node.test):
                out.append(f"{name}:{node.lineno}: asserts a loop's rate, jitter or overruns on a real clock")
    return out


def test_the_check_finds_what_it_looks_for() -> None:
    bad = """
def test_a():
    t0 = time.monotonic()
    work()
    waited = time.monotonic() - t0
    assert 0.25 < waited < 1.0

def test_b():
    assert summary["rate_hz"] == approx(20.0)

def test_c():
    assert stats.overruns <= 2

def test_e():
    sent = time.time()
    killed_at = time.time()
    assert killed_at - sent < 0.5
"""
    assert [v.split(": ", 1)[1] for v in violations(bad, "x.py")] == [
        "asserts a wall-clock time",
        "asserts a loop's rate, jitter or overruns on a real clock",
        "asserts a loop's rate, jitter or overruns on a real clock",
        "asserts a wall-clock time",
    ]
    good = """
def test_d():
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        poll()
    assert done
    msg = Msg(0, time.time())
    assert decode(encode(msg)) == msg
"""
    # a deadline bounds a loop; asserting on it is what is flagged
    assert violations(good, "y.py") == []


def test_no_test_asserts_wall_clock_time_or_rates() -> None:
    found = []
    for path in sorted(TESTS.rglob("*.py")):
        if "fixtures" in path.parts or path == Path(__file__).resolve():
            continue
        found += violations(path.read_text(), str(path.relative_to(TESTS)))
    assert found == []
