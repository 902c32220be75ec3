"""Two cycle results the same, to rounding: what every backend must give that the reference gives."""

from __future__ import annotations

import math
from collections.abc import Mapping

from pug_agent.results import CycleResult

TOL = 1e-9


def close(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or math.isclose(a, b, rel_tol=TOL, abs_tol=TOL)
    return a == b


def _same_attrs(a: Mapping[str, object], b: Mapping[str, object], what: str) -> None:
    assert a.keys() == b.keys(), (what, dict(a), dict(b))
    for k in a:
        assert close(a[k], b[k]), (what, k, a[k], b[k])


def _same_nested(
    a: Mapping[object, Mapping[str, float]], b: Mapping[object, Mapping[str, float]], what: str
) -> None:
    assert a.keys() == b.keys(), (what, set(a) ^ set(b))
    for k in a:
        _same_attrs(a[k], b[k], f"{what} {k}")


def assert_same(want: CycleResult, got: CycleResult) -> None:
    """``got`` (a backend's) is ``want`` (the reference's): beliefs, veracities, goals, utilities,
    intentions, controls, changes, predictions, next percepts, ledger and diagnostics."""
    a, b = want.state.instances, got.state.instances
    assert a.keys() == b.keys(), ("instances", set(a) ^ set(b))
    for k in a:
        assert close(a[k].veracity, b[k].veracity), ("veracity", k, a[k].veracity, b[k].veracity)
        _same_attrs(a[k].attrs, b[k].attrs, f"instance {k}")
    assert [x.key for x in want.beliefs] == [x.key for x in want.beliefs]
    assert {x.key for x in want.beliefs} == {x.key for x in got.beliefs}
    assert sorted(g.key for g in want.goals) == sorted(g.key for g in got.goals)  # type: ignore[type-var]
    ua, ub = want.utilities, got.utilities
    assert ua.keys() == ub.keys(), ("utilities", set(ua) ^ set(ub))
    for k in ua:
        assert close(ua[k].utility, ub[k].utility), ("utility", k, ua[k].utility, ub[k].utility)
        assert ua[k].pending_achievement == ub[k].pending_achievement, ("pending", k)
        _same_attrs(ua[k].attrs, ub[k].attrs, f"utility entry {k}")
        assert [(c.utility, c.paid_now) for c in ua[k].contributions] == [
            (c.utility, c.paid_now) for c in ub[k].contributions
        ] or all(
            close(x.utility, y.utility) and x.paid_now == y.paid_now
            for x, y in zip(ua[k].contributions, ub[k].contributions, strict=True)
        ), ("contributions", k)
    assert want.ledger.paid == got.ledger.paid, ("ledger", want.ledger.paid ^ got.ledger.paid)
    assert len(want.intentions) == len(got.intentions)
    for x, y in zip(want.intentions, got.intentions, strict=True):
        assert x.intention == y.intention and x.applicable == y.applicable, (x, y)
        assert close(x.activation, y.activation), (x.intention, x.activation, y.activation)
        _same_nested(x.controls, y.controls, f"controls of {x.intention}")
    _same_nested(want.controls, got.controls, "controls")
    _same_nested(want.changes, got.changes, "changes")
    pa = sorted((p.process, p.args, repr(sorted(p.changes))) for p in want.predictions)
    pb = sorted((p.process, p.args, repr(sorted(p.changes))) for p in got.predictions)
    assert pa == pb, ("predictions", pa, pb)
    assert len(want.next_percepts) == len(got.next_percepts)
    for e, f in zip(want.next_percepts, got.next_percepts, strict=True):
        assert e.key == f.key and e.veracity == f.veracity, (e, f)
        _same_attrs(e.attrs, f.attrs, f"next percept {e.key}")
    ma, mb = want.memory, got.memory  # what PID skills' intentions carry to the next cycle
    assert ma.keys() == mb.keys(), ("memory", set(ma) ^ set(mb))
    for k in ma:
        for what in ("integral", "mismatch", "rate"):
            x, y = getattr(ma[k], what), getattr(mb[k], what)
            assert close(x, y), ("memory", k, what, x, y)
    da = sorted((d.where, d.message) for d in want.diagnostics)
    db = sorted((d.where, d.message) for d in got.diagnostics)
    assert da == db, ("diagnostics", da, db)
