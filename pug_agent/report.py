"""Plain-data views of cycle results: what ``--json`` prints and what the agent traces.

The shapes are written as JSON Schemas under ``schemas/cli/``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from pug_agent.cycle import CycleResult
from pug_agent.hierarchy import is_composite
from pug_agent.inference import BeliefState, InstanceKey
from pug_agent.memory import Entity, EntityId, id_key
from pug_agent.motives import UtilityEntry
from pug_agent.processes import Changes
from pug_agent.skills import IntentionResult

Json = dict[str, Any]


def json_id(ident: EntityId) -> str | list[str]:
    return ident if isinstance(ident, str) else list(ident)


def _num(v: object) -> object:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v


def entity_json(e: Entity) -> Json:
    return {"type": e.type, "id": json_id(e.id), "attributes": {k: _num(v) for k, v in e.attrs.items()}}


def instance_json(
    key: InstanceKey, attrs: dict[str, Any], veracity: float, utility: float
) -> Json:
    return {
        "predicate": key[0],
        "id": json_id(key[1]),
        "attributes": {k: _num(v) for k, v in attrs.items()},
        "veracity": veracity,
        "utility": utility,
    }


def _sort_key(key: InstanceKey) -> tuple[str, str]:
    return (key[0], id_key(key[1]))


def beliefs_json(state: BeliefState, utilities: dict[InstanceKey, UtilityEntry]) -> list[Json]:
    out = []
    for b in sorted(state.beliefs(), key=lambda b: _sort_key(b.key)):
        u = utilities.get(b.key)
        out.append(instance_json(b.key, b.attrs, b.veracity, u.utility if u else 0.0))
    return out


def goals_json(state: BeliefState, goals: Iterable[UtilityEntry]) -> list[Json]:
    return [
        instance_json(g.key, g.attrs, state.veracity(g.key), g.utility)
        for g in sorted(goals, key=lambda g: _sort_key(g.key))
    ]


def by_entity(values: Changes) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for (_, ident), attrs in sorted(values.items(), key=lambda kv: (kv[0][0], id_key(kv[0][1]))):
        out.setdefault(id_key(ident), {}).update(attrs)
    return out


def infer_json(
    state: BeliefState, utilities: dict[InstanceKey, UtilityEntry], goals: Sequence[UtilityEntry]
) -> Json:
    return {
        "threshold": state.threshold,
        "beliefs": beliefs_json(state, utilities),
        "goals": goals_json(state, goals),
        "diagnostics": [{"where": d.where, "message": d.message} for d in state.diagnostics],
    }


def intention_json(i: IntentionResult) -> Json:
    """An intention's result; a PID skill's also says its mismatch's integral and rate this cycle; a
    composite skill's, the parts it has done and the results of those under way (with positions)."""
    out: Json = {
        "skill": i.intention.skill,
        "args": list(i.intention.args),
        "applicable": i.applicable,
        "activation": i.activation,
    }
    if is_composite(i):
        out["done"] = [n + 1 for n in i.memory.done] if i.memory is not None else []
        out["parts"] = [{"position": k + 1, **intention_json(p)} for k, p in i.parts]
    elif i.memory is not None:
        out["integral"] = i.memory.integral
        out["rate"] = i.memory.rate
    return out


def cycle_json(r: CycleResult) -> Json:
    out = infer_json(r.state, r.utilities, r.goals)
    out["intentions"] = [intention_json(i) for i in r.intentions]
    out["controls"] = by_entity(r.controls)
    out["changes"] = by_entity(r.changes)
    out["predictions"] = [
        {"process": p.process, "args": [str(a) for a in p.args], "changes": by_entity(p.changes)}
        for p in r.predictions
    ]
    out["utility"] = r.total_utility
    out["next_percepts"] = [entity_json(e) for e in r.next_percepts]
    return out
