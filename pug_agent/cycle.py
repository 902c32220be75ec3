"""One state-processing cycle: inference, utilities, controls and predictions, on a backend.

:class:`Interpreter` takes a knowledge base lowered to the IR (:mod:`pug_agent.compiler`) and
its compiled backend; :meth:`Interpreter.cycle` runs one cycle on percepts and intentions and
returns everything it computed as a :class:`CycleResult`.  :class:`Agent` keeps what carries
over between cycles (which achievements have paid) for programs that run cycle after cycle.
"""

from __future__ import annotations

from collections.abc import Sequence

from pug_agent.compiler import reference as ref
from pug_agent.compiler.columnar import ColumnarBackend
from pug_agent.compiler.ground import Unsupported
from pug_agent.compiler.pyscene import SceneCycles
from pug_agent.compiler.scalar import ScalarBackend
from pug_agent.draws import CURRENT, Draws
from pug_agent.frame import Frame
from pug_agent.hierarchy import expand, finish, has_composites
from pug_agent.inference import BeliefState, InstanceKey
from pug_agent.knowledge import KnowledgeBase
from pug_agent.memory import Entity
from pug_agent.motives import Ledger, UtilityEntry
from pug_agent.pid import NONE, Memory
from pug_agent.processes import Changes, Prediction
from pug_agent.results import CycleResult
from pug_agent.skills import Controls, Intention, IntentionResult

DEFAULT_THRESHOLD = 0.5
# From this many percepts a cycle runs on the columnar backend (bench/cycle.py measures where
# it overtakes the scalar one); smaller scenes, and knowledge it does not run, on the scalar one.
# Percepts already in columns (a Frame, as the columnar backend's next percepts are) skip the
# conversion into columns and make the scalar backend read through entity views: there the
# columnar backend overtakes far sooner.
COLUMNAR_FROM = 1200
COLUMNAR_FRAME_FROM = 150
BACKENDS = ("auto", "scalar", "columnar")

__all__ = ["COLUMNAR_FRAME_FROM", "COLUMNAR_FROM", "DEFAULT_THRESHOLD", "Agent", "CycleResult", "Interpreter"]


def scalar_backend(kb: KnowledgeBase) -> ScalarBackend:
    """The knowledge base's generated code, compiled once and shared by its interpreters."""
    got = kb._compiled.get("scalar")
    if got is None:
        got = kb._compiled["scalar"] = ScalarBackend(kb.program())
    return got  # type: ignore[return-value]  # the cache holds this backend under this key only


def columnar_backend(kb: KnowledgeBase) -> ColumnarBackend:
    """The knowledge base's columnar backend (its kernels are made as scenes need them), shared."""
    got = kb._compiled.get("columnar")
    if got is None:
        got = kb._compiled["columnar"] = ColumnarBackend(kb.program())
    return got  # type: ignore[return-value]  # the cache holds this backend under this key only


class UtilitiesPhase:
    """``interpreter.utilities``: the utilities of a belief state."""

    def __init__(self, interpreter: Interpreter) -> None:
        self._interpreter = interpreter
        self.motives = interpreter.program.motives  # each with its index and type

    def run(self, state: BeliefState, ledger: Ledger) -> tuple[dict[InstanceKey, UtilityEntry], Ledger]:
        """Utilities per instance this cycle, and the ledger after this cycle's payments."""
        return self._interpreter.backend.utilities(state, ledger)


class ExecutionPhase:
    """``interpreter.execution``: the controls of intentions on a belief state."""

    def __init__(self, interpreter: Interpreter) -> None:
        self._interpreter = interpreter

    def check(self, intentions: Sequence[Intention]) -> None:
        """Raise :class:`PugError` for an intention naming no skill or with the wrong arity."""
        ref.check_intentions(self._interpreter.program, intentions)

    def run(
        self,
        state: BeliefState,
        intentions: Sequence[Intention],
        memory: Memory = NONE,
        ledger: Ledger | None = None,
    ) -> tuple[list[IntentionResult], Controls]:
        """The intentions' results and summed controls; ``memory``: what PID skills' and composite
        skills' intentions carry from the previous cycle (:mod:`pug_agent.pid`,
        :mod:`pug_agent.hierarchy`); ``ledger``: the achievements paid, which end parts."""
        program = self._interpreter.program
        backend = self._interpreter.backend
        if not has_composites(program, intentions):
            return backend.execute(state, intentions, memory)
        expansion = expand(program, intentions, memory)
        results, controls = backend.execute(state, expansion.primitives, memory)
        return finish(program, expansion, results, state, ledger or Ledger()), controls


class Interpreter:
    """A compiled knowledge base, ready to run cycles.

    ``backend``: ``"auto"`` runs a cycle of :data:`COLUMNAR_FROM` percepts or more (of
    :data:`COLUMNAR_FRAME_FROM` or more when they come as a :class:`Frame`) on the columnar
    backend (when it runs the knowledge and the scene) and smaller ones on the scalar backend;
    ``"scalar"`` and ``"columnar"`` choose one (the columnar one still leaves to the scalar one
    what it does not run).  Both give the same results (tests/compiler/test_differential.py).
    """

    def __init__(
        self, kb: KnowledgeBase, threshold: float = DEFAULT_THRESHOLD, *, backend: str = "auto"
    ) -> None:
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"threshold must be within [0, 1], got {threshold}")
        if backend not in BACKENDS:
            raise ValueError(f"backend is one of {', '.join(BACKENDS)}, got {backend!r}")
        self.kb = kb
        self.threshold = threshold
        self.program = kb.program()
        self.backend = scalar_backend(kb)
        self.columnar = columnar_backend(kb)
        self.choice = backend
        self.scenes = SceneCycles(self.backend, self.columnar)
        # a cycle tries its scene's function first (knowledge with composite skills: their parts')
        self._scenes_first = backend != "columnar" and not self.program.composites
        self.unsupported = ""  # why the last cycle asked of the columnar backend ran on the scalar one
        self.utilities = UtilitiesPhase(self)
        self.execution = ExecutionPhase(self)

    def infer(self, percepts: Sequence[Entity]) -> BeliefState:
        return self.backend.infer(percepts, self.threshold)

    def project(
        self, state: BeliefState, controls: Controls, *, record: bool = True
    ) -> tuple[list[Prediction], Changes, list[Entity]]:
        return self.backend.project(state, controls, record=record)

    def cycle(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention] = (),
        ledger: Ledger | None = None,
        *,
        record: bool = True,
        memory: Memory | None = None,
        draws: Draws | None = None,
    ) -> CycleResult:
        """Infer, compute utilities, controls and predictions for one cycle.

        ``memory`` is what the intentions of PID skills carry from the previous cycle (the
        previous result's :attr:`CycleResult.memory`; None: every intention starts afresh).
        ``draws``: the cycle's random draws, for knowledge that draws (:mod:`pug_agent.draws`;
        None: every draw nominal)."""
        if not record and self._scenes_first:  # a scene seen before: its own function (pyscene)
            got = self.scenes.run(percepts, intentions, self.threshold, ledger)
            if got is not None:
                return got
        if draws is None or not self.program.stochastic:
            return self._cycle(percepts, intentions, ledger, record, memory)
        token = CURRENT.set(draws)
        try:
            return self._cycle(percepts, intentions, ledger, record, memory)
        finally:
            CURRENT.reset(token)

    def _cycle(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention],
        ledger: Ledger | None,
        record: bool,
        memory: Memory | None,
    ) -> CycleResult:
        if has_composites(self.program, intentions):
            return self._composite_cycle(percepts, intentions, ledger, record, memory or NONE)
        if not record and self.choice != "columnar" and self.program.composites:  # (their parts')
            got = self.scenes.run(percepts, intentions, self.threshold, ledger)
            if got is not None:
                return got
        large = self.choice == "columnar" or (
            self.choice == "auto"
            and len(percepts) >= (COLUMNAR_FRAME_FROM if isinstance(percepts, Frame) else COLUMNAR_FROM)
        )
        if large and not self.columnar.unsupported:
            try:
                return self.columnar.cycle(
                    percepts, intentions, ledger, self.threshold, record=record, memory=memory
                )
            except Unsupported as exc:
                self.unsupported = str(exc)
        return self.backend.cycle(percepts, intentions, ledger, self.threshold, record=record, memory=memory)

    def _composite_cycle(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention],
        ledger: Ledger | None,
        record: bool,
        memory: Memory,
    ) -> CycleResult:
        """A cycle whose intentions include composite skills: the backend runs the parts under way
        (:mod:`pug_agent.hierarchy`), and the result has one entry per intention given."""
        expansion = expand(self.program, intentions, memory)
        r = self._cycle(percepts, expansion.primitives, ledger, record, memory)
        r.intentions = finish(self.program, expansion, r.intentions, r.state, r.ledger)
        return r

    def simulate(
        self,
        percepts: Sequence[Entity],
        intentions: Sequence[Intention],
        steps: int,
        ledger: Ledger | None = None,
        *,
        seed: int | None = None,
        sample: int = 0,
    ) -> list[CycleResult]:
        """Repeat the cycle on its own predictions: the simplest mental simulation.  With ``seed``,
        draws are sampled (``sample`` of that seed; step ``n`` the ``n``-th cycle), else nominal."""
        out = []
        ledger = ledger or Ledger()
        memory: Memory = NONE
        for n in range(steps):
            draws = None if seed is None else Draws(seed, sample, n)
            r = self.cycle(percepts, intentions, ledger, memory=memory, draws=draws)
            out.append(r)
            percepts, ledger, memory = r.next_percepts, r.ledger, r.memory
        return out


class Agent:
    """An interpreter plus the state that carries across cycles, for embedding programs."""

    def __init__(self, kb: KnowledgeBase, threshold: float = DEFAULT_THRESHOLD) -> None:
        self.interpreter = Interpreter(kb, threshold)
        self.ledger = Ledger()
        self.memory: Memory = NONE
        self.intentions: list[Intention] = []
        self.last: CycleResult | None = None

    def step(self, percepts: Sequence[Entity], intentions: Sequence[Intention] | None = None) -> CycleResult:
        if intentions is not None:
            self.intentions = list(intentions)
        result = self.interpreter.cycle(percepts, self.intentions, self.ledger, memory=self.memory)
        self.ledger = result.ledger
        self.memory = result.memory
        self.last = result
        return result
