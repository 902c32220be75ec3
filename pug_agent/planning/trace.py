"""The explanation record of a planning run (the paper's "explainable agency").

A :class:`Trace` lists, round by round, the candidates the planner simulated,
their utilities, which one it chose and why: the goal an intention serves or
the negative-utility instance a repair was meant to remove.  :meth:`Trace.render`
prints it for a person; :meth:`Trace.to_json` gives plain data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pug_agent.hierarchy import Stage
from pug_agent.inference import InstanceKey
from pug_agent.memory import format_id
from pug_agent.report import json_id
from pug_agent.skills import Intention


def show_key(key: InstanceKey) -> str:
    return f"({key[0]} {format_id(key[1])})"


def intention_json(i: Intention) -> dict[str, Any]:
    return {"skill": i.skill, "args": list(i.args)}


def key_json(key: InstanceKey) -> dict[str, Any]:
    return {"predicate": key[0], "id": json_id(key[1])}


def show_plan(plan: tuple[Intention, ...] | list[Intention]) -> str:
    return " ".join(str(i) for i in plan) if plan else "(no intentions)"


@dataclass
class Candidate:
    """One simulated candidate plan."""

    plan: tuple[Intention, ...]
    added: Intention | None  # the intention this candidate adds to its parent (None for seeds)
    purpose: str  # "goal" or "repair"
    about: InstanceKey | None  # the goal served or the instance to remove
    first_step: int | None  # for a repair: the step the instance first had negative utility
    utility: float
    steps: int
    effective: bool = True  # for a repair: did the instance's negative utility shrink?
    note: str = ""
    sampled: Sampled | None = None  # knowledge that draws: what its utility is the measure of
    stages: tuple[Stage, ...] = ()  # its composite intentions' parts along its simulation

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "intentions": [intention_json(i) for i in self.plan],
            "added": None if self.added is None else intention_json(self.added),
            "purpose": self.purpose,
            "about": None if self.about is None else key_json(self.about),
            "first_step": self.first_step,
            "utility": self.utility,
            "steps": self.steps,
            "effective": self.effective,
            "note": self.note,
        }
        if self.sampled is not None:
            out["samples"] = self.sampled.to_json()
        if self.stages:
            out["parts"] = [s.to_json() for s in self.stages]
        return out


@dataclass(frozen=True)
class Sampled:
    """A candidate of knowledge that draws: the utility of each of its sampled simulations, the risk
    measure its score is (``expected``, or ``cvar`` of the worst ``tail``) and its nominal utility."""

    utilities: tuple[float, ...]
    risk: str
    tail: float
    nominal: float

    def describe(self) -> str:
        u = self.utilities
        measure = "mean" if self.risk == "expected" else f"mean of the worst {self.tail:.0%}"
        return (
            f"{measure} of {len(u)} samples; they range {min(u):+.2f} to {max(u):+.2f}, "
            f"mean {sum(u) / len(u):+.2f}; nominal {self.nominal:+.2f}"
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "risk": self.risk,
            "tail": self.tail,
            "nominal": self.nominal,
            "utilities": list(self.utilities),
        }


@dataclass
class Round:
    number: int
    kind: str  # "seed", "repair", "task"
    candidates: list[Candidate] = field(default_factory=list)
    chosen: int | None = None  # index into candidates
    decision: str = ""

    def to_json(self) -> dict[str, Any]:
        return {
            "round": self.number,
            "kind": self.kind,
            "candidates": [c.to_json() for c in self.candidates],
            "chosen": self.chosen,
            "decision": self.decision,
        }


@dataclass
class Trace:
    title: str
    rounds: list[Round] = field(default_factory=list)
    outcome: str = ""
    notes: list[str] = field(default_factory=list)

    def round(self, kind: str) -> Round:
        r = Round(len(self.rounds), kind)
        self.rounds.append(r)
        return r

    @property
    def candidates_considered(self) -> int:
        return sum(len(r.candidates) for r in self.rounds)

    def to_json(self) -> dict[str, Any]:
        return {
            "title": self.title,
            "rounds": [r.to_json() for r in self.rounds],
            "outcome": self.outcome,
            "notes": list(self.notes),
        }

    def render(self) -> str:
        """The trace as a person would read it."""
        out = [self.title]
        for r in self.rounds:
            out.append("")
            out.append(f"Round {r.number} ({r.kind}): {len(r.candidates)} candidate(s) simulated")
            for n, c in enumerate(r.candidates):
                mark = "*" if n == r.chosen else " "
                if r.kind == "task":
                    what = f"motion plan {show_plan(c.plan)}"
                elif c.added is None:
                    what = f"start from {show_plan(c.plan)}"
                else:
                    what = f"add {c.added}"
                if c.about is not None:
                    if c.purpose == "repair":
                        why = f"to remove {show_key(c.about)} (negative from step {c.first_step})"
                    else:
                        why = f"for goal {show_key(c.about)}"
                else:
                    why = ""
                tail = "" if c.effective else "  [did not help]"
                note = f"  ({c.note})" if c.note else ""
                out.append(f" {mark} {what} {why}: utility {c.utility:+.2f} in {c.steps} steps{tail}{note}")
                if c.sampled is not None:
                    out.append(f"       utility: {c.sampled.describe()}")
                if c.stages:
                    out.append("       parts, in mental simulation:")
                    out.extend(f"         {s.describe()}" for s in c.stages)
            if r.decision:
                out.append(f"   => {r.decision}")
        for text in self.notes:
            out.append(f"note: {text}")
        if self.outcome:
            out.append("")
            out.append(self.outcome)
        return "\n".join(out)
