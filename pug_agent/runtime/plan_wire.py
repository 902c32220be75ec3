"""What a planner's query and its reply carry, as the planning levels' values: one place for the
conversion both sides of the process boundary use (:mod:`pug_agent.runtime.planner_node` serves,
:mod:`pug_agent.runtime.remote` asks).

The messages themselves (:class:`~pug_agent.transport.codec.PlanRequestMsg`,
:class:`~pug_agent.transport.codec.PlanReplyMsg`) are the codec's, validated when built and decoded
through the same bounded path as every other message; ``docs/topics.md`` describes them.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

from pug_agent.inference import InstanceKey
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.pid import Memory, Track
from pug_agent.runtime.board import Segment
from pug_agent.skills import Intention
from pug_agent.transport.codec import (
    EntityMsg,
    GoalItem,
    IntentionItem,
    PaidItem,
    PlanReplyMsg,
    PlanRequestMsg,
    SegmentItem,
    TrackItem,
)

KINDS = ("motion", "task")  # a planner's services: pug/<service>/plan/<kind>


def paid_items(ledger: Ledger) -> tuple[PaidItem, ...]:
    return tuple(PaidItem(m, key[0], key[1]) for m, key in sorted(ledger.paid, key=str))


def ledger_of(msg: PlanRequestMsg) -> Ledger:
    return Ledger({(p.motive, (p.name, p.id)) for p in msg.ledger})


def goal_items(goals: Collection[InstanceKey] | None) -> tuple[GoalItem, ...] | None:
    return None if goals is None else tuple(GoalItem(k[0], k[1]) for k in sorted(goals, key=str))


def goals_of(msg: PlanRequestMsg) -> frozenset[InstanceKey] | None:
    return None if msg.goals is None else frozenset((g.name, g.id) for g in msg.goals)


def track_items(memory: Memory) -> tuple[TrackItem, ...]:
    ordered = sorted(memory.items(), key=lambda it: (it[0].skill, it[0].args))
    return tuple(TrackItem(i.skill, i.args, t.integral, t.mismatch, t.rate, t.done) for i, t in ordered)


def memory_of(msg: PlanRequestMsg) -> Memory:
    return {
        Intention(t.skill, tuple(t.args)): Track(t.integral, t.mismatch, t.rate, tuple(t.done))
        for t in msg.memory
    }


def entity_items(percepts: Sequence[Entity]) -> tuple[EntityMsg, ...]:
    return tuple(EntityMsg.from_entity(e) for e in percepts)


def intention_items(intentions: Sequence[Intention]) -> tuple[IntentionItem, ...]:
    return tuple(IntentionItem(i.skill, i.args) for i in intentions)


def intentions_of(items: Sequence[IntentionItem]) -> list[Intention]:
    return [Intention(i.skill, tuple(i.args)) for i in items]


def segment_items(segments: Sequence[Segment]) -> tuple[SegmentItem, ...]:
    return tuple(
        SegmentItem(s.goal[0], s.goal[1], intention_items(s.intentions), s.utility, s.steps) for s in segments
    )


def segments_of(reply: PlanReplyMsg) -> list[Segment]:
    return [
        Segment((s.name, s.id), tuple(intentions_of(s.intentions)), s.utility, s.steps)
        for s in reply.segments
    ]
