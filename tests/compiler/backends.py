"""The backends every semantic test runs on, beside the reference."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

from pug_agent.compiler.columnar import ColumnarBackend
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


class _Columnar:
    """The columnar backend, refusing to pass a cycle to the scalar one unnoticed."""

    def __init__(self, kb: KnowledgeBase, threshold: float) -> None:
        self.backend = ColumnarBackend(kb.program())
        self.threshold = threshold

    def cycle(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention] = (),
        ledger: Ledger | None = None,
        *,
        record: bool = True,
    ) -> CycleResult:
        return self.backend.cycle(percepts, intentions, ledger, self.threshold, record=record)


def columnar(kb: KnowledgeBase, threshold: float = 0.5) -> Cycler:
    return _Columnar(kb, threshold)  # numpy over arrays


BACKENDS: list[Runner] = [reference, scalar, columnar]
