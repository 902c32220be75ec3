"""Differential testing at length: every backend against the reference on many random cases.

The test suite checks at least 2,000 cases per backend (tests/compiler/test_differential.py);
this runs as many as asked, with a fresh random seed each time unless one is given, and prints
how many cases agreed and why the columnar backend left some to the scalar one.  With
``--rollouts N`` it also compares the planners' simulations on N more worlds: batched rollouts
(columnar, generated step), and generated scalar rollouts, each against one plan after another on
the interpreter (tests/compiler/test_differential.py::compare_rollouts); with ``--scenes N``, the
functions written for scenes seen again against the scalar backend's general cycle
(tests/compiler/test_scenes.py::compare_scenes).

    python bench/differential.py [--worlds N] [--rollouts N] [--scenes N] [--seed S]
"""

from __future__ import annotations

import argparse
import collections
import random
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hypothesis import HealthCheck, Phase, given, seed, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from pug_agent.compiler.columnar import ColumnarBackend  # noqa: E402
from pug_agent.compiler.ground import Unsupported  # noqa: E402
from pug_agent.compiler.reference import Reference  # noqa: E402
from pug_agent.compiler.scalar import ScalarBackend  # noqa: E402
from pug_agent.knowledge import loads  # noqa: E402
from pug_agent.motives import Ledger  # noqa: E402
from tests.compiler.compare import assert_same  # noqa: E402
from tests.compiler.strategies import World, intentions, scene, worlds  # noqa: E402
from tests.compiler.test_differential import compare_rollouts  # noqa: E402
from tests.compiler.test_scenes import compare_scenes  # noqa: E402

SCENES = 5


def at_length(n: int, s: int) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Hypothesis for a run at length: ``n`` examples drawn from seed ``s``, none shrunk or kept."""
    keep = settings(
        max_examples=n,
        deadline=None,
        phases=[Phase.generate],
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    return lambda test: seed(s)(keep(test))


def run(n: int, s: int) -> collections.Counter[str]:
    counts: collections.Counter[str] = collections.Counter()

    @at_length(n, s)
    @given(world=worlds(), exact=worlds(exact=True, names=False), data=st.data())
    def check(world: World, exact: World, data: st.DataObject) -> None:
        rnd = data.draw(st.randoms(use_true_random=False))
        threshold = rnd.choice([0.3, 0.5, 0.8])
        for text, names, backend in ((world.text, True, "scalar"), (exact.text, False, "columnar")):
            kb = loads(text)
            ref = Reference(kb.program(), threshold)
            other = ScalarBackend(kb.program()) if backend == "scalar" else ColumnarBackend(kb.program())
            skills = world.skills if backend == "scalar" else exact.skills
            for _ in range(SCENES):
                percepts = scene(rnd, names=names)
                plan = intentions(rnd, World(text, skills))
                la = lb = Ledger()
                pa = pb = percepts
                for _ in range(2):
                    a = ref.cycle(pa, plan, la)
                    try:
                        b = other.cycle(pb, plan, lb, threshold)
                    except Unsupported as exc:
                        why = str(exc).split(": ", 1)[-1]
                        counts[f"{backend}: left to the scalar backend ({why})"] += 1
                        break
                    assert_same(a, b)
                    counts[f"{backend}: agreed"] += 1
                    pa, pb, la, lb = a.next_percepts, b.next_percepts, a.ledger, b.ledger

    check()
    return counts


def run_rollouts(n: int, s: int) -> collections.Counter[str]:
    counts: collections.Counter[str] = collections.Counter()

    @at_length(n, s)
    @given(world=worlds(exact=True, names=False), data=st.data(), threshold=st.sampled_from([0.5, 0.3]))
    def check(world: World, data: st.DataObject, threshold: float) -> None:
        for what, min_batch in (("batched", 1), ("generated", 1 << 30)):  # every call batched, or none
            counts[f"{what} rollouts: plans agreed"] += compare_rollouts(world, data, threshold, min_batch)

    check()
    return counts


def run_scenes(n: int, s: int) -> collections.Counter[str]:
    counts: collections.Counter[str] = collections.Counter()

    @at_length(n, s)
    @given(world=worlds(), data=st.data(), threshold=st.sampled_from([0.5, 0.3, 0.8]))
    def check(world: World, data: st.DataObject, threshold: float) -> None:
        counts.update(compare_scenes(world, data, threshold))

    check()
    return counts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=2000, help="random knowledge bases per backend (2000)")
    ap.add_argument("--rollouts", type=int, default=0, help="random knowledge bases for rollouts (0)")
    ap.add_argument("--scenes", type=int, default=0, help="random knowledge bases for scene functions (0)")
    ap.add_argument("--seed", type=int, default=None, help="the random seed (a fresh one by default)")
    args = ap.parse_args(argv)
    s = args.seed if args.seed is not None else random.randrange(1 << 30)
    parts = [(run, args.worlds, f"knowledge bases x {SCENES} scenes x 2 cycles")] if args.worlds else []
    if args.rollouts:
        parts.append((run_rollouts, args.rollouts, "knowledge bases x 2 scenes of plans, rolled out"))
    if args.scenes:
        parts.append((run_scenes, args.scenes, "knowledge bases x 5 scenes, as scene functions"))
    for fn, n, what in parts:
        t0 = time.perf_counter()
        counts = fn(n, s)
        print(f"seed {s}: {n} {what}, {time.perf_counter() - t0:.0f} s")
        for case, k in sorted(counts.items(), key=lambda kv: -kv[1]):
            print(f"  {k:>8}  {case}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
