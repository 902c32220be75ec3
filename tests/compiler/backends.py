"""The backends every semantic test runs on, beside the reference."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

from pug_agent.compiler.reference import Reference
from pug_agent.cycle import Interpreter
from pug_agent.knowledge import KnowledgeBase
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.results import CycleResult
from pug_agent.skills import Intention


class Cycler(Protocol):
    def cycle(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention] = (),
        ledger: Ledger | None = None,
        *,
        record: bool = True,
    ) -> CycleResult: ...


Runner = Callable[[KnowledgeBase], Cycler]


def reference(kb: KnowledgeBase, threshold: float = 0.5) -> Cycler:
    return Reference(kb.program(), threshold)


def scalar(kb: KnowledgeBase, threshold: float = 0.5) -> Cycler:
    return Interpreter(kb, threshold)  # generated Python


BACKENDS: list[Runner] = [reference, scalar]
