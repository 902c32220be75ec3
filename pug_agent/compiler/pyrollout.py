"""One rollout of one plan as generated scalar Python over a grounding.

A columnar grounding (:mod:`~pug_agent.compiler.colgrounding`) knows every match of every rule
against the percepts, and during a mental simulation only numbers change.  For one plan (which
intentions, how many times each), :func:`rollout_function` writes the whole simulation as one
Python function: every number the plan's rules read is a local variable (``w12``: column 12 of
the working array), every match a straight block of code (:mod:`~pug_agent.compiler.pycode`, as
the scalar backend's rules), the loop over steps, the ledger, the utilities, the stopping rules
in locals.  Only what some rule reads is computed: a concept instance no skill aims at and no
later rule matches is never evaluated (a rollout reports no diagnostics, and an instance nobody
reads changes nothing else).

It computes what :func:`~pug_agent.compiler.colrollouts.rollouts` computes for a batch of one.
Wherever the generated code raises (where the reference could fail, or a value could be out of
the ordinary), the caller runs that plan on the columnar backend instead, which evaluates the
failing rules carefully: so a rollout here is the columnar one whenever it finishes.
tests/compiler/test_differential.py checks both against one cycle after another.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Collection, Sequence
from typing import Any

import numpy as np

from pug_agent.compiler import ir
from pug_agent.compiler.builtins import BUILTINS
from pug_agent.compiler.codegen import Lines, Namespace, compile_source, literal
from pug_agent.compiler.colgrounding import Grounding
from pug_agent.compiler.colgroup import Gather, GroupRun
from pug_agent.compiler.colmemory import write_prior
from pug_agent.compiler.ground import NUM, Member
from pug_agent.compiler.pycode import Block, ExprCode, Fail, Steady
from pug_agent.draws import CURRENT
from pug_agent.errors import InternalError
from pug_agent.inference import InstanceKey
from pug_agent.motives import Ledger
from pug_agent.pid import NONE, Memory

RolloutFn = Callable[..., tuple[Any, ...]]
# Matches beyond which a rollout function is not worth writing: its source grows with them (some ten
# lines each), and checking and compiling it costs about half a millisecond per match, against a
# fraction of a microsecond per match and step saved (bench/planning.py; a scene of 50 objects).
MAX_MATCHES = 400
# what the generated code raises where the reference could fail (Fail: its own checks)
ERRORS = (Fail, ArithmeticError, ValueError, TypeError, KeyError, IndexError, RecursionError)


ALWAYS = None  # a column every plan's step reads
_LOCAL = re.compile(r"[a-z][0-9]+")  # a local of generated code (a column's, a temporary, a slot's)
_WRITES = re.compile(r"(?:^|: ) *(w[0-9]+) *[-+*/]?= ")  # a statement assigning a column's local


def _needed(need: dict[int, frozenset[int] | None], cols: set[int], who: frozenset[int] | None) -> None:
    """Note that ``who`` (ALWAYS, or these intentions) read columns ``cols``."""
    for c in cols:
        have = need.get(c, frozenset())
        need[c] = ALWAYS if (have is ALWAYS or who is ALWAYS) else have | who


def _col(g: Gather, j: int) -> int:
    kind, x = g
    if kind == "col":
        return int(x)
    if kind == "slice":
        return int(x[0]) + j
    return int(x[j])


class _Roll:
    """The source of one plan's rollout function."""

    def __init__(self, g: Grounding, dt: float) -> None:
        self.g = g
        self.n_int = len(g.intentions)
        self.dt = dt
        self.ns = Namespace()
        self.count = 0
        self.cols: set[int] = set()  # columns of the working array read or written as locals
        self.names: dict[int, str] = {}
        self.code = ExprCode(self.ns, lambda s: self.names[s], self.fresh)
        self.values = g.vocab.values
        self.ns.helper("_rg", range)
        for b in BUILTINS.values():
            for hname, fn in b.helpers.items():
                self.ns.helper(hname, fn)

    def fresh(self, prefix: str) -> str:
        self.count += 1
        return f"{prefix}{self.count}"

    def w(self, col: int) -> str:
        self.cols.add(int(col))
        return f"w{int(col)}"

    # ------------------------------------------------------------------ one match

    def match(
        self,
        run: GroupRun,
        mi: int,
        j: int,
        blk: Block,
        mismatch: str | None = None,
        memory: dict[int, str] | None = None,
    ) -> tuple[Block, list[str], str]:
        """Code for match ``j`` of member ``mi`` of ``run``: the block where it holds, its
        values (``run.kmembers[mi].outputs`` in order) and the local that says it held."""
        mem: Member = run.members[mi]
        km = run.kmembers[mi]
        ok = self.fresh("o")
        flag = blk.child()
        blk.lines.extend(flag.lines)
        conds = []
        for lhs, rhs in mem.equal:
            conds.append(f"{self.w(lhs[j])} == {self.w(rhs[j])}")
        for ecols, vcols in mem.held:
            conds.append(f"{self.w(ecols[j])} > 0.5 and {self.w(vcols[j])} >= thr")
        # a block of its own: no displacement computed for another match is reused here
        inner = Block(blk.floats)
        blk.nest(f"if {' and '.join(conds)}:" if conds else "if True:", inner)
        tested = bool(conds)
        self.names = {}
        for slot, kind in mem.kinds.items():
            if kind == NUM:
                name = self.w(mem.cols[slot][j])
                inner.floats.add(name)
            else:
                name = self.ns.const(self.values[int(mem.codes[slot][j])])
            self.names[slot] = name
        rule = mem.rule
        if rule.mismatch is not None:
            assert mismatch is not None
            self.names[rule.mismatch] = mismatch
            inner.floats.add(mismatch)
        for slot, name in (memory or {}).items():  # a PID skill's integral and rate
            self.names[slot] = name
            inner.floats.add(name)
        for steps in (rule.join.before, *rule.join.after):
            for s in steps:
                if isinstance(s, ir.Bind):
                    x = self.code.value(s.expr, inner)
                    if _LOCAL.fullmatch(x):  # a local the match does not write: the slot is it
                        self.names[s.slot] = x
                        continue
                    name = self.fresh("s")
                    self.names[s.slot] = name
                    inner.add(f"{name} = {x}")
                    if s.expr.type is ir.Type.NUM:
                        inner.floats.add(name)
                else:
                    x = self.code.gen(s.expr, inner)
                    tested = True
                    deeper = inner.child()
                    inner.nest(f"if {x}:", deeper)
                    inner = deeper
        outs = []
        for what, e in km.outputs:
            x = self.code.number(e, inner)
            v = self.fresh("v")
            if what == "value" and rule.kind is ir.Kind.CONCEPT:
                inner.add(f"{v} = 0.0 if {x} < 0.0 else (1.0 if {x} > 1.0 else {x})")
            elif _LOCAL.fullmatch(x):  # (read at once, before any column is written)
                v = x
            else:
                inner.add(f"{v} = {x}")
            outs.append(v)
        if not tested:
            return inner, outs, ""  # it holds whenever the code does not raise
        flag.add(f"{ok} = False")
        inner.add(f"{ok} = True")
        return inner, outs, ok

    # ------------------------------------------------------------------ the step

    def step(self) -> tuple[Lines, list[str], list[str], list[tuple[int, int, bool, str]]]:
        g = self.g
        body = Block()
        # who reads each column: ALWAYS (motives, processes, what they need), else the intentions
        # whose skills (and what those need) read it: computed only for plans that include one
        need: dict[int, frozenset[int] | None] = {}
        skill_matches: list[tuple[GroupRun, list[int]]] = []
        for run, which in g.skills:
            keep = [j for j in range(run.n) if run.members[0].static[j]]
            skill_matches.append((run, keep))
            for j in keep:
                assert run.mismatch is not None
                _needed(need, {*self._reads(run, 0, j), _col(run.mismatch, j)}, frozenset({int(which[j])}))
        mb = g.memory
        if mb is not None:  # a PID skill's intention reads its target's veracity, applicable or not
            for n, col in zip(mb.positions.tolist(), mb.target.tolist(), strict=True):
                _needed(need, {int(col)}, frozenset({int(n)}))
        for group in (g.motives, g.processes):
            for run in group:
                for mi, mem in enumerate(run.members):
                    for j in np.flatnonzero(mem.static).tolist():
                        _needed(need, self._reads(run, mi, j), ALWAYS)
        # concepts, last level first: an instance is computed if something reads its columns
        plan: list[list[tuple[str, int, list[tuple[GroupRun, int, int]], frozenset[int] | None]]] = []
        for runs in reversed(g.concepts):
            contributions = self.candidates(runs)
            level: list[tuple[str, int, list[tuple[GroupRun, int, int]], frozenset[int] | None]] = []
            for pred, by_inst in contributions.items():
                vcol, ecol, acols = g.inst_blocks[pred]
                for i, cands in sorted(by_inst.items()):
                    cols = [vcol + i, ecol + i, *(c + i for c in acols.values())]
                    readers = [need[c] for c in cols if c in need]
                    if not readers:
                        continue
                    who = ALWAYS if any(r is ALWAYS for r in readers) else frozenset().union(*readers)  # type: ignore[arg-type]  # no reader is ALWAYS on this branch
                    level.append((pred, i, cands, who))
                    for run, mi, j in cands:
                        _needed(need, self._reads(run, mi, j), who)
            plan.append(level)
        plan.reverse()
        for level in plan:
            for pred, i, cands, who in level:
                if who is ALWAYS:
                    self._instance(pred, i, cands, body)
                else:
                    guarded = body.child()
                    body.nest("if " + " or ".join(f"i{n} > 0.0" for n in sorted(who)) + ":", guarded)
                    self._instance(pred, i, cands, guarded)
        # motives: utilities per utility instance, what is still pending
        nk = len(g.ukeys)
        util: list[list[str]] = [[] for _ in range(nk)]
        pend: list[list[str]] = [[] for _ in range(nk)]
        paid: list[tuple[int, int, bool, str]] = []  # (motive, instance, achievement, local)
        achievement = {r.index: r.achievement for r in g.backend.program.motives}
        motive_of = {mem.rule.index: (run, mi) for run in g.motives for mi, mem in enumerate(run.members)}
        for m_index in g.motive_order:
            inst = g.motive_inst[m_index]
            uk = g.ukey_of[m_index]
            run, mi = motive_of[m_index]
            motive_matches = self.motive_matches(inst, run.members[mi])
            for i in range(inst.n):
                u, ex = self.fresh("u"), self.fresh("x")
                body.add(f"{u} = 0.0")
                body.add(f"{ex} = False")
                js = motive_matches.get(i, [])
                for j in js:
                    inner, outs, ok = self.match(run, mi, j, body)
                    took = inner if len(js) == 1 else body.child()
                    took.add(f"{u} = {outs[0]}")
                    took.add(f"{ex} = True")
                    if len(js) > 1:
                        body.nest(_when(ok, f"not {ex} or {outs[0]} > {u}"), took)
                k = int(uk[i])
                if achievement[m_index]:
                    p = self.fresh("p")
                    paid.append((m_index, i, True, p))
                    pn = "q" + p[1:]
                    pays = self.fresh("y")
                    body.add(f"{pays} = {ex} and {u} != 0.0 and not {p}")
                    pend[k].append(f"({ex} and {u} == 0.0 and not {p})")
                    util[k].append(f"({u} if {pays} else 0.0)")
                    body.add(f"if {pays}: {pn} = True")
                else:
                    scaled = u if self.dt == 1.0 else f"{u} * {literal(self.dt)}"
                    util[k].append(f"({scaled} if {ex} else 0.0)")
        # controls of the included intentions, summed, then written on their entities
        mism = self._advance(body)  # the PID skills' integrals and rates first (colmemory)
        sums: dict[int, str] = {}
        for (run, which), (_, keep), lands in zip(g.skills, skill_matches, g.skill_outs, strict=True):
            assert run.mismatch is not None
            oks: dict[int, tuple[list[str], str]] = {}
            for j in keep:
                n = int(which[j])
                guarded = body.child()  # only for the plans that include its intention
                body.nest(f"if i{n} > 0.0:", guarded)
                mm = self.fresh("m")
                guarded.add(f"{mm} = 1.0 - {self.w(_col(run.mismatch, j))}")
                _, outs, ok = self.match(run, 0, j, guarded, mm, self._memory(run.rules[0], n))
                oks[j] = (outs, f"i{n} > 0.0 and {ok}" if ok else f"i{n} > 0.0")
                guarded.add(_then(ok, f"a{n} = True"))
            for k, where, land_cols in lands:
                for j, col in zip(where.tolist(), land_cols.tolist(), strict=True):
                    if j not in oks:
                        continue
                    outs, ok = oks[j]
                    self._sum(sums, col, "c", ok, f"{outs[k]} * i{int(which[j])}", body)
        limited = self.limits()
        for col in g.ctl_written.tolist():
            total = sums.get(col, "0.0")
            if col in limited:  # as ref.limited: NaN stays NaN
                lw, h = limited[col]
                t = self.fresh("t")
                body.add(f"{t} = {total}")
                total = f"({h} if {t} > {h} else ({lw} if {t} < {lw} else {t}))"
            body.add(f"{self.w(col)} = {total}")
        self._carry(body, mism)
        # predictions: changes summed, then added
        deltas: dict[int, str] = {}
        for run, per_member in zip(g.processes, g.change_outs, strict=True):
            for mi, (mem, per_output) in enumerate(zip(run.members, per_member, strict=True)):
                got = {j: self.match(run, mi, j, body)[1:] for j in np.flatnonzero(mem.static).tolist()}
                for k, (where, change_cols) in enumerate(per_output):
                    for j, col in zip(where.tolist(), change_cols.tolist(), strict=True):
                        if j not in got:
                            continue
                        outs, ok = got[j]
                        self._sum(deltas, col, "d", ok, outs[k], body)
        for col, d in deltas.items():
            w = self.w(col)
            nx = self.fresh("n")
            body.add(f"{nx} = {w} + {d}")
            body.add(f"if {nx} - {nx}: {nx} = {w}")  # a sum that overflows leaves the value as it was
            if self.dt != 1.0:
                body.add(f"{nx} = {w} + ({nx} - {w}) * {literal(self.dt)}")
            body.add(f"{w} = {nx}")
        utils = [" + ".join(parts) if parts else "0.0" for parts in util]
        pending = [" or ".join(parts) if parts else "False" for parts in pend]
        return body.lines, utils, pending, paid

    def _advance(self, body: Block) -> dict[int, str]:
        """This step's integral and rate of each PID skill's intention the plan includes, as
        colmemory.advance; the local holding each one's mismatch, by intention."""
        mb = self.g.memory
        out: dict[int, str] = {}
        if mb is None:
            return out
        for i, (n, col, limit) in enumerate(zip(mb.positions.tolist(), mb.target.tolist(), mb.limit.tolist(),
                                                strict=True)):  # fmt: skip
            guarded = body.child()
            body.nest(f"if i{n} > 0.0:", guarded)
            e = out[n] = self.fresh("e")
            ci, cd = self.w(mb.integral + i), self.w(mb.rate + i)
            pi, pm, ps = (self.w(at + i) for at in (mb.prior_integral, mb.prior_mismatch, mb.prior_seen))
            guarded.add(f"{e} = 1.0 - {self.w(col)}")
            guarded.add(f"{ci} = ({pi} if {ps} > 0.5 else 0.0) + {e}")
            if limit != float("inf"):
                guarded.add(f"if {ci} > {literal(limit)}: {ci} = {literal(limit)}")
            guarded.add(f"{cd} = ({e} - {pm}) if {ps} > 0.5 else 0.0")
        return out

    def _memory(self, rule: ir.Rule, n: int) -> dict[int, str]:
        """The locals a PID skill's match of intention ``n`` reads its integral and rate from."""
        mb = self.g.memory
        if mb is None or not rule.remembers:
            return {}
        i = mb.index[n]
        out = {}
        if rule.integral is not None:
            out[rule.integral] = self.w(mb.integral + i)
        if rule.rate is not None:
            out[rule.rate] = self.w(mb.rate + i)
        return out

    def _carry(self, body: Block, mism: dict[int, str]) -> None:
        """Each included PID intention's track into its prior columns, for the next step."""
        mb = self.g.memory
        if mb is None:
            return
        for i, n in enumerate(mb.positions.tolist()):
            guarded = body.child()
            body.nest(f"if i{n} > 0.0:", guarded)
            guarded.add(f"{self.w(mb.prior_integral + i)} = {self.w(mb.integral + i)}")
            guarded.add(f"{self.w(mb.prior_mismatch + i)} = {mism[n]}")
            guarded.add(f"{self.w(mb.prior_seen + i)} = 1.0")

    def candidates(self, runs: list[GroupRun]) -> dict[str, dict[int, list[tuple[GroupRun, int, int]]]]:
        """The matches of one level's concept rules by the instance each gives: predicate ->
        instance -> (run, member, match), in order."""
        out: dict[str, dict[int, list[tuple[GroupRun, int, int]]]] = {}
        for run in runs:
            for mi, mem in enumerate(run.members):
                inst = self.g.instances[mem.rule.name]
                of = inst.of_match[self._member_index(inst, run, mi)]
                for j in np.flatnonzero(mem.static).tolist():
                    i = int(of[j])
                    if i >= 0:
                        out.setdefault(mem.rule.name, {}).setdefault(i, []).append((run, mi, j))
        return out

    @staticmethod
    def motive_matches(inst: Any, mem: Any) -> dict[int, list[int]]:
        """A motive's matches by the utility instance each gives: instance -> matches, in order."""
        out: dict[int, list[int]] = {}
        for j in np.flatnonzero(mem.static).tolist():
            i = int(inst.of_match[0][j])
            if i >= 0:
                out.setdefault(i, []).append(j)
        return out

    def limits(self) -> dict[int, tuple[str, str]]:
        """The declared limits of the summed controls: column -> (low, high) as literals."""
        g = self.g
        if g.ctl_limited is None:
            return {}
        at, los, his = g.ctl_limited
        limits = zip(at.tolist(), los.tolist(), his.tolist(), strict=True)
        return {int(c): (literal(float(lo)), literal(float(hi))) for c, lo, hi in limits}

    def _member_index(self, inst: Any, run: GroupRun, pos: int) -> int:
        """Which of ``inst.of_match`` belongs to member ``pos`` of ``run`` (members in level order)."""
        n = 0
        for runs in self.g.concepts:
            for r in runs:
                for p, mem in enumerate(r.members):
                    if mem.rule.name != inst.pred:
                        continue
                    if r is run and p == pos:
                        return n
                    n += 1
        raise AssertionError("a member not among its predicate's")

    def _reads(self, run: GroupRun, mi: int, j: int) -> set[int]:
        mem = run.members[mi]
        out = {int(mem.cols[s][j]) for s, k in mem.kinds.items() if k == NUM}
        out |= {int(a[j]) for a, _ in mem.equal} | {int(b[j]) for _, b in mem.equal}
        out |= {int(e[j]) for e, _ in mem.held} | {int(v[j]) for _, v in mem.held}
        return out

    def _instance(self, pred: str, i: int, cands: list[tuple[GroupRun, int, int]], body: Block) -> bool:
        """An instance's veracity, existence (1.0 or 0.0) and numeric attributes, in its columns:
        its best match.  True: it always exists (one match, with no condition)."""
        g = self.g
        inst = g.instances[pred]
        vcol, ecol, acols = g.inst_blocks[pred]
        attrs = [self.w(acols[a] + i) for a in inst.numeric]
        return self.best(inst.numeric, cands, self.w(vcol + i), self.w(ecol + i), attrs, body, ("1.0", "0.0"))

    def best(
        self,
        numeric: list[str],
        cands: list[tuple[GroupRun, int, int]],
        v: str,
        ex: str,
        attrs: list[str],
        body: Block,
        truth: tuple[str, str],
    ) -> bool:
        """The best of the matches ``cands`` into locals: its value ``v``, ``ex`` set to
        ``truth[0]`` (else ``truth[1]``), its numeric head attributes ``attrs`` (ties go to the
        smaller attributes, name by name, then to the first).  True: one match, with no
        condition, so that it always exists (``v``, ``ex`` and ``attrs`` then set by it alone)."""
        rank = [attrs[numeric.index(a)] for a in sorted(numeric)]
        zeros = Lines()  # (none when one match always gives it)
        body.lines.extend(zeros)
        zeros.add(f"{v} = 0.0")
        zeros.add(f"{ex} = {truth[1]}")
        for a in attrs:
            zeros.add(f"{a} = 0.0")
        for run, mi, j in cands:
            inner, outs, ok = self.match(run, mi, j, body)
            val, got = outs[0], outs[1:]
            better = f"{val} > {v}"
            if rank and len(cands) > 1:
                mine = [got[numeric.index(a)] for a in sorted(numeric)]
                lhs = "(" + ", ".join(mine) + ",)"
                rhs = "(" + ", ".join(rank) + ",)"
                better = f"{val} > {v} or ({val} == {v} and {lhs} < {rhs})"
            keep = inner if len(cands) == 1 else body.child()
            keep.add(f"{v} = {val}")
            keep.add(f"{ex} = {truth[0]}")
            for a, x in zip(attrs, got, strict=True):
                keep.add(f"{a} = {x}")
            if len(cands) > 1:
                body.nest(_when(ok, f"not {ex} or {better}"), keep)
            elif not ok:
                zeros.items.clear()
                return True
        return False

    def _sum(self, sums: dict[int, str], col: int, prefix: str, ok: str, v: str, body: Block) -> None:
        """Add ``v`` (where ``ok`` holds) into the sum of column ``col``, from 0.0 in order."""
        c = sums.get(col)
        if c is None:
            c = sums[col] = self.fresh(prefix)
            if not ok:
                body.add(f"{c} = 0.0 + {v}")
                return
            body.add(f"{c} = 0.0")
        body.add(_then(ok, f"{c} += {v}"))

    # ------------------------------------------------------------------ the function

    def source(self) -> str:
        g = self.g
        steady = self.code.steady = Steady(f"w{c}" for c in g.steady_columns())
        step, utils, pending, paid = self.step()
        written = {m.group(1) for line in step.text().splitlines() for m in _WRITES.finditer(line)}
        if written & steady.names:  # never so: the columns are read only (a guard all the same)
            raise InternalError(f"a rollout's step writes {sorted(written & steady.names)}")
        nk = len(g.ukeys)
        ni = self.n_int
        out = Lines()
        fast = ", ".join(f"{h}={h}" for h in sorted(n for n in self.ns.values if n.startswith("_")))
        out.add(f"def rol(W, H, PD, FO, CK, CF, SG, thr, IN, {fast}):")
        b = Lines()
        for col in sorted(self.cols):
            b.add(f"w{col} = W[{col}]")
        for n, (_, _, _, p) in enumerate(paid):
            b.add(f"{p} = PD[{n}]")
        for k in range(nk):
            b.add(f"fo{k} = FO[{k}]")
            b.add(f"ck{k} = CK[{k}]")
            b.add(f"ng{k} = 0.0")
            b.add(f"nf{k} = -1")
            b.add(f"pe{k} = False")
        for n in range(ni):
            b.add(f"a{n} = False")
            b.add(f"i{n} = IN[{n}]")
        b.add("tt = 0.0")
        b.add("rn = 0")
        b.add("gv = False")
        b.add("al = True")
        b.extend(steady.before.lines)  # what is the same at every step
        b.add("for t in _rg(H):")
        loop = Lines()
        for _, _, _, p in paid:
            loop.add(f"q{p[1:]} = {p}")
        loop.extend(step)
        for k in range(nk):
            loop.add(f"uk{k} = {utils[k]}")
            loop.add(f"pe{k} = {pending[k]}")
        loop.add("tt += " + (" + ".join(f"uk{k}" for k in range(nk)) if nk else "0.0"))
        for k in range(nk):
            neg = Lines()
            neg.add(f"ng{k} += uk{k}")
            neg.add(f"if nf{k} < 0: nf{k} = t")
            loop.add(f"if uk{k} < 0.0:")
            loop.extend(neg, 1)
        for _, _, _, p in paid:
            loop.add(f"{p} = q{p[1:]}")
        loop.add("rn = t + 1")
        left = " or ".join(f"(pe{k} and fo{k})" for k in range(nk)) if nk else "False"
        loop.add(f"st = SG and not ({left})")
        cut = " or ".join(f"(ck{k} and ng{k} <= CF)" for k in range(nk)) if nk else "False"
        loop.add(f"if {cut}:")
        loop.add("gv = True", 1)
        loop.add("st = True", 1)
        loop.add("if st:")
        loop.add("al = False", 1)
        loop.add("break", 1)
        b.extend(loop, 1)
        for col in sorted(self.cols):
            b.add(f"W[{col}] = w{col}")
        lists = {
            "NG": [f"ng{k}" for k in range(nk)],
            "NF": [f"nf{k}" for k in range(nk)],
            "PE": [f"pe{k}" for k in range(nk)],
            "AP": [f"a{n}" for n in range(ni)],
            "PA": [p for _, _, _, p in paid],
        }
        for name, items in lists.items():
            b.add(f"{name} = [" + ", ".join(items) + "]")
        b.add("return tt, rn, NF, NG, AP, PE, W, PA, al, gv")
        out.extend(b, 1)
        self.paid = [(m, i) for m, i, _, _ in paid]
        return out.text()


def _when(ok: str, cond: str) -> str:
    return f"if {ok} and ({cond}):" if ok else f"if {cond}:"


def _then(ok: str, stmt: str) -> str:
    return f"if {ok}: {stmt}" if ok else stmt


def fits(g: Grounding) -> bool:
    """Is ``g`` small enough (at most :data:`MAX_MATCHES` matches that can hold) for a rollout function?"""
    runs = [r for runs in g.concepts for r in runs] + g.motives + g.processes + [r for r, _ in g.skills]
    n = 0
    for run in runs:
        for mem in run.members:
            n += int(np.count_nonzero(mem.static))
            if n > MAX_MATCHES:
                return False
    return True


def rollout_function(g: Grounding, dt: float) -> tuple[str, RolloutFn, list[Any]]:
    """The source of a rollout on ``g`` (of any plan of its intentions, each included a number of
    times), its function, and the achievement instances (motive, instance) whose paid flags it
    takes and returns, in order; made once per grounding and step size."""
    cache: dict[object, tuple[str, RolloutFn, list[Any]]] = g.__dict__.setdefault("_rollouts", {})
    key = dt
    got = cache.get(key)
    if got is None:
        r = _Roll(g, dt)
        text = r.source()
        scope = compile_source(text, r.ns.values, "<pug rollout>")
        got = cache[key] = (text, scope["rol"], r.paid)
    return got


def rollout(
    g: Grounding,
    include: Sequence[float],
    horizon: int,
    ledger: Ledger,
    until: Collection[InstanceKey] | None,
    threshold: float,
    dt: float = 1.0,
    give_up: tuple[InstanceKey, float] | None = None,
    stop_on_goals: bool = True,
    memory: Memory | None = None,
) -> dict[str, Any]:
    """One plan simulated as :func:`~pug_agent.compiler.colrollouts.rollouts` simulates a batch
    of one, with the same keys (arrays of one row), PID skills' intentions starting from
    ``memory``, the knowledge's draws nominal (pug_agent.draws).  Raises one of :data:`ERRORS`
    where the generated code could not go on; the caller then asks the columnar backend."""
    _, fn, paid_keys = rollout_function(g, dt)
    ukeys = g.ukeys
    uindex = {k: i for i, k in enumerate(ukeys)}
    pd = [(m, (g.motive_inst[m].pred, g.motive_inst[m].ids[i])) in ledger.paid for m, i in paid_keys]
    focus = set(until) if until is not None else None
    fo = [focus is None or k in focus for k in ukeys]
    ck = [False] * len(ukeys)
    cf = 0.0
    if give_up is not None and give_up[0] in uindex:
        ck[uindex[give_up[0]]] = True
        cf = give_up[1]
    if g.memory is not None:
        w = g.initial.copy()
        write_prior(g.memory, w, g.intentions, memory or NONE)
        w0 = w.tolist()
    else:
        w0 = g.initial.tolist()
    inc = [float(x) for x in include]
    token = CURRENT.set(None)  # nominal draws, whatever the caller's context holds
    try:
        tot, ran, nf, ng, ap, pe, w, pa, alive, gave = fn(
            w0, horizon, pd, fo, ck, cf, stop_on_goals, threshold, inc
        )
    finally:
        CURRENT.reset(token)
    paid = {}
    for m in g.motive_order:
        paid[m] = np.zeros((1, g.motive_inst[m].n), dtype=bool)
    for (m, i), p in zip(paid_keys, pa, strict=True):
        paid[m][0, i] = p
    return {
        "total": np.array([tot]),
        "steps": np.array([ran]),
        "neg_first": np.array([nf], dtype=np.int64).reshape(1, len(ukeys)),
        "neg_total": np.array([ng], dtype=float).reshape(1, len(ukeys)),
        "applicable": np.array([ap], dtype=bool).reshape(1, len(include)),
        "pending": np.array([pe], dtype=bool).reshape(1, len(ukeys)),
        "final_w": np.array([w]),
        "paid": paid,
        "alive": np.array([alive]),
        "gave_up": np.array([gave]),
    }
