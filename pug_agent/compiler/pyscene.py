"""One cycle on one scene as generated scalar Python: the scalar backend's fast path for a scene
seen again.

A live agent, a planner's candidates and a simulation run cycle after cycle on percepts of the
same entities, with the same ids and names, where only numbers change.  Once such a scene has
been seen often enough (:class:`SceneCycles`), its grounding (:mod:`~pug_agent.compiler.colgrounding`:
every match of every rule, the names and ids resolved) is written as one Python function, as a
rollout is (:mod:`~pug_agent.compiler.pyrollout`): every match a straight block over locals,
every instance, utility, control and change a local, the stores, results and next percepts
built at the end in the form the scalar backend's generated cycle returns them, so that the
backend makes its result of either in one way.

The function checks first that the percepts and intentions are the scene's (the same entities
in the same order, the same attributes, the same names, every number a finite float: what the
percepts' check would pass unchanged) and returns None otherwise.  Wherever its code raises (a
failure the reference could report, a value out of the ordinary), the cycle is run the general
way, which reports it: so a cycle here is the scalar backend's whenever it finishes.  What it
does not write raises :class:`Unsupported` when the scene is first grounded, and that scene then
always goes the general way: knowledge that draws, recursive concepts, PID skills, a control
or change for an entity not perceived, steps that run before any element.
tests/compiler/test_scenes.py checks it against the general way on generated knowledge.
"""

from __future__ import annotations

import logging
import re
import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from pug_agent.compiler import ir
from pug_agent.compiler import reference as ref
from pug_agent.compiler.codegen import Lines, compile_source, literal
from pug_agent.compiler.colgrounding import Grounding
from pug_agent.compiler.colgroup import GroupRun
from pug_agent.compiler.ground import STATIC, Unsupported, decode
from pug_agent.compiler.pycode import Block, Steady
from pug_agent.compiler.pyrollout import ERRORS, _col, _Roll, fits
from pug_agent.frame import Frame
from pug_agent.hierarchy import has_composites
from pug_agent.memory import Entity, PerceptList, WorkingMemory, check_percepts
from pug_agent.motives import Ledger
from pug_agent.results import CycleResult
from pug_agent.skills import Intention, IntentionResult

if TYPE_CHECKING:
    from pug_agent.compiler.columnar import ColumnarBackend
    from pug_agent.compiler.scalar import ScalarBackend

SceneFn = Callable[..., Any]
log = logging.getLogger("pug.compiler")
MAX_PERCEPTS = 32  # scenes beyond it always go the general way (their shape is not even looked at)
_KEPT = 8  # scene functions kept (the oldest forgotten first)
# Writing a scene function costs about as much as a thousand general cycles of its scene, whatever
# its size (bench/cycle.py: 15-20 ms for 4 objects, a general cycle 20-35 us; 80-105 ms for 30,
# 100 us): it pays for itself after some thousand cycles more.  A cycle that writes it waits that
# long, so it is written once the scene has been seen that many times (then no run of cycles costs
# more than twice what it would cost with the better choice made from the start).
WRITE_AFTER = 1000  # a scene is written once it has been seen this many times before
# Looking a scene up costs its cycle the percepts' check and the shape it is looked up by (3-7 us
# at 4 objects, a general cycle 20-35 us): a scene not written yet is looked at on one cycle in
# LOOK_EVERY (fewer when it is written after fewer sightings), each look counted as that many
# sightings, and a scene it does not write on one cycle in LOOK_EVERY; the others go the general
# way unlooked.
LOOK_EVERY = 32
# Past the first few written, another is written only while those have run, on average, the
# cycles that pay for one (scenes that change all the time are not written).
WRITTEN_FREELY = 16
PAYS_AFTER = 1000


class _Scene(_Roll):
    """The source of one scene's cycle function."""

    def __init__(self, g: Grounding, scalar: ScalarBackend, percepts: Sequence[Entity]) -> None:
        super().__init__(g, 1.0)
        self.scalar = scalar
        self.percepts = list(percepts)
        ns = self.ns
        from pug_agent.compiler.scalar import add_held

        ns.helper("_WMG", WorkingMemory.grouped)
        ns.helper("_HELD", add_held)
        ns.helper("_IR", IntentionResult)
        ns.helper("_Ent", Entity)
        ns.helper("_PL", PerceptList)
        ns.helper("_NA", {})  # a motive's best match with no head attributes (read only, as scalar's)

    # ------------------------------------------------------------------ the cycle

    def body(self) -> tuple[Block, list[str]]:
        g = self.g
        body = Block()
        self.computed: list[tuple[str, int]] = []  # the instances computed (the others: none)
        self.always: set[tuple[str, int]] = set()  # those that always exist
        # inference: every possible instance, level by level (what it matches computed before)
        for runs in g.concepts:
            for run in runs:
                for mi, mem in enumerate(run.members):
                    _same_numbers(run, mi, g.instances[mem.rule.name])
            for pred, by_inst in self.candidates(runs).items():
                for i, cs in sorted(by_inst.items()):
                    if self._instance(pred, i, cs, body):
                        self.always.add((pred, i))
                    self.computed.append((pred, i))
        # the steps after an element no later element extends, checked on the partial matches
        self._checks(body, processes=False)
        # utilities: each motive instance's best match
        self.bests: dict[int, list[tuple[str, str, list[str]]]] = {}
        for run in g.motives:
            for mi, mem in enumerate(run.members):
                inst = g.motive_inst[mem.rule.index]
                _same_numbers(run, mi, inst)
                per = self.motive_matches(inst, mem)
                self.bests[mem.rule.index] = [
                    self._best(inst, [(run, mi, j) for j in per.get(i, [])], body) for i in range(inst.n)
                ]
        results = self._skills(body)
        self._checks(body, processes=True)
        self._changes(body)
        return body, results

    def _best(
        self, inst: Any, cands: list[tuple[GroupRun, int, int]], body: Block
    ) -> tuple[str, str, list[str]]:
        """A motive instance's best match, as a concept's (:meth:`best`), in locals: (utility,
        exists, numeric head attributes); exists is "True" when it always does."""
        v, ex = self.fresh("u"), self.fresh("x")
        attrs = [self.fresh("z") for _ in inst.numeric]
        always = self.best(inst.numeric, cands, v, ex, attrs, body, ("True", "False"))
        return v, "True" if always else ex, attrs

    def _checks(self, body: Block, *, processes: bool) -> None:
        for rule_runs in self.g.checks.values():
            for run in rule_runs:
                if (run.rules[0].kind is ir.Kind.PROCESS) != processes:
                    continue
                for j in np.flatnonzero(run.members[0].static).tolist():
                    self.match(run, 0, j, body)

    def _skills(self, body: Block) -> list[str]:
        """Each intention's activation, applicability and controls; the control totals summed
        into their columns, kept within their limits."""
        g = self.g
        program = g.backend.program
        ns = self.ns
        lands: dict[tuple[int, int, int], int] = {}  # (skill group, value, match) -> its control column
        for s, landing in enumerate(g.skill_outs):
            for k, where, cols in landing:
                for j, col in zip(where.tolist(), cols.tolist(), strict=True):
                    lands[(s, k, j)] = int(col)
        sums = {int(c): self.fresh("c") for c in g.ctl_written.tolist()}
        for c in sums.values():
            body.add(f"{c} = 0.0")
        by_intention: dict[int, list[tuple[int, GroupRun, int]]] = {}
        for s, (run, which) in enumerate(g.skills):
            for j in np.flatnonzero(run.members[0].static).tolist():
                by_intention.setdefault(int(which[j]), []).append((s, run, j))
        results = []
        for n, it in enumerate(g.intentions):
            rule = program.skills[it.skill]
            act, ap, rc = self.fresh("a"), self.fresh("p"), self.fresh("r")
            body.add(f"{act} = {self._first_activation(rule, it)}")
            body.add(f"{ap} = False")
            body.add(f"{rc} = {{}}")
            for s, run, j in by_intention.get(n, []):
                assert run.mismatch is not None
                mem = run.members[0]
                mm = self.fresh("m")
                body.add(f"{mm} = 1.0 - {self.w(_col(run.mismatch, j))}")
                inner, outs, _ = self.match(run, 0, j, body, mm)
                first = Block()
                first.add(f"{act} = {mm}")
                inner.nest(f"if not {ap} or {mm} > {act}:", first)
                inner.add(f"{ap} = True")
                produced: dict[str, list[tuple[str, str]]] = {}  # entity key -> (attribute, value)
                k = 0
                for o in rule.outputs:
                    key = ns.const((o.type, self._one_id(o.id, mem, j)))
                    for name, _ in o.attrs:
                        col = lands.get((s, k, j))
                        if col is None:
                            raise Unsupported(f"a control of {o.type} for an entity not perceived")
                        produced.setdefault(key, []).append((ns.const(name), outs[k]))
                        inner.add(f"{sums[col]} += {outs[k]}")
                        k += 1
                once = len(by_intention[n]) == 1 and all(
                    len({a for a, _ in values}) == len(values) for values in produced.values()
                )
                if once:  # the intention's one match: its controls at once
                    items = (f"{key}: {{{', '.join(f'{a}: 0.0 + {x}' for a, x in values)}}}"
                             for key, values in produced.items())  # fmt: skip
                    inner.add(f"{rc} = {{{', '.join(items)}}}")
                    continue
                for key, values in produced.items():  # added to what other matches gave
                    d = self.fresh("d")
                    inner.add(f"{d} = {rc}.get({key})")
                    make = Block()
                    make.add(f"{d} = {rc}[{key}] = {{}}")
                    inner.nest(f"if {d} is None:", make)
                    for a, x in values:
                        inner.add(f"{d}[{a}] = {d}.get({a}, 0.0) + {x}")
            results.append(f"_IR({ns.const(it)}, {ap}, {act}, {rc})")
        limited = self.limits()
        for col, total in sums.items():
            if col in limited:  # as ref.limited: NaN stays NaN
                lo, hi = limited[col]
                body.add(f"{self.w(col)} = {hi} if {total} > {hi} else ({lo} if {total} < {lo} else {total})")
            else:
                body.add(f"{self.w(col)} = {total}")
        return results

    def _first_activation(self, rule: ir.Rule, it: Intention) -> str:
        """An intention's activation before any match: one minus its target's veracity when its
        arguments name the target (ref.target_activation), else 0.0."""
        target = rule.target
        assert target is not None
        known = set(rule.args)
        if not all(isinstance(t, ir.Const) or t.slot in known for t in target.id.terms):
            return "0.0"
        env: list[Any] = [None] * len(rule.slots)
        for slot, v in zip(rule.args, it.args, strict=True):
            env[slot] = v
        try:
            ident = ref.make_id(target.id, env, target.span)
        except ref.MatchError:
            return "1.0"
        inst = self.g.instances.get(target.type)
        at = _index(inst.ids).get(ident) if inst is not None else None
        if at is None:
            return "1.0"
        vcol = self.g.inst_blocks[target.type][0]
        return f"1.0 - {self.w(vcol + at)}"

    def _one_id(self, spec: ir.IdSpec, mem: Any, j: int) -> Any:
        for t in spec.terms:
            if not isinstance(t, ir.Const) and mem.kinds.get(t.slot) != STATIC:
                raise Unsupported("an output's id made of numbers")
        return decode(spec, mem, self.g.vocab, np.array([j], dtype=np.int64))[0]

    def _changes(self, body: Block) -> None:
        """The processes' changes, summed per entity and attribute in the order of their matches."""
        g = self.g
        self.deltas: dict[int, tuple[str, str | None]] = {}  # column -> (sum, flag or None: always)
        self.changed: dict[Any, dict[str, int]] = {}  # entity key -> attribute -> column
        for run, per_member in zip(g.processes, g.change_outs, strict=True):
            js = sorted({j for mem in run.members for j in np.flatnonzero(mem.static).tolist()})
            for j in js:  # match by match, each member's in turn (as the scalar loop nests add them)
                for mi, (mem, per_output) in enumerate(zip(run.members, per_member, strict=True)):
                    if not mem.static[j]:
                        continue
                    _, outs, ok = self.match(run, mi, j, body)
                    k = 0
                    for o in mem.rule.outputs:
                        key = (o.type, self._one_id(o.id, mem, j))
                        for name, _ in o.attrs:
                            where, cols = per_output[k]
                            at = np.flatnonzero(where == j)
                            if not len(at):
                                raise Unsupported(f"a change of {o.type} for an entity not perceived")
                            col = int(cols[at[0]])
                            self.changed.setdefault(key, {})[name] = col
                            self._add(col, ok, outs[k], body)
                            k += 1

    def _add(self, col: int, ok: str, v: str, body: Block) -> None:
        """Add ``v`` (where ``ok`` holds) into the change of column ``col``, from 0.0 in order, and
        note whether any did (a flag, unless one always does)."""
        got = self.deltas.get(col)
        if got is None:
            d = self.fresh("d")
            if not ok:
                body.add(f"{d} = 0.0 + {v}")
                self.deltas[col] = (d, None)
                return
            body.add(f"{d} = 0.0")
            flag = self.fresh("f")
            body.add(f"{flag} = False")
            self.deltas[col] = got = (d, flag)
        d, f = got
        held = Block()
        held.add(f"{d} += {v}")
        if f is not None:
            held.add(f"{f} = True")
        if not ok:
            body.lines.extend(held.lines)
        else:
            body.nest(f"if {ok}:", held)

    # ------------------------------------------------------------------ the function

    def source(self) -> str:
        g, ns = self.g, self.ns
        program = g.backend.program
        # what is made of numbers no rule of the cycle writes (percepts' that are not controls),
        # by builtins that cannot fail on finite numbers, is computed once, before the rules
        steady = self.code.steady = Steady(f"w{c}" for c in g.steady_columns())
        body, results = self.body()
        self.code.steady = None
        tail = Lines()
        # the next percepts: controls written on, changes added
        ctl_of: dict[int, dict[str, int]] = {}  # percept position -> control attribute -> column
        position = {key: n for n, key in enumerate(g.frame.order)}
        for t, a, cols in g.control_cols:
            for row, col in enumerate(cols.tolist()):
                ctl_of.setdefault(position[(t, row)], {})[a] = int(col)
        changed_cols = {}
        for d_col, (d, f) in self.deltas.items():
            w = self.w(d_col)
            nx = self.fresh("n")
            tail.add(f"{nx} = {w} + {d}" if f is None else f"{nx} = {w} + {d} if {f} else {w}")
            tail.add(f"if {nx} - {nx}: raise _E")  # an overflow: the general way reports it
            changed_cols[d_col] = nx
        nexts = []
        for n in range(len(self.percepts)):
            t, row = g.frame.order[n]
            src = g.sources[t]
            ctl = ctl_of.get(n, {})
            chg = [(a, int(start + row)) for a, (start, present) in src.numbers.items() if present[row]
                   and int(start + row) in changed_cols and a not in ctl]  # fmt: skip
            if not ctl and not chg:
                nexts.append(f"e{n}")
                continue
            parts = [f"**a{n}"] + [f"{ns.const(a)}: {changed_cols.get(c, self.w(c))}" for a, c in ctl.items()]
            parts += [f"{ns.const(a)}: {changed_cols[c]}" for a, c in chg]
            nexts.append(f"_Ent(e{n}.type, e{n}.id, {{{', '.join(parts)}}}, e{n}.veracity)")
        tail.add("N = _PL([" + ", ".join(nexts) + "])")
        # the stores, the utilities, the controls and the changes, as the scalar cycle returns them
        groups: dict[str, list[str]] = {}
        for n, e in enumerate(self.percepts):
            groups.setdefault(e.type, []).append(f"e{n}")
        tail.add(
            "W = _WMG({" + ", ".join(f"{ns.const(t)}: [{', '.join(es)}]" for t, es in groups.items()) + "})"
        )
        stores = []
        for n_pred, pred in enumerate(self.scalar.preds):
            s = f"S{n_pred}"
            stores.append(f"{ns.const(pred)}: {s}")
            inst = g.instances.get(pred)
            if inst is None:
                tail.add(f"{s} = {{}}")
                continue
            vcol, ecol, acols = g.inst_blocks[pred]
            items: list[tuple[str, str, str]] = []
            for i, ident in enumerate(inst.ids):
                numeric = [self.w(acols[a] + i) for a in inst.numeric]
                attrs = self._head_attrs(g.heads[pred], inst, i, numeric, motive=False)
                exists = "True" if (pred, i) in self.always else self.w(ecol + i)
                items.append((exists, ns.const(ident), f"({self.w(vcol + i)}, {attrs})"))
            _store(tail, s, items)
        from pug_agent.compiler.scalar import _levels

        for level in _levels(program):
            for st in level:
                for p in st.predicates:
                    if p in self.scalar.read_preds:
                        tail.add(f"_HELD(W, {ns.const(p)}, S{self.scalar.store_index[p]}, thr)")
        bests = []
        for r in program.motives:
            b = f"B{r.index}"
            bests.append(b)
            inst = g.motive_inst.get(r.index)
            assert r.head is not None
            items = []
            for i, (u, ex, zs) in enumerate(self.bests.get(r.index, [])):
                assert inst is not None
                attrs = self._head_attrs([a for a, _ in r.head.attrs], inst, i, zs, motive=True)
                items.append((ex, ns.const(inst.ids[i]), f"({u}, {attrs})"))
            _store(tail, b, items)
        self._totals(tail)
        by_entity: dict[Any, list[str]] = {}
        for t, a, cols in g.control_cols:
            src = g.sources[t]
            for row, col in enumerate(cols.tolist()):
                by_entity.setdefault((t, src.ids[row]), []).append(f"{ns.const(a)}: {self.w(col)}")
        controls = [f"{ns.const(k)}: {{{', '.join(v)}}}" for k, v in by_entity.items()]
        tail.add("C = {" + ", ".join(controls) + "}")
        changes: list[tuple[str, str, str]] = []
        later = Lines()
        for key, attrs_cols in self.changed.items():
            sums = [(ns.const(a), *self.deltas[c]) for a, c in attrs_cols.items()]
            if all(f is None for _, _, f in sums):
                changes.append(
                    ("True", ns.const(key), "{" + ", ".join(f"{a}: {d}" for a, d, _ in sums) + "}")
                )
                continue
            x = self.fresh("y")
            later.add(f"{x} = {{}}")
            for a, d, f in sums:
                later.add(f"{x}[{a}] = {d}" if f is None else f"if {f}: {x}[{a}] = {d}")
            later.add(f"if {x}: T[{ns.const(key)}] = {x}")
        _store(tail, "T", changes)
        tail.extend(later)
        tail.add("RS = [" + ", ".join(results) + "]")
        tail.add("ST = {" + ", ".join(stores) + "}")
        tail.add("return W, ST, [], [" + "".join(f"{b}, " for b in bests) + "], RS, C, None, T, N, (U, PE)")
        return self._function(body, tail, steady)

    def _totals(self, tail: Lines) -> None:
        """``U`` and ``PE``: :func:`reference.utility_totals` at a step of one cycle, given ``PD``
        (the achievements paid before): each instance's utility when not 0, summed over the
        motives in their order, and the instances an achievement motive has still to pay."""
        g, ns = self.g, self.ns
        contributions: dict[Any, int] = {}
        for r in g.backend.program.motives:
            inst = g.motive_inst.get(r.index)
            for ident in inst.ids if inst is not None else []:
                contributions[(r.name, ident)] = contributions.get((r.name, ident), 0) + 1
        tail.add("U = {}")
        tail.add("PE = []")
        for r in g.backend.program.motives:
            inst = g.motive_inst.get(r.index)
            for i, (u, ex, _) in enumerate(self.bests.get(r.index, [])):
                assert inst is not None
                key = (r.name, inst.ids[i])
                k = ns.const(key)
                add = f"U[{k}] = {u}" if contributions[key] == 1 else f"U[{k}] = U.get({k}, 0.0) + {u}"
                held = Block()
                if r.achievement:
                    held.add(f"if {u} == 0.0: PE.append({k})")
                    held.add(f"else: {add}")
                    cond = f"not PD or {ns.const((r.index, key))} not in PD"
                    tail.add(f"if {cond}:" if ex == "True" else f"if {ex} and ({cond}):")
                else:
                    held.add(f"if {u} != 0.0: {add}")
                    if ex != "True":
                        tail.add(f"if {ex}:")
                    else:
                        tail.extend(held.lines)
                        continue
                tail.extend(held.lines, 1)
        for key, n in contributions.items():  # a sum of several may be 0: then it is left out
            if n > 1:
                k = ns.const(key)
                tail.add(f"if U.get({k}) == 0.0: U.pop({k})")

    def _head_attrs(self, head: list[str], inst: Any, i: int, numeric: list[str], *, motive: bool) -> str:
        """An instance's head attributes as the scalar stores hold them: a dict in head order
        (a motive's with none: the shared empty one)."""
        if not head and motive:
            return "_NA"
        items = []
        for a in head:
            if a in inst.static:
                code = int(inst.static[a][i])
                if code < 0:
                    raise Unsupported(f"{inst.pred}: an instance without its name attribute ^{a}")
                items.append(f"{self.ns.const(a)}: {self.ns.const(self.values[code])}")
            else:
                items.append(f"{self.ns.const(a)}: {numeric[inst.numeric.index(a)]}")
        return "{" + ", ".join(items) + "}"

    def _function(self, body: Block, tail: Lines, steady: Steady) -> str:
        g, ns = self.g, self.ns
        b = Lines()
        n_p, n_i = len(self.percepts), len(g.intentions)
        b.add(f"if len(P) != {n_p} or len(I) != {n_i}:")
        b.add("return None", 1)
        if n_p:
            b.add(", ".join(f"e{n}" for n in range(n_p)) + ", = P")
        if n_i:
            b.add(", ".join(f"i{n}" for n in range(n_i)) + ", = I")
            known = (
                f"(i{n} is not {ns.const(it)} and i{n} != {ns.const(it)})"
                for n, it in enumerate(g.intentions)
            )
            b.add("if " + " or ".join(known) + ":")
            b.add("return None", 1)
        # which column each percept's number is in, and each percept's veracity
        where: dict[tuple[int, str], int] = {}
        vera: dict[int, int] = {}
        for n in range(n_p):
            t, row = g.frame.order[n]
            src = g.sources[t]
            vera[n] = src.veracity + row
            for a, (start, present) in src.numbers.items():
                if present[row]:
                    where[(n, a)] = int(start + row)
        reads: list[str] = []
        checks: list[str] = []  # per entity: its numbers finite floats, its names the scene's
        for n, e in enumerate(self.percepts):
            mine: list[str] = []
            names: list[str] = []
            b.add(f"if e{n}.type != {ns.const(e.type)} or e{n}.id != {ns.const(e.id)}:")
            b.add("return None", 1)
            b.add(f"a{n} = e{n}.attrs")
            b.add(f"if len(a{n}) != {len(e.attrs)}:")
            b.add("return None", 1)
            for a, v in e.attrs.items():
                col = where.get((n, a))
                if v.__class__ is str:
                    x = self.fresh("nm")
                    reads.append(f"{x} = a{n}[{ns.const(a)}]")
                    names.append(f"{x} != {ns.const(v)}")
                    continue
                x = f"w{col}" if col is not None and col in self.cols else self.fresh("v")
                reads.append(f"{x} = a{n}[{ns.const(a)}]")
                mine.append(f"{x}.__class__ is not float or {x} - {x}")
            if mine or names:
                checks.append(" or ".join(mine + names))
        if reads:
            b.add("try:")
            for r in reads:
                b.add(r, 1)
            b.add("except KeyError:")
            b.add("return None", 1)
        for c in checks:
            b.add(f"if {c}:")
            b.add("return None", 1)
        percept_cols = set(where.values())
        for pred, i in self.computed:  # written before they are read
            vcol, ecol, acols = g.inst_blocks[pred]
            percept_cols.update((vcol + i, ecol + i, *(c + i for c in acols.values())))
        for n, col in vera.items():
            if col in self.cols:
                b.add(f"w{col} = e{n}.veracity")
                percept_cols.add(col)
        for col in sorted(self.cols - percept_cols):
            b.add(f"w{col} = {literal(float(g.initial[col]))}")
        b.extend(steady.before.lines)
        b.extend(body.lines)
        b.extend(tail)
        text = b.text(1)
        used = set(re.findall(r"\b_[A-Za-z]+[0-9]*\b", text))  # the helpers it calls, as locals
        fast = "".join(f", {h}={h}" for h in sorted(n for n in ns.values if n.startswith("_") and n in used))
        return f"def scn(P, I, thr, PD{fast}):\n" + text


def _same_numbers(run: GroupRun, mi: int, inst: Any) -> None:
    """Unsupported unless member ``mi`` of ``run`` gives its instances' numeric head attributes,
    in order, after its value (a head attribute may hold a number from one rule and a name from
    another, when the attribute it is bound from holds a name in this scene)."""
    got = [what for what, _ in run.kmembers[mi].outputs]
    if got != ["value", *inst.numeric]:
        raise Unsupported(f"{inst.pred}: a head attribute a number from one rule, a name from another")


def _store(out: Lines, name: str, items: list[tuple[str, str, str]]) -> None:
    """A store ``name`` of items (exists, key, value), in order: one literal while they always
    exist, then one item at a time where it does."""
    n = 0
    while n < len(items) and items[n][0] == "True":
        n += 1
    out.add(f"{name} = {{" + ", ".join(f"{k}: {v}" for _, k, v in items[:n]) + "}")
    for exists, k, v in items[n:]:
        out.add(f"{name}[{k}] = {v}" if exists == "True" else f"if {exists}: {name}[{k}] = {v}")


def _index(ids: Sequence[Any]) -> dict[Any, int]:
    return {ident: i for i, ident in enumerate(ids)}


def scene_function(
    columnar: ColumnarBackend, scalar: ScalarBackend, percepts: list[Entity], intentions: Sequence[Intention]
) -> tuple[str, SceneFn]:
    """The source of a cycle on the scene of ``percepts`` (checked) and ``intentions``, and its
    function; :class:`Unsupported` when the scene is one it does not write."""
    program = columnar.program
    if program.stochastic:
        raise Unsupported("knowledge that draws")
    if columnar.unsupported:
        raise Unsupported(columnar.unsupported)
    g = Grounding(columnar, Frame.of(percepts), intentions, steps=False)
    if g.memory is not None:
        raise Unsupported("PID skills")
    if g.diagnostics:
        raise Unsupported("steps before any element that fail")
    if g.lacking:
        raise Unsupported("a change to an attribute an entity lacks or names")
    if not fits(g):
        raise Unsupported("too many matches")
    s = _Scene(g, scalar, percepts)
    text = s.source()
    scope = compile_source(text, s.ns.values, "<pug scene>")
    return text, scope["scn"]


class SceneCycles:
    """The scalar backend's fast path: each scene seen again written as one function
    (:func:`scene_function`), the last one that ran tried first.  A scene function is written by
    the cycle that has seen its scene ``after`` times before (:data:`WRITE_AFTER`)."""

    def __init__(self, scalar: ScalarBackend, columnar: ColumnarBackend) -> None:
        self.scalar = scalar
        self.columnar = columnar
        self.after = WRITE_AFTER  # times a scene is seen before it is written
        program = scalar.program
        self.enabled = not program.stochastic and not columnar.unsupported
        self.last: SceneFn | None = None
        self.made: dict[object, tuple[str, SceneFn]] = {}  # by shape, the oldest first
        self.seen: dict[object, int] = {}  # scenes not written yet: how many times seen (about)
        self.why: dict[object, str] = {}  # scenes not written (or being written), and why
        self.fast = 0  # cycles the scene functions ran
        self.fell_back = 0  # cycles a scene function left to the general way (it raised)
        self.written = 0  # scene functions written
        self.failed = 0  # scene functions that could not be written (a bug of pug: logged)
        self.idle = 0  # cycles left that go the general way unlooked (after a scene not written)
        self._lock = threading.Lock()
        self._remembering = {name for name, rule in program.skills.items() if rule.remembers}

    def run(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention],
        threshold: float,
        ledger: Ledger | None,
    ) -> CycleResult | None:
        """This cycle's result from a scene function (as the scalar backend's); None: the cycle
        goes the general way."""
        if percepts.__class__ is Frame:
            return None
        paid = ledger.paid if ledger is not None else None
        fn = self.last
        if fn is not None:
            try:
                out = fn(percepts, intentions, threshold, paid)
            except ERRORS:  # its scene, on which it could not go on: the general way
                self.fell_back += 1
                return None
            if out is not None:
                self.fast += 1
                p = percepts if percepts.__class__ is list else list(percepts)
                return self.scalar.result(p, threshold, ledger, out)
        if not self.enabled or len(percepts) > MAX_PERCEPTS:
            return None
        if self.idle:
            self.idle -= 1
            return None
        if has_composites(self.scalar.program, intentions):  # (their parts are what cycles run)
            return None
        if self._remembering and any(it.skill in self._remembering for it in intentions):
            return None  # PID skills' intentions: never written, so not worth a key each cycle
        p = check_percepts(percepts)
        key = shape(p, intentions)
        with self._lock:  # (levels on threads of their own may share an interpreter)
            made = self.made.get(key)
            if made is None:
                if key in self.why or not self._worth_writing():
                    self.idle = LOOK_EVERY - 1
                    return None  # a scene it does not write, or one being written
                n = self.seen.get(key, 0)
                if n < self.after:
                    if len(self.seen) >= 64:
                        self.seen.clear()
                    every = min(LOOK_EVERY, 1 + self.after // LOOK_EVERY)
                    self.seen[key] = n + every
                    self.idle = every - 1
                    return None
                self.seen.pop(key, None)
                ref.check_intentions(self.scalar.program, intentions)  # what the general way raises
                if len(self.why) >= 64:
                    self.why.clear()
                self.why[key] = "being written"
        if made is None:
            made = self._write(key, p, intentions)
            if made is None:
                return None
        try:
            out = made[1](p, intentions, threshold, paid)
        except ERRORS:
            self.fell_back += 1
            return None
        if out is None:  # (never so: the scene is the one it was written for)
            return None
        self.fast += 1
        self.last = made[1]
        return self.scalar.result(p, threshold, ledger, out)

    def _worth_writing(self) -> bool:
        """Whether to write another scene function: while the ones written have run, on average,
        the cycles that pay for writing one (scenes that change all the time are not written)."""
        return self.written < WRITTEN_FREELY or self.fast >= PAYS_AFTER * self.written

    def _write(
        self, key: object, percepts: list[Entity], intentions: Sequence[Intention]
    ) -> tuple[str, SceneFn] | None:
        """Write the scene function of ``key``, keep it, and return it (None: not written, and why
        kept instead)."""
        try:
            made = scene_function(self.columnar, self.scalar, percepts, intentions)
        except Unsupported as exc:
            with self._lock:
                self.why[key] = str(exc)
            return None
        except Exception:  # a bug of pug: its scene goes the general way, which gives the results
            log.exception("a scene function could not be written; its cycles go the general way")
            with self._lock:
                self.failed += 1
                self.why[key] = "could not be written"
            return None
        with self._lock:
            if len(self.made) >= _KEPT:
                self.made.pop(next(iter(self.made)))
            self.made[key] = made
            self.why.pop(key, None)
            self.written += 1
        return made


def shape(percepts: Sequence[Entity], intentions: Sequence[Intention]) -> object:
    """What a scene function depends on besides numbers: the entities (types, ids, order), their
    attributes and names, the intentions."""
    return (
        tuple(
            (e.type, e.id, tuple([(k, v if v.__class__ is str else None) for k, v in e.attrs.items()]))
            for e in percepts
        ),
        tuple(intentions),
    )
