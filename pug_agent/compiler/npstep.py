"""The columnar backend's simulated step, generated once per grounding.

:meth:`Grounding.step` decides at every call what each rule group, instance block, skill and
process needs, and a rollout repeats those decisions at each of its steps.  :func:`step_function`
makes them once: one straight-line function per grounding with every group's kernel code written
in (no calls), which writes the instances' blocks some rule reads and sums the controls and
changes; and one run once per batch with what depends only on the plans or is the same at every
step.  The rules nothing reads in a simulation are left out, whole (docs/architecture.md, "The
generated step of a simulation").  The grounding's columns, masks and index arrays are bound as
constants, under the rules of :mod:`pug_agent.compiler.codegen` (no text of any file in the
source).  It computes what ``Grounding.step`` computes without a ``Detail`` (the motives'
numeric attributes aside, which a rollout does not read; their utilities side by side), and is
run with numpy's floating-point errors raising, as that is.  Where anything raises (a value
somewhere not finite), it leaves the step to ``Grounding.step`` itself, which evaluates the
failing rules carefully: it writes only instance blocks into ``w`` (made again from the same
entities) before it could raise, and the controls into a copy.
tests/compiler/test_differential.py checks rollouts against cycles one plan at a time; its
generated cases reach the careful path too.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from pug_agent.compiler.builtins import BUILTINS, vmoved, vwrap180
from pug_agent.compiler.codegen import ATTRIBUTES, GENERATED, Lines, Namespace, compile_source
from pug_agent.compiler.colgroup import MEMORY, WHERE, gather_spec, run_of
from pug_agent.compiler.npcode import KernelCode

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


_ASSIGN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*) = (.*)")
_INTO = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)\[")  # a statement writing into an array
_READ = re.compile(r"w\[:, (c[0-9]+)\]")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
# random draws differ from step to step (pug_agent.draws): never computed once for all
_DRAWS = frozenset(h for b in BUILTINS.values() if b.draw for h in b.helpers)
_STEADY = frozenset({"b", "True", "False", "None", "if", "else", "and", "or", "not"})
# a number written as source (codegen.literal: a float's repr, in parentheses when negative); those
# with a point, whose digits are no names
_POINTED = r"[0-9]+\.[0-9]*(?:e[-+]?[0-9]+)?"
_NUMBERS = re.compile(_POINTED)
_FLOAT = rf"{_POINTED}|[0-9]+e[-+]?[0-9]+"
_LITERAL = re.compile(rf"\(-(?:{_FLOAT})\)|(?<![A-Za-z0-9_.])(?:{_FLOAT})")


def _columns(x: object) -> set[int] | None:
    """The columns a constant index (a slice or an index array) picks."""
    if isinstance(x, slice):
        return set(range(x.start, x.stop))
    if isinstance(x, np.ndarray) and x.dtype.kind == "i":
        return set(x.tolist())
    return None


def live_only(stmts: list[str], forced: set[str]) -> list[str]:
    """``stmts`` without the assignments to a local neither ``forced`` (every value and mask of
    a rule the step reads: a match fails where any of its values would) nor read by a later
    statement (what is left out is of rules nothing reads, which change nothing in a
    simulation: a rollout reports no diagnostics).  Every other statement (writes into arrays,
    the return) stays."""
    live = set(forced)
    out = []
    for line in reversed(stmts):
        got = _ASSIGN.fullmatch(line)
        if got is not None and got.group(1) not in live:
            continue
        out.append(line)
        live.update(_NAME.findall(line if got is None else got.group(2)))
    out.reverse()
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


# np.concatenate itself, as colgroup.WHERE is np.where: without the dispatch of __array_function__
_CONCATENATE = getattr(np.concatenate, "_implementation", np.concatenate)
# what the kernels' code reads of numpy (``_np.where`` ...: codegen.ATTRIBUTES), the same way
NUMPY = SimpleNamespace(**{a: getattr(np, a) for a in sorted(ATTRIBUTES) if a[0] != "_" and hasattr(np, a)})
NUMPY.where = WHERE


def _hcat(parts: list[Arr]) -> Arr:
    return parts[0] if len(parts) == 1 else _CONCATENATE(parts, 1)


class _Inline(KernelCode):
    """A group's kernel (:class:`~pug_agent.compiler.npcode.KernelCode`) written into the step
    itself: its inputs read where the step is, its temporaries the step's."""

    def __init__(self, code: _Code, run: GroupRun, live: Arr | None) -> None:
        super().__init__(code.ns, run.kmembers)
        self.code, self.run, self.live = code, run, live
        self.bound: dict[tuple[object, ...], str] = {}

    def temp(self) -> str:
        return self.code.temp("t")

    def input(self, key: tuple[object, ...]) -> str:
        got = self.bound.get(key)
        if got is None:
            expr = self.code.input(self.run, key, self.live)
            if expr == "True" or GENERATED.fullmatch(expr):
                got = expr
            else:
                got = self.code.temp("p")
                self.code.add(f"{got} = {expr}")
            self.bound[key] = got
        return got


class _Code:
    def __init__(self, g: Grounding) -> None:
        from pug_agent.compiler import colgroup, colinstances, colmemory, colstep

        self.g = g
        self.ns = ns = Namespace()
        self.stmts: list[str] = []  # the step's statements, in order
        self.pre: list[str] = []  # once per batch: what depends on the plans only
        self.given: list[str] = []  # the names pre makes for the step
        self.forced: set[str] = set()  # the values and masks of the rules the step reads
        self.binds: dict[int, tuple[list[str], list[str]]] = {}  # by (the id of) a rule's values: its binds
        self.numbered: dict[str, str] = {}  # a number as written: the constant it is read from
        self.reads = read_columns(g)
        self.count = 0
        self.src = "w"  # the working array kernels read: w, then (for predictions) wc
        for name, obj in (
            ("_where", WHERE), ("_and", np.logical_and), ("_zeros", np.zeros), ("_full", colgroup.full),
            ("_vmin", np.minimum), ("_vmax", np.maximum), ("_add", np.add),
            ("_best", colinstances.best), ("_scatter", colgroup.scatter), ("_hcat", _hcat), ("_err", _ERRORS),
            ("_Step", colstep.Step), ("_flat", g.flat), ("_slow", g._step),
            ("_madv", colmemory.advance), ("_mcar", colmemory.carry),
            ("_orr", np.logical_or.reduce), ("_zl", np.zeros_like), ("_bin", _binary),
            ("_anyc", _any_column), ("_or", np.logical_or), ("_copy", _copy),
        ):  # fmt: skip
            ns.helper(name, obj)
        ns.helper("_np", NUMPY)  # what the kernels' code calls
        ns.helper("_vmoved", vmoved)
        ns.helper("_vwrap180", vwrap180)
        for bi in BUILTINS.values():
            for hname, fn in bi.helpers.items():
                ns.helper(hname, fn)

    def temp(self, prefix: str = "t") -> str:
        self.count += 1
        return f"{prefix}{self.count}"

    def add(self, text: str) -> None:
        self.stmts.append(text)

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

    def hoist(self) -> None:
        """Move to ``pre`` the statements whose values are the same at every step: made of
        constants and of columns no step writes (percepts' attributes that are neither controls
        nor changed), so computed once per batch."""
        fixed = self.g.steady_columns()
        values = self.ns.values
        # a local some statement writes into is made afresh at every step
        mutated = {m.group(1) for line in self.stmts if (m := _INTO.match(line)) is not None}
        known: set[str] = set()  # locals the same at every step
        kept = []
        for line in self.stmts:
            got = _ASSIGN.fullmatch(line)
            if got is not None:
                name, expr = got.groups()
                read = _READ.fullmatch(expr)
                if read is not None:
                    cols = _columns(values[read.group(1)])
                    ok = cols is not None and cols <= fixed
                else:
                    names = _NAME.findall(_NUMBERS.sub("", expr))
                    ok = all(x in known or (x in values and x not in _DRAWS) or x in _STEADY for x in names)
                if ok and name not in mutated:
                    known.add(name)
                    self.pre.append(line)
                    continue
            kept.append(line)
        used = {x for line in kept for x in _NAME.findall(line)}
        self.given.extend(x for x in sorted(known, key=self.pre_order) if x in used)
        self.stmts = kept

    def numbers(self, line: str) -> str:
        """``line`` with each number written in it read from a constant, a 0-d array of it: numpy
        takes a Python float in an operation as a weak scalar, which costs a conversion each
        time (the same number, so the same bits)."""

        def bound(m: re.Match[str]) -> str:
            text = m.group(0)
            x = -float(text[2:-1]) if text.startswith("(-") else float(text)
            got = self.numbered.get(text)
            if got is None:
                got = self.numbered[text] = self.const(np.array(x), "n")
            return got

        return _LITERAL.sub(bound, line)

    def pre_order(self, name: str) -> int:
        for i, line in enumerate(self.pre):
            if line.startswith(f"{name} = "):
                return i
        return len(self.pre)

    def sel(self, idx: Arr) -> str:
        """Columns ``idx`` of an array: a slice (a view) when they are a run, else the indices."""
        run = run_of(idx)
        return self.const(idx if run is None else run)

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

    def grouped(self, parts: list[tuple[str, Arr, int]]) -> list[tuple[Arr, str]] | None:
        """The sums of ``parts`` (each the code of values of n matches, (b, n) or broadcasting to
        it, the column each lands on, and n) as one expression per set of columns some runs of
        them land on, sorted, each term in ``parts``' order and the sum plus ``+0.0``: so to the
        bits of ``colgroup.scatter``'s, which start every sum from ``+0.0`` (a sum of the same
        terms in the same order differs from that at most in the sign of a zero, which adding
        ``+0.0`` makes the same).  None when two sets overlap without being the same, or past
        :data:`MAX_RUNS` runs."""
        terms: dict[tuple[int, ...], list[str]] = {}
        count = 0
        for part, c, n in parts:
            for r in distinct_runs(c):
                count += 1
                whole = len(r) == n and int(r[0]) == 0  # the part itself, broadcast if narrower
                term = part if whole else f"{self.full(part, n)}[:, {self.sel(r)}]"
                terms.setdefault(tuple(c[r].tolist()), []).append(term)
        if count > MAX_RUNS:
            return None
        seen: set[int] = set()
        for cols in terms:
            if seen.intersection(cols):
                return None
            seen.update(cols)
        out = []
        for cols, ts in sorted(terms.items()):
            expr = ts[0]
            for t in ts[1:]:
                expr = f"({expr} + {t})"
            out.append((np.array(cols, dtype=np.int64), f"({expr} + 0.0)"))
        return out

    def block(self, start: int, n: int) -> str:
        return self.const(slice(start, start + n))

    # ------------------------------------------------------------------ one group

    def run(self, run: GroupRun, live: Arr | None = None) -> list[tuple[list[str], str]]:
        """The group's kernel written into the step (on the matches ``live`` only, if given); per
        member, the code of its values and of its mask."""
        kc = _Inline(self, run, live)
        out = kc.emit()
        self.stmts.extend(item for _, item in kc.lines.items)  # type: ignore[misc]  # flat: str only
        for values, _, binds in out:
            self.binds[id(values)] = (values, binds)  # the list kept, so its id stays its own
        return [(values, mask) for values, mask, _ in out]

    def use(self, values: list[str], mask: str) -> None:
        """A rule's values and mask, which the step reads: all of them are made, and its binds,
        even those nothing reads (a match fails where any of them does)."""
        binds = self.binds[id(values)][1]
        self.forced.update(x for x in (*values, mask, *binds) if GENERATED.fullmatch(x) and x != "True")

    def input(self, run: GroupRun, key: tuple[object, ...], live: Arr | None) -> str:
        """Code of one input of a group's kernel."""
        kind = key[0]
        if kind == "in":
            place: Any = key[1]
            if place == ("mismatch",):
                assert run.mismatch is not None
                return f"1.0 - {self.read(run.mismatch, live)}"
            if place in MEMORY:
                return self.read(run.memory(place), live)
            if place in run.gathers:
                return self.read(run.gathers[place], live)
            static = run.statics[place]
            return self.const(static if live is None else static[live])
        if kind == "mask":
            return self.mask(run, key[1], live)  # type: ignore[arg-type]  # a member's place
        return self.const(self.g.code(key[1]))  # type: ignore[arg-type]  # a name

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

    def picked(self, ok: str, sel: Arr) -> str | None:
        """Mask ``ok`` at the matches ``sel`` when it is the same in every row: "True" where it
        holds at all of them, else a constant; None when it is made at every step."""
        if ok == "True":
            return "True"
        got = self.ns.values.get(ok)
        if not isinstance(got, np.ndarray) or got.dtype != bool or got.ndim != 1:
            return None
        mine = got[sel]
        return "True" if bool(mine.all()) else self.const(mine)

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
            oks = self.picked(ok, inst.ordered)
            if oks is None:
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

    # ------------------------------------------------------------------ the step's sums

    def applicable(self, applies: dict[int, list[str]], n_int: int) -> None:
        """``app`` (b, intentions): whether any match of each intention holds, one array made of
        the (b, 1) masks ``applies`` gives per intention (a column of False for one without)."""
        cols = []
        for i in range(n_int):
            got = applies.get(i)
            if not got:
                no = self.temp("z")
                self.pre.append(f"{no} = _zeros((b, 1), {self.const(bool)})")
                self.given.append(no)
                cols.append(no)
                continue
            expr = got[0]
            for more in got[1:]:
                expr = f"_or({expr}, {more})"
            cols.append(expr)
        if not cols:
            self.add(f"app = _zeros((b, 0), {self.const(bool)})")
        elif len(cols) == 1:
            self.add(f"app = {cols[0]}")
        else:
            self.add(f"app = _hcat([{', '.join(cols)}])")

    def controls(self, parts: list[tuple[str, Arr, int]]) -> None:
        """``wc``: ``w`` with the sums of the controls ``parts`` written onto their entities,
        within their declared limits.  Only the written columns are summed, each set of columns
        some runs land on at once (:meth:`grouped`); where those overlap, or past
        :data:`MAX_RUNS` runs, into a whole array first (:meth:`sums`)."""
        g = self.g
        written = g.ctl_written
        limits: dict[int, tuple[float, float]] = {}
        if g.ctl_limited is not None:
            cols_, lo, hi = g.ctl_limited
            limits = {int(c): (float(a), float(z)) for c, a, z in zip(cols_, lo, hi, strict=True)}
        mine = set(written.tolist())
        groups = self.grouped(parts)
        if groups is not None:
            groups = [(c, e) for c, e in groups if mine.intersection(c.tolist())]
            if any(not mine.issuperset(c.tolist()) for c, _ in groups):
                groups = None  # some columns written, some not: the general way
        self.add("wc = _copy(w)")  # the entities as they were stay in w, for the slow path
        if g.memory is not None:
            self.add(f"_mcar({self.const(g.memory, 'i')}, wc, inc, mI, mE)")
        if groups is None:
            self.sums("tot", "w", [(p, c) for p, c, _ in parts])
            if g.ctl_limited is not None:  # the declared limits of the summed controls
                cols, lo, hi = g.ctl_limited
                c, lo_, hi_ = self.sel(cols), self.const(lo), self.const(hi)
                self.add(f"tot[:, {c}] = _vmin(_vmax(tot[:, {c}], {lo_}), {hi_})")
            if len(written):
                cw = self.sel(written)
                self.add(f"wc[:, {cw}] = tot[:, {cw}]")
            return
        covered = {int(c) for cols, _ in groups for c in cols}
        rest = np.array([c for c in written.tolist() if c not in covered], dtype=np.int64)
        if len(rest):  # written, but no control lands there: 0.0
            z = self.temp("z")
            self.pre.append(f"{z} = _zeros((b, {len(rest)}))")
            self.given.append(z)
            groups.append((rest, z))
        groups.sort(key=lambda x: int(x[0][0]))
        for cols, vals in groups:  # each set of columns written on its own, into wc where a view
            self.limited(cols, vals, limits)

    def limited(self, cols: Arr, vals: str, limits: dict[int, tuple[float, float]]) -> None:
        """``wc``'s columns ``cols`` := ``vals`` within the limits of those columns (an unlimited
        column, within +-inf, as it is): written by the clamp itself where the columns are a run,
        so a view of ``wc``."""
        where = self.sel(cols)
        if not limits.keys() & set(cols.tolist()):
            self.add(f"wc[:, {where}] = {vals}")
            return
        lo = np.array([limits.get(int(c), (-np.inf, np.inf))[0] for c in cols])
        hi = np.array([limits.get(int(c), (-np.inf, np.inf))[1] for c in cols])
        low, high = (self.const(np.array(x[0]) if len(set(x.tolist())) == 1 else x) for x in (lo, hi))
        if run_of(cols) is not None:
            self.add(f"_vmin(_vmax({vals}, {low}), {high}, out=wc[:, {where}])")
        else:
            self.add(f"wc[:, {where}] = _vmin(_vmax({vals}, {low}), {high})")

    def changes(self, parts: list[tuple[str, Arr, int]]) -> None:
        """``nx``: ``wc`` plus the sums of the changes ``parts``, each set of columns some runs
        land on at once (:meth:`grouped`); where those overlap, or past :data:`MAX_RUNS` runs,
        into a whole array first (:meth:`sums`)."""
        groups = self.grouped(parts) if parts else []
        if groups is None:
            self.sums("dl", "wc", [(self.full(p, n), c) for p, c, n in parts])
            self.add("nx = wc + dl")
            return
        self.add("nx = wc + 0.0")  # as wc + 0.0 where nothing lands, a -0.0 made +0.0
        for cols, expr in groups:
            c = self.sel(cols)
            if run_of(cols) is not None:  # a view of nx: the sum written there
                self.add(f"_add(wc[:, {c}], {expr}, out=nx[:, {c}])")
            else:
                self.add(f"nx[:, {c}] = wc[:, {c}] + {expr}")

    # ------------------------------------------------------------------ the step

    def step(self) -> str:
        g = self.g
        for runs in g.concepts:
            per_pred: dict[str, list[tuple[str, str, list[str]]]] = {}
            made: dict[str, list[tuple[list[str], str]]] = {}
            for run in runs:
                for mem, (values, ok) in zip(run.members, self.run(run), strict=True):
                    per_pred.setdefault(mem.rule.name, []).append((values[0], ok, values[1:]))
                    made.setdefault(mem.rule.name, []).append((values, ok))
            for pred, got in per_pred.items():
                if pred not in g.read:
                    continue  # nothing reads its instances during a simulation
                for values, ok in made[pred]:
                    self.use(values, ok)
                inst = g.instances[pred]
                width = len(inst.of_match[0]) if inst.of_match else 0
                v, ok, attrs = self.best(inst, got, width)
                vcol, ecol, acols = g.inst_blocks[pred]
                blocks = [(vcol, v), (ecol, ok)]
                blocks += [(acols[a], x) for a, x in zip(inst.numeric, attrs, strict=True)]
                for start, value in blocks:
                    if not self.reads.intersection(range(start, start + inst.n)):
                        continue  # no rule reads these columns during a simulation
                    # written at every step, even when always True: a step gone the general
                    # way may have written there where a match failed
                    self.add(f"w[:, {self.block(start, inst.n)}] = {value}")
        # the motives' utilities and existence side by side, in motive order (a rollout reads
        # those, not Step.motives): one where for them all, none where every instance exists in
        # every row
        picked: dict[int, tuple[str, str]] = {}
        at_match: dict[int, tuple[str, str, int, Arr]] = {}  # ordered: (value, mask, matches, picks)
        for run in g.motives:
            for mem, (values, ok) in zip(run.members, self.run(run), strict=True):
                self.use(values, ok)
                inst = g.motive_inst[mem.rule.index]
                n = len(inst.of_match[0])
                if inst.ordered is not None:  # the value at each instance's match, unmasked
                    sel = self.sel(inst.ordered)
                    e = ok if ok == "True" else f"{self.full(ok, n)}[:, {sel}]"
                    picked[mem.rule.index] = (f"{self.full(values[0], n)}[:, {sel}]", e)
                    at_match[mem.rule.index] = (values[0], ok, n, inst.ordered)
                else:  # masked already
                    u, e, _ = self.best(inst, [(values[0], ok, values[1:])], n)
                    picked[mem.rule.index] = (u, e)
        order = g.motive_order
        masks = [self.picked(at_match[mi][1], at_match[mi][3]) for mi in order if mi in at_match]
        statics = [m for m in masks if m is not None]
        if picked and len(at_match) == len(order) and len(statics) == len(order):
            # every instance one match's, its mask the same in every row: the values picked by
            # one index, existence made once per batch
            exists = np.concatenate(
                [np.ones(len(at_match[mi][3]), dtype=bool) if m == "True" else self.ns.values[m]
                 for mi, m in zip(order, statics, strict=True)]
            )  # fmt: skip
            vs = []  # each motive's values at its instances' matches (a view where they are a run)
            for mi in order:
                v, _, n, sel_ = at_match[mi]
                whole = len(sel_) == n and bool((sel_ == np.arange(n)).all())
                vs.append(self.full(v, n) if whole else f"{self.full(v, n)}[:, {self.sel(sel_)}]")
            u = vs[0] if len(vs) == 1 else f"_hcat([{', '.join(vs)}])"
            self.pre.append(f"E = _full({self.const(exists)}, b, {len(exists)})")
            self.given.append("E")
            self.add(f"U = {u}" if exists.all() else f"U = _where(E, {u}, 0.0)")
        elif picked:
            es, us = [], []
            for mi in order:
                n = g.motive_inst[mi].n
                u, e = picked[mi]
                es.append(self.full(e, n))
                us.append(self.full(u, n))
            self.add(f"E = _hcat([{', '.join(es)}])")
            self.add(f"U = _where(E, _hcat([{', '.join(us)}]), 0.0)")
        else:
            self.add("U = _zeros((b, 0))")
            self.add(f"E = _zeros((b, 0), {self.const(bool)})")
        # the included intentions' controls, written onto their entities; what depends on the
        # plans alone (each match's weight, whether it is included) is made once per batch (pre)
        n_int = len(g.intentions)
        if g.memory is not None:  # the PID skills' integrals and rates first (colmemory)
            self.add(f"mI, mE = _madv({self.const(g.memory, 'i')}, w, inc)")
        applies: dict[int, list[str]] = {}  # per intention, (b, 1) masks of its matches' holding
        parts: list[tuple[str, Arr, int]] = []  # (a name of (b, k) values, the column each lands on, k)
        for (run, which), lands in zip(g.skills, g.skill_outs, strict=True):
            (mem,) = run.members
            live = np.flatnonzero(mem.static)  # a match whose ids and names fail never holds
            if not len(live):
                continue
            at = np.full(run.n, -1, dtype=np.int64)
            at[live] = np.arange(len(live))
            n = len(live)
            ((values, ok),) = self.run(run, None if n == run.n else live)
            self.use(values, ok)
            which = which[live]
            wt, inc_ = self.temp("h"), self.temp("q")
            one = bool((which == which[0]).all())  # one intention: its weight (b, 1) for every match
            self.pre.append(f"{wt} = inc[:, {self.sel(which[:1] if one else which)}]")
            self.pre.append(f"{inc_} = _full({wt} > 0, b, {n})")
            self.given.extend((wt, inc_))
            okw = inc_
            if ok != "True":
                okw = self.temp("m")
                self.add(f"{okw} = _and({ok}, {inc_})")
            for i in dict.fromkeys(which.tolist()):  # applicable: any match of the intention holds
                pos = np.flatnonzero(which == i)
                if n == 1:
                    got_ = okw
                elif len(pos) == 1:
                    got_ = f"{okw}[:, {self.sel(pos)}]"
                else:
                    got_ = f"_anyc({okw}[:, {self.sel(pos)}])"
                applies.setdefault(int(i), []).append(got_)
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
                parts.append((part, cols, len(keep)))
        self.applicable(applies, n_int)
        self.controls(parts)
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
                if any((at[keep] >= 0).any() for keep, _ in per_output):
                    self.use(values, ok)  # some change lands
                for v, (keep, cols) in zip(values, per_output, strict=True):
                    mine = at[keep] >= 0
                    keep, cols = at[keep][mine], cols[mine]
                    if not len(keep):
                        continue
                    if len(keep) == n:  # (b, n), or a narrower value that broadcasts to it
                        part = self.where(ok, v)
                        if part != v:
                            part = self.temp("p")
                            self.add(f"{part} = {self.where(ok, v)}")
                    else:
                        part = self.temp("p")
                        kp = self.sel(keep)
                        okk, vk = f"{self.full(ok, n)}[:, {kp}]", f"{self.full(v, n)}[:, {kp}]"
                        self.add(f"{part} = _where({okk}, {vk}, 0.0)")
                    parts.append((part, cols, len(keep)))
        self.changes(parts)
        self.add(f"return _Step(w, wc, nx, {self.const({})}, app, None, None, U, E)")
        self.stmts = live_only(self.stmts, self.forced)
        self.hoist()
        self.pre = [self.numbers(line) for line in self.pre]
        self.stmts = [self.numbers(line) for line in self.stmts]
        head = Lines()
        head.add("def pre(w, inc, b):")
        head.add("try:", 1)
        for line in self.pre:
            head.add(line, 2)
        head.add("except _err:", 1)
        head.add("return None", 2)  # every step then goes the general way
        head.add(f"return ({''.join(f'{x}, ' for x in self.given)}_bin(inc), )", 1)
        head.add("def stp(w, inc, thr, b, P):")
        head.add("if P is None:", 1)
        head.add("return _slow(w, inc, thr, None)", 2)
        head.add("try:", 1)
        head.add(f"{''.join(f'{x}, ' for x in self.given)}bw, = P", 2)
        for line in self.stmts:
            head.add(line, 2)
        head.add("except _err:", 1)
        head.add("return _slow(w, inc, thr, None)", 2)
        return head.text()


def step_function(g: Grounding) -> tuple[str, StepFn, PreFn]:
    """The generated source of one simulated step on ``g`` and the functions compiled from it:
    ``pre(w, include, b)``, once per batch, what the step needs of the plans and what is the same
    at every step (None where it raises); ``step(w, include, threshold, b, pre)`` for ``w`` of
    ``b`` rows, numpy's errors raising."""
    code = _Code(g)
    text = code.step()
    scope = compile_source(text, code.ns.values, "<pug columnar step>")
    return text, scope["stp"], scope["pre"]


def _copy(w: Arr) -> Arr:
    """A copy of ``w`` in its own order (a batch's is column-major), every bit as it is."""
    return w.copy(order="K")


def _any_column(masks: Arr) -> Arr:
    """(b, 1): whether any of each row's ``masks`` holds."""
    return np.logical_or.reduce(masks, axis=1, keepdims=True)


def _binary(include: Arr) -> bool:
    """Is every weight of the plans 0 or 1 (so that multiplying by it changes nothing)?"""
    return bool(np.logical_or(include == 0.0, include == 1.0).all())
