"""The columnar backend's simulated step, generated once per grounding.

:meth:`Grounding.step` decides at every call what each rule group, instance block, skill and
process needs, and a rollout repeats those decisions at each of its steps.  :func:`step_function`
makes them once: one straight-line function per grounding that calls the kernels, writes the
instances' blocks, and sums the controls and changes.  The grounding's columns, masks and index
arrays are bound as constants, under the rules of :mod:`pug_agent.compiler.codegen` (no text of
any file in the source).  It computes what ``Grounding.step`` computes without a ``Detail``
(the motives' numeric attributes aside, which a rollout does not read), and is run with numpy's
floating-point errors raising, as that is.  Where anything raises (a value somewhere not finite),
it leaves the step to ``Grounding.step`` itself, which evaluates the failing rules carefully: it
writes only instance blocks into ``w`` (made again from the same entities) before it could raise,
and the controls into a copy.  tests/compiler/test_differential.py checks rollouts against
cycles one plan at a time; its generated cases reach the careful path too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from pug_agent.compiler.codegen import Lines, Namespace, compile_source
from pug_agent.compiler.colgroup import MEMORY, gather_spec

if TYPE_CHECKING:
    from pug_agent.compiler.colgrounding import Grounding
    from pug_agent.compiler.colgroup import GroupRun
    from pug_agent.compiler.colstep import Step

Arr = np.ndarray[Any, Any]
StepFn = Callable[[Arr, Arr, float, int, tuple[Any, ...]], "Step"]
PreFn = Callable[[Arr, Arr, int], tuple[Any, ...]]
_ERRORS = (FloatingPointError, ArithmeticError, ValueError)  # as in GroupRun.run


MAX_RUNS = 24  # past this many runs of values to add, sums are made by one scatter


def distinct_runs(cols: Arr) -> list[Arr]:
    """Positions 0..len(cols)-1 cut into consecutive runs in none of which a column repeats."""
    out: list[Arr] = []
    start, seen = 0, set[int]()
    for j, c in enumerate(cols.tolist()):
        if c in seen:
            out.append(np.arange(start, j))
            start, seen = j, set[int]()
        seen.add(c)
    if len(cols):
        out.append(np.arange(start, len(cols)))
    return out


def read_columns(g: Grounding) -> set[int]:
    """The columns of the working array some rule of a step reads (its inputs, conditions and
    mismatches, the PID skills' targets)."""
    cols: set[int] = set()

    def add(gather: tuple[str, Any] | None) -> None:
        if gather is None:
            return
        kind, x = gather
        if kind == "col":
            cols.add(int(x))
        elif kind == "slice":
            cols.update(range(x[0], x[1]))
        elif kind == "take":
            cols.update(np.asarray(x).tolist())

    runs = [*(r for level in g.concepts for r in level), *g.motives, *(r for r, _ in g.skills), *g.processes]
    for run in runs:
        for gather in (*run.gathers.values(), run.mismatch, run.integral, run.rate):
            add(gather)
        for m in run.members:
            for a, b in (*m.equal, *m.held):
                cols.update(np.asarray(a).tolist())
                cols.update(np.asarray(b).tolist())
    if g.memory is not None:
        cols.update(np.asarray(g.memory.target).tolist())
    return cols


def _hcat(parts: list[Arr]) -> Arr:
    return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)


class _Code:
    def __init__(self, g: Grounding) -> None:
        from pug_agent.compiler import colgroup, colinstances, colmemory, colstep

        self.g = g
        self.ns = ns = Namespace()
        self.body = Lines()
        self.pre = Lines()  # once per batch: what depends on the plans only
        self.given: list[str] = []  # the names pre makes for the step
        self.reads = read_columns(g)
        self.count = 0
        self.src = "w"  # the working array kernels read: w, then (for predictions) wc
        for name, obj in (
            ("_where", np.where), ("_and", np.logical_and), ("_zeros", np.zeros), ("_full", colgroup.full),
            ("_min", np.minimum), ("_max", np.maximum),
            ("_best", colinstances.best), ("_scatter", colgroup.scatter), ("_hcat", _hcat), ("_err", _ERRORS),
            ("_Step", colstep.Step), ("_flat", g.flat), ("_slow", g._step),
            ("_madv", colmemory.advance), ("_mcar", colmemory.carry),
            ("_orr", np.logical_or.reduce), ("_zl", np.zeros_like), ("_bin", _binary),
        ):  # fmt: skip
            ns.helper(name, obj)

    def temp(self, prefix: str = "t") -> str:
        self.count += 1
        return f"{prefix}{self.count}"

    def add(self, text: str) -> None:
        self.body.add(text)

    def const(self, value: object, prefix: str = "c") -> str:
        return self.ns.bind(prefix, value)

    def read(self, gather: tuple[str, Any], live: Arr | None = None) -> str:
        """Code reading ``gather`` from the working array (only the matches ``live``, if given)."""
        kind, x = gather
        if live is not None and kind in ("slice", "take"):
            cols = np.arange(x[0], x[1], dtype=np.int64) if kind == "slice" else x
            kind, x = gather_spec(cols[live])
        if kind == "col":
            return f"{self.src}[:, {self.const(slice(x, x + 1))}]"
        if kind == "slice":
            return f"{self.src}[:, {self.const(slice(x[0], x[1]))}]"
        if kind == "take":
            return f"{self.src}[:, {self.const(x)}]"
        return f"{self.src}[:, {self.const(slice(0, 0))}]"

    def sel(self, idx: Arr) -> str:
        """Columns ``idx`` of an array: a slice (a view) when they are a run, else the indices."""
        if len(idx) and bool((np.diff(idx) == 1).all()):
            return self.const(slice(int(idx[0]), int(idx[0]) + len(idx)))
        return self.const(idx)

    def sums(self, out: str, like: str, parts: list[tuple[str, Arr]]) -> None:
        """``out`` (b, width): the sums of ``parts`` (each (b, k), its values landing on columns of
        the working array) in the order given, as :func:`colgroup.scatter` of them sums them (so to
        the same bits): a run of a part's values landing on distinct columns is added at once; past
        :data:`MAX_RUNS` runs, the scatter itself."""
        width = self.g.width
        runs = [(part, r, c[r]) for part, c in parts for r in distinct_runs(c)]
        if not parts:
            self.add(f"{out} = _zeros((b, {width}))")
        elif len(runs) > MAX_RUNS:
            ca = self.const(np.concatenate([c for _, c in parts]))
            vals = f"_hcat([{', '.join(part for part, _ in parts)}])"
            self.add(f"{out} = _scatter(b, {width}, {ca}, {vals}, _flat(b, {ca}, {width}))")
        else:
            self.add(f"{out} = _zl({like})")
            for part, r, c in runs:
                self.add(f"{out}[:, {self.sel(c)}] += {part}[:, {self.sel(r)}]")

    def block(self, start: int, n: int) -> str:
        return self.const(slice(start, start + n))

    # ------------------------------------------------------------------ one group

    def run(self, run: GroupRun, live: Arr | None = None) -> list[tuple[list[str], str]]:
        """Code calling the group's kernel (on the matches ``live`` only, if given); per member,
        the names of its values and its mask."""
        masks: dict[int, str] = {}
        inputs = []
        for key in run.kernel.inputs:
            kind = key[0]
            if kind == "in":
                place: Any = key[1]
                if place == ("mismatch",):
                    assert run.mismatch is not None
                    inputs.append(f"1.0 - {self.read(run.mismatch, live)}")
                elif place in MEMORY:
                    inputs.append(self.read(run.memory(place), live))
                elif place in run.gathers:
                    inputs.append(self.read(run.gathers[place], live))
                else:
                    static = run.statics[place]
                    inputs.append(self.const(static if live is None else static[live]))
            elif kind == "mask":
                i: int = key[1]  # type: ignore[assignment]  # a member's place
                if i not in masks:
                    masks[i] = self.mask(run, i, live)
                inputs.append(masks[i])
            else:
                inputs.append(self.const(self.g.code(key[1])))  # type: ignore[arg-type]  # a name
        out = self.temp("o")
        self.add(f"{out} = {self.const(run.kernel.fn, 'k')}({', '.join(inputs)})")
        result = []
        for j, km in enumerate(run.kmembers):
            values = []
            for k in range(len(km.outputs)):
                v = self.temp("v")
                self.add(f"{v} = {out}[{j}][0][{k}]")
                values.append(v)
            if run.kernel.unmasked[j]:
                ok = "True"
            else:
                ok = self.temp("m")
                self.add(f"{ok} = {out}[{j}][1]")
            result.append((values, ok))
        return result

    def mask(self, run: GroupRun, i: int, live: Arr | None = None) -> str:
        m = run.members[i]
        static = m.static if live is None else m.static[live]
        tests = [] if static.all() else [self.const(static)]
        if not m.equal and not m.held:
            return tests[0] if tests else "True"
        pick = (lambda x: x) if live is None else (lambda x: x[live])
        for a, b in m.equal:
            tests.append(f"{self.src}[:, {self.const(pick(a))}] == {self.src}[:, {self.const(pick(b))}]")
        for e, v in m.held:
            e_, v_ = self.const(pick(e)), self.const(pick(v))
            tests.append(f"_and({self.src}[:, {e_}] > 0.5, {self.src}[:, {v_}] >= thr)")
        expr = tests[0]
        for more in tests[1:]:
            expr = f"_and({expr}, {more})"
        t = self.temp("q")
        self.add(f"{t} = {expr}")
        return t

    def full(self, x: str, n: int) -> str:
        return f"_full({x}, b, {n})"

    @staticmethod
    def where(ok: str, v: str) -> str:
        """``v`` where ``ok``, else 0.0 (``v`` itself where ``ok`` always holds)."""
        return v if ok == "True" else f"_where({ok}, {v}, 0.0)"

    # ------------------------------------------------------------------ instances

    def best(
        self, inst: Any, got: list[tuple[str, str, list[str]]], width: int
    ) -> tuple[str, str, list[str]]:
        """Code choosing each instance's best match: names of (value, exists, attributes), each
        of shape (b, instances) or one broadcast to it."""
        if inst.identity and len(got) == 1:
            ((v, ok, attrs),) = got
            return self.where(ok, v), ok, [self.where(ok, a) for a in attrs]
        if inst.ordered is not None and len(got) == 1:
            ((v, ok, attrs),) = got
            sel = self.sel(inst.ordered)
            oks = "True"
            if ok != "True":
                oks = self.temp("m")
                self.add(f"{oks} = {self.full(ok, width)}[:, {sel}]")
            return (
                self.where(oks, f"{self.full(v, width)}[:, {sel}]"),
                oks,
                [self.where(oks, f"{self.full(a, width)}[:, {sel}]") for a in attrs],
            )
        t = self.temp("x")
        ns = [len(m) for m in inst.of_match]
        vs = ", ".join(self.full(v, n) for (v, _, _), n in zip(got, ns, strict=True))
        okays = ", ".join(self.full(ok, n) for (_, ok, _), n in zip(got, ns, strict=True))
        lists = ", ".join(
            "[" + "".join(f"{self.full(a, n)}, " for a in a_) + "]"
            for (_, _, a_), n in zip(got, ns, strict=True)
        )
        self.add(f"{t} = _best({self.const(inst, 'i')}, [{vs}], [{okays}], [{lists}], {self.const({})}, b)")
        return f"{t}[0]", f"{t}[1]", [f"{t}[2][{k}]" for k in range(len(inst.numeric))]

    # ------------------------------------------------------------------ the step

    def step(self) -> str:
        g = self.g
        for runs in g.concepts:
            per_pred: dict[str, list[tuple[str, str, list[str]]]] = {}
            for run in runs:
                for mem, (values, ok) in zip(run.members, self.run(run), strict=True):
                    per_pred.setdefault(mem.rule.name, []).append((values[0], ok, values[1:]))
            for pred, got in per_pred.items():
                if pred not in g.read:
                    continue  # nothing reads its instances during a simulation
                inst = g.instances[pred]
                width = len(inst.of_match[0]) if inst.of_match else 0
                v, ok, attrs = self.best(inst, got, width)
                vcol, ecol, acols = g.inst_blocks[pred]
                blocks = [(vcol, v), (ecol, ok)]
                blocks += [(acols[a], x) for a, x in zip(inst.numeric, attrs, strict=True)]
                for start, value in blocks:
                    if not self.reads.intersection(range(start, start + inst.n)):
                        continue  # no rule reads these columns during a simulation
                    # the same at every step: written once, before the first (pre)
                    out = self.pre if value == "True" else self.body
                    out.add(f"w[:, {self.block(start, inst.n)}] = {value}")
        motives: list[tuple[int, str]] = []
        mnames: dict[int, tuple[str, str]] = {}
        for run in g.motives:
            for mem, (values, ok) in zip(run.members, self.run(run), strict=True):
                inst = g.motive_inst[mem.rule.index]
                n = len(inst.of_match[0])
                u, ok2, _ = self.best(inst, [(values[0], ok, values[1:])], n)
                okn, un = self.temp("e"), self.temp("u")
                self.add(f"{okn} = {self.full(ok2, inst.n)}")
                self.add(f"{un} = {self.full(u, inst.n)}")
                motives.append((mem.rule.index, f"({un}, {okn}, (), None)"))
                mnames[mem.rule.index] = (un, okn)
        if mnames:  # every motive's utilities and existence, in motive order, for a rollout
            self.add(f"U = _hcat([{', '.join(mnames[mi][0] for mi in g.motive_order)}])")
            self.add(f"E = _hcat([{', '.join(mnames[mi][1] for mi in g.motive_order)}])")
        else:
            self.add("U = _zeros((b, 0))")
            self.add(f"E = _zeros((b, 0), {self.const(bool)})")
        # the included intentions' controls, written onto their entities; what depends on the
        # plans alone (each match's weight, whether it is included) is made once per batch (pre)
        n_int = len(g.intentions)
        if g.memory is not None:  # the PID skills' integrals and rates first (colmemory)
            self.add(f"mI, mE = _madv({self.const(g.memory, 'i')}, w, inc)")
        self.add(f"app = _zeros((b, {n_int}), {self.const(bool)})")
        written: set[int] = set()
        parts: list[tuple[str, Arr]] = []  # (a name of (b, k) values, the column each lands on)
        for (run, which), lands in zip(g.skills, g.skill_outs, strict=True):
            (mem,) = run.members
            live = np.flatnonzero(mem.static)  # a match whose ids and names fail never holds
            if not len(live):
                continue
            at = np.full(run.n, -1, dtype=np.int64)
            at[live] = np.arange(len(live))
            n = len(live)
            ((values, ok),) = self.run(run, None if n == run.n else live)
            which = which[live]
            wt, inc_ = self.temp("h"), self.temp("q")
            one = bool((which == which[0]).all())  # one intention: its weight (b, 1) for every match
            self.pre.add(f"{wt} = inc[:, {self.sel(which[:1] if one else which)}]")
            self.pre.add(f"{inc_} = _full({wt} > 0, b, {n})")
            self.given.extend((wt, inc_))
            okw = inc_
            if ok != "True":
                okw = self.temp("m")
                self.add(f"{okw} = _and({ok}, {inc_})")
            for i in dict.fromkeys(which.tolist()):  # applicable: any match of the intention holds
                pos = np.flatnonzero(which == i)
                got_ = f"{okw}[:, {int(pos[0])}]" if len(pos) == 1 else f"_orr({okw}[:, {self.sel(pos)}], 1)"
                op = "|=" if i in written else "="
                written.add(i)
                self.add(f"app[:, {int(i)}] {op} {got_}")
            for k, keep, cols in lands:
                mine = at[keep] >= 0
                keep, cols = at[keep][mine], cols[mine]
                if not len(keep):
                    continue
                part = self.temp("p")
                if len(keep) == n:  # a weight of 1 multiplies exactly: left out when all are 0 or 1
                    v = values[k]
                    self.add(f"{part} = _where({okw}, {v}, 0.0) if bw else _where({okw}, {v} * {wt}, 0.0)")
                else:
                    kp = self.sel(keep)
                    wk = wt if one else f"{wt}[:, {kp}]"
                    v = f"{self.full(values[k], n)}[:, {kp}]"
                    ok_ = f"{okw}[:, {kp}]"
                    self.add(f"{part} = _where({ok_}, {v}, 0.0) if bw else _where({ok_}, {v} * {wk}, 0.0)")
                parts.append((part, cols))
        self.sums("tot", "w", parts)
        if g.ctl_limited is not None:  # the declared limits of the summed controls
            cols, lo, hi = g.ctl_limited
            c, lo_, hi_ = self.sel(cols), self.const(lo), self.const(hi)
            self.add(f"tot[:, {c}] = _min(_max(tot[:, {c}], {lo_}), {hi_})")
        self.add("wc = w + 0.0")  # the entities as they were stay in w, for the slow path
        if g.memory is not None:
            self.add(f"_mcar({self.const(g.memory, 'i')}, wc, inc, mI, mE)")
        if len(g.ctl_written):
            cw = self.sel(g.ctl_written)
            self.add(f"wc[:, {cw}] = tot[:, {cw}]")
        # predictions
        self.src = "wc"
        parts = []
        for run, per_member in zip(g.processes, g.change_outs, strict=True):
            live = np.flatnonzero(np.logical_or.reduce([m.static for m in run.members]))
            if not len(live):
                continue
            n = len(live)
            at = np.full(run.n, -1, dtype=np.int64)
            at[live] = np.arange(n)
            outs = self.run(run, None if n == run.n else live)
            for (values, ok), per_output in zip(outs, per_member, strict=True):
                for v, (keep, cols) in zip(values, per_output, strict=True):
                    mine = at[keep] >= 0
                    keep, cols = at[keep][mine], cols[mine]
                    if not len(keep):
                        continue
                    part = self.temp("p")
                    if len(keep) == n:
                        self.add(f"{part} = {self.full(self.where(ok, v), n)}")
                    else:
                        kp = self.sel(keep)
                        okk, vk = f"{self.full(ok, n)}[:, {kp}]", f"{self.full(v, n)}[:, {kp}]"
                        self.add(f"{part} = _where({okk}, {vk}, 0.0)")
                    parts.append((part, cols))
        if parts:
            self.sums("dl", "wc", parts)
            self.add("nx = wc + dl")
        else:
            self.add("nx = wc + 0.0")
        by_motive = ", ".join(f"{mi}: {v}" for mi, v in motives)
        self.add(f"return _Step(w, wc, nx, {{{by_motive}}}, app, tot, None, U, E)")
        head = Lines()
        head.add("def pre(w, inc, b):")
        head.extend(self.pre, 1)
        head.add(f"return ({''.join(f'{x}, ' for x in self.given)}_bin(inc), )", 1)
        head.add("def stp(w, inc, thr, b, P):")
        head.add("try:", 1)
        head.add(f"{''.join(f'{x}, ' for x in self.given)}bw, = P", 2)
        head.extend(self.body, 2)
        head.add("except _err:", 1)
        head.add("return _slow(w, inc, thr, None)", 2)
        return head.text()


def step_function(g: Grounding) -> tuple[str, StepFn, PreFn]:
    """The generated source of one simulated step on ``g`` and the functions compiled from it:
    ``pre(w, include, b)``, once per batch, what the step needs of the plans (and the blocks of
    ``w`` that hold the same at every step, written); ``step(w, include, threshold, b, pre)`` for
    ``w`` of ``b`` rows, numpy's errors raising."""
    code = _Code(g)
    text = code.step()
    scope = compile_source(text, code.ns.values, "<pug columnar step>")
    return text, scope["stp"], scope["pre"]


def _binary(include: Arr) -> bool:
    """Is every weight of the plans 0 or 1 (so that multiplying by it changes nothing)?"""
    return bool(np.logical_or(include == 0.0, include == 1.0).all())
