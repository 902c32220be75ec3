"""Composite skills: skills made of parts, run one after another or all at once.

A composite skill names other skills as its parts, with its arguments (or names) as theirs:

    ((deliver ?r ?p ?q)
     :sequence ((go-to ?r ?p) (go-to ?r ?q))
     :target   ((delivered ^id (?r ?p ?q))))

An intention of it runs, on each cycle, the parts *under way*: in a ``:sequence`` the first part
not done yet, in a ``:parallel`` every part not done yet; a part that is composite runs its own
parts the same way, so only primitive skills ever reach a backend.  A part is **done** once its
target is *achieved* on a cycle (:func:`achieved`): an achievement motive has paid for the target
instance, or its mismatch is at most :data:`DONE_MISMATCH`; a composite part is also done when
all its parts are.  Done is for good (the intention remembers it, in :attr:`Track.done
<pug_agent.pid.Track>`): a sequence moves on and does not come back; a parallel part stops while
the others go on.  The composite itself is done when its own target is achieved or all its parts
are; then it runs nothing.

The cycle stays a function of its inputs: what the intention has done is part of the memory that
goes in and comes out (as a PID skill's integral is), so the live state level, a mental simulation
and a planner's rollouts run the same parts at the same steps.  A part's progress is judged on the
cycle that ran it (its beliefs and the ledger after that cycle's payments); the next part starts on
the next cycle.  A composite intention's result (:class:`IntentionResult`) applies when a part under
way applies; its activation is its own target's mismatch; its controls are its parts' sum; its
``parts`` are the results of the parts under way, with their positions (docs/semantics.md,
"Composite skills").
"""

from __future__ import annotations

import functools
from collections.abc import Collection, Iterator, Sequence
from dataclasses import dataclass

from pug_agent.compiler import ir
from pug_agent.inference import BeliefState, InstanceKey
from pug_agent.motives import Ledger
from pug_agent.pid import Memory, Track
from pug_agent.skills import Controls, Intention, IntentionResult

DONE_MISMATCH = 1e-9  # a target fully true (to rounding) is achieved, paid or not

__all__ = [
    "DONE_MISMATCH", "Expansion", "Stage", "achieved", "expand", "finish", "is_composite", "leaves", "place",
    "progress", "stages", "walk",
]  # fmt: skip


@dataclass(frozen=True, slots=True)
class Node:
    """One intention of the cycle and, for a composite, its parts under way."""

    intention: Intention
    composite: ir.Composite | None
    done: tuple[int, ...]  # parts done before this cycle
    active: tuple[tuple[int, Node], ...]  # parts under way: (position, node)


@dataclass(frozen=True, slots=True)
class Expansion:
    """The intentions of a cycle as trees, and the primitive ones the backend runs (each once)."""

    roots: tuple[Node, ...]
    primitives: tuple[Intention, ...]


def has_composites(program: ir.Program, intentions: Sequence[Intention]) -> bool:
    return bool(program.composites) and any(i.skill in program.composites for i in intentions)


def expand(program: ir.Program, intentions: Sequence[Intention], memory: Memory) -> Expansion:
    """The parts under way of every composite intention, from what it has done (``memory``);
    :class:`PugError` for a composite intention with the wrong number of arguments (the backend
    checks the primitive ones)."""
    from pug_agent.compiler.reference import check_intentions  # (the reference's results need this module)

    check_intentions(program, [i for i in intentions if i.skill in program.composites])
    primitives: dict[Intention, None] = {}

    def node(it: Intention) -> Node:  # as deep as the parts nest: at most 32 (the loader's bound)
        comp = program.composites.get(it.skill)
        if comp is None:
            primitives.setdefault(it)
            return Node(it, None, (), ())
        track = memory.get(it)
        done = _valid(comp, track.done if track is not None else ())
        calls = part_intentions(comp, it.args)
        todo = [n for n in range(len(calls)) if n not in done]
        if comp.order == "sequence":
            todo = todo[:1]
        return Node(it, comp, done, tuple((n, node(calls[n])) for n in todo))

    roots = tuple(node(i) for i in intentions)
    return Expansion(roots, tuple(primitives))


@functools.lru_cache(maxsize=4096)
def part_intentions(comp: ir.Composite, args: tuple[str, ...]) -> tuple[Intention, ...]:
    """The intentions of an intention's parts, in order (made once for each intention)."""
    return tuple(Intention(p.skill, p.bind(args)) for p in comp.parts)


@functools.lru_cache(maxsize=4096)
def aim_key(aim: ir.Aim, args: tuple[str, ...]) -> InstanceKey:
    return aim.key(args)


def _valid(comp: ir.Composite, done: tuple[int, ...]) -> tuple[int, ...]:
    """The parts done as memory says, kept to what can be: a sequence's are a prefix of its parts."""
    if not done:
        return done
    got = sorted({n for n in done if 0 <= n < len(comp.parts)})
    if comp.order == "sequence":
        got = [n for k, n in enumerate(got) if n == k]
    return tuple(got)


def achieved(key: InstanceKey, state: BeliefState, paid: Collection[InstanceKey]) -> bool:
    """A target is achieved when an achievement motive has paid for it (``paid``: the instances the
    ledger has paid) or it is fully true, to rounding."""
    return key in paid or 1.0 - state.veracity(key) <= DONE_MISMATCH


def finish(
    program: ir.Program,
    expansion: Expansion,
    results: Sequence[IntentionResult],
    state: BeliefState,
    ledger: Ledger,
) -> list[IntentionResult]:
    """The result of every intention of the cycle, a composite's with its parts' and its progress.
    ``results``: the backend's, one for each of ``expansion.primitives``."""
    by_intention = {r.intention: r for r in results}
    aims = program.aims
    paid = {k for _, k in ledger.paid}

    def aim(it: Intention) -> InstanceKey | None:
        a = aims.get(it.skill)
        return None if a is None else aim_key(a, it.args)

    def reached(it: Intention) -> bool:
        key = aim(it)
        return key is not None and achieved(key, state, paid)

    def result(n: Node) -> IntentionResult:
        if n.composite is None:
            return by_intention[n.intention]
        comp = n.composite
        parts = tuple((k, result(child)) for k, child in n.active)
        done = set(n.done)
        for k, r in parts:
            if (r.intention.skill in program.composites and _complete(program, r)) or reached(r.intention):
                done.add(k)
        if comp.order == "sequence":  # parts already achieved further on are done too
            k = len(n.done) + (1 if n.active and n.active[0][0] in done else 0)
            calls = part_intentions(comp, n.intention.args)
            while k < len(calls) and k not in done:
                if not reached(calls[k]):
                    break
                done.add(k)
                k += 1
        key = aim(n.intention)
        mismatch = 1.0 - state.veracity(key) if key is not None else 0.0
        if key is not None and achieved(key, state, paid):
            done = set(range(len(comp.parts)))
        controls: Controls = {}
        for _, r in parts:
            for ent, values in r.controls.items():
                mine = controls.setdefault(ent, {})
                for attr, v in values.items():
                    mine[attr] = mine.get(attr, 0.0) + v
        applicable = any(r.applicable for _, r in parts)
        track = Track(0.0, mismatch, 0.0, tuple(sorted(done)))
        return IntentionResult(n.intention, applicable, mismatch, controls, track, parts)

    return [result(n) for n in expansion.roots]


def _complete(program: ir.Program, r: IntentionResult) -> bool:
    comp = program.composites[r.intention.skill]
    return r.memory is not None and len(r.memory.done) == len(comp.parts)


Path = tuple[tuple[int, IntentionResult], ...]  # from a composite down to one of its parts


def is_composite(r: IntentionResult) -> bool:
    """The result of a composite intention: parts under way, or parts done."""
    return bool(r.parts) or (r.memory is not None and bool(r.memory.done))


def walk(results: Sequence[IntentionResult]) -> Iterator[IntentionResult]:
    """Every result, and every part's under it, depth first."""
    for r in results:
        yield r
        yield from walk([p for _, p in r.parts])


def place(path: Path, root: IntentionResult) -> str:
    """Where a part is in its composite: ``(deliver R1 P D) > 2 (go-to R1 D) > 1 (move-to R1 D)``."""
    return " > ".join([str(root.intention), *(f"{k + 1} {r.intention}" for k, r in path)])


def leaves(root: IntentionResult) -> Iterator[tuple[Path, IntentionResult]]:
    """The primitive results under ``root`` with their paths from it (root itself when primitive;
    nothing under a composite that is done)."""
    if not root.parts:
        if not is_composite(root):  # a composite with nothing under way is done
            yield (), root
        return
    for k, r in root.parts:
        for path, leaf in leaves(r):
            yield ((k, r), *path), leaf


def progress(results: Sequence[IntentionResult]) -> tuple[tuple[Intention, tuple[int, ...]], ...]:
    """What the composite intentions have done: it changes when a part is done."""
    return tuple(
        (r.intention, r.memory.done)
        for r in walk(results)
        if r.memory is not None and is_composite(r)
    )


@dataclass(frozen=True, slots=True)
class Stage:
    """A part of a composite intention along a simulation: from which step to which it was under
    way, and whether it was done then."""

    place: str  # "(deliver R1 P S D) > 1 (fetch R1 P S)"
    depth: int  # 1: a part of the intention itself, 2: a part of that part, ...
    start: int
    end: int
    done: bool
    intention: Intention  # the part's (the last of its place)

    def describe(self) -> str:
        steps = f"step {self.start}" if self.start == self.end else f"steps {self.start}-{self.end}"
        last = self.place.rsplit(" > ", 1)[-1]
        return f"{'  ' * (self.depth - 1)}{last}: {steps}, {'done' if self.done else 'not done'}"

    def to_json(self) -> dict[str, object]:
        return {"place": self.place, "depth": self.depth, "start": self.start, "end": self.end,
                "done": self.done}  # fmt: skip


def stages(steps: Sequence[Sequence[IntentionResult]]) -> tuple[Stage, ...]:
    """The parts of the composite intentions along a simulation (each step's results), in the
    order they were first under way."""
    first: dict[str, tuple[int, int, Intention]] = {}  # place -> (depth, first step, the part)
    last: dict[str, tuple[int, bool]] = {}  # place -> (last step, done then)

    def visit(r: IntentionResult, path: Path, root: IntentionResult, step: int) -> None:
        done = r.memory.done if r.memory is not None else ()
        for k, child in r.parts:
            here = (*path, (k, child))
            key = place(here, root)
            first.setdefault(key, (len(here), step, child.intention))
            last[key] = (step, k in done)
            visit(child, here, root, step)

    for n, results in enumerate(steps):
        for root in results:
            visit(root, (), root, n)
    return tuple(Stage(k, d, a, *last[k], part) for k, (d, a, part) in first.items())
