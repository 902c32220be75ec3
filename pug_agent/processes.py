"""Predictions: instances of processes and the next percepts they imply.

The cycle's control values are first written onto their entities; every match
of a process (against those percepts and the held beliefs) is a prediction
that changes some attributes by the values of its ``:changes`` expressions.
Changes to one attribute are summed, and adding them to the percepts gives the
percepts expected on the next cycle.  A change is a difference per cycle, not a
rate: the paper's move-relative predicts -0.121 for one cycle at move rate 0.145.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from pug_agent.inference import BeliefState, Diagnostic, attr_builder, id_builder, where
from pug_agent.language.elements import Process
from pug_agent.matching import MatchPlan
from pug_agent.memory import Entity, EntityId, Memory
from pug_agent.skills import Controls

Changes = dict[tuple[str, EntityId], dict[str, float]]


@dataclass
class Prediction:
    process: str
    args: tuple[object, ...]
    changes: Changes


class CompiledProcess:
    def __init__(self, process: Process) -> None:
        self.process = process
        self.plan = MatchPlan(process.elements, process.tests)
        self.arg_slots = [self.plan.slots[a.name] for a in process.args if a.name in self.plan.slots]
        self.changes = []
        for p in process.changes:
            assert p.id is not None
            self.changes.append((p.type, id_builder(p.id, self.plan), attr_builder(p, self.plan)))
        self.where = where(process)


def with_controls(state: BeliefState, controls: Controls) -> tuple[list[Entity], Memory]:
    """The percepts with this cycle's control values written onto their entities."""
    percepts = list(state.percepts)
    memory = state.memory
    copied = False
    for i, p in enumerate(percepts):
        values = controls.get((p.type, p.id))
        if values:
            if not copied:
                memory, copied = memory.copy(), True
            percepts[i] = q = Entity(p.type, p.id, {**p.attrs, **values}, p.veracity)
            memory.add(q)
    return percepts, memory


class Projection:
    def __init__(self, processes: Sequence[Process]) -> None:
        self.processes = [CompiledProcess(p) for p in processes]

    def run(
        self, state: BeliefState, controls: Controls, *, record: bool = True
    ) -> tuple[list[Prediction], Changes, list[Entity]]:
        percepts, memory = with_controls(state, controls)
        totals: Changes = {}
        predictions: list[Prediction] = []
        for cp in self.processes:
            sink = _sink(cp, totals, state, predictions if record else None)
            errors = cp.plan.run(memory, cp.plan.new_env(), sink)
            state.diagnostics.extend(Diagnostic(cp.where, f"process {cp.process.name}: {m}") for m in errors)
        return predictions, totals, apply_changes(percepts, totals)


def _sink(
    cp: CompiledProcess, totals: Changes, state: BeliefState, predictions: list[Prediction] | None
) -> Callable[[list[Any]], None]:
    """Per match: evaluate every change, add them into ``totals`` and, if asked, record the prediction."""
    change_fns = cp.changes
    name = cp.process.name
    arg_slots = cp.arg_slots

    def emit(env: list[Any]) -> None:
        values = []  # evaluate everything first: a failing match adds nothing
        for ctype, make_id, attr_fns in change_fns:
            key = (ctype, make_id(env))
            for attr, fn in attr_fns:
                try:
                    v = fn(env)
                except (ArithmeticError, ValueError, TypeError) as exc:
                    state.diagnostics.append(Diagnostic(cp.where, f"process {name}: {exc}"))
                    return
                if not _is_number(v):
                    message = f"process {name}: change ^{attr} is not a number: {v!r}"
                    state.diagnostics.append(Diagnostic(cp.where, message))
                    return
                values.append((key, attr, v))
        for key, attr, v in values:
            total = totals.get(key)
            if total is None:
                total = totals[key] = {}
            total[attr] = total.get(attr, 0.0) + v
        if predictions is not None:
            produced: Changes = {}
            for key, attr, v in values:
                mine = produced.setdefault(key, {})
                mine[attr] = mine.get(attr, 0.0) + float(v)
            predictions.append(Prediction(name, tuple(env[i] for i in arg_slots), produced))

    return emit


def _is_number(v: object) -> bool:
    """A float or int (not a bool), and not NaN."""
    if v.__class__ is float:
        return v == v
    return isinstance(v, int) and not isinstance(v, bool)


def apply_changes(percepts: Sequence[Entity], changes: Changes) -> list[Entity]:
    """New percepts with each summed change added (an attribute not yet present starts at 0)."""
    out = []
    for p in percepts:
        delta = changes.get((p.type, p.id))
        if delta:
            attrs = dict(p.attrs)
            for attr, d in delta.items():
                old = attrs.get(attr, 0.0)
                attrs[attr] = (old if isinstance(old, (int, float)) else 0.0) + d
            p = Entity(p.type, p.id, attrs, p.veracity)
        out.append(p)
    return out
