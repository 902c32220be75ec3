"""Benchmark: proportional against PI and PID skills, in knowledge/heating.

A room 4 degrees below its setpoint of 20, warmed by a heater whose output follows its power with
a lag (a quarter of the difference per cycle) while heat leaks out of a half-open window.  Each
skill runs in a closed loop of cycles (the cycle's predictions are the next percepts) for
``--cycles`` cycles.  Printed side by side:

- settle time: the first cycle from which the temperature stays within 0.1 of the setpoint;
- overshoot: how far above the setpoint the temperature goes (0 when it never does);
- steady-state error: the setpoint less the temperature at the last cycle;
- when the motive "within 0.05 of the setpoint" pays, and the total utility.

Then the cost of the memory: one cycle with each skill (scalar backend), and a planner's rollout of
at most 60 steps (it stops once the motive has paid), generated scalar code and a columnar batch of
64 candidates, per simulated step (P against PID, both running all 60 steps), the PID one checked
to predict the closed loop's numbers first.  Timings on a shared machine are noisy: read the
ratios, measured side by side in one run.

    python bench/pid.py [--cycles 400] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pug_agent.cycle import Interpreter  # noqa: E402
from pug_agent.knowledge import load, read_percepts  # noqa: E402
from pug_agent.memory import Entity  # noqa: E402
from pug_agent.motives import Ledger  # noqa: E402
from pug_agent.planning.rollout import BatchEvaluator, Budget  # noqa: E402
from pug_agent.skills import Intention  # noqa: E402

HEATING = ROOT / "knowledge" / "heating"
SCENE = HEATING / "scenes" / "cold-room.percepts.lisp"
SETPOINT = 20.0
SKILLS = ("heat", "heat-pi", "heat-pid")


def temperature(percepts: list[Entity] | tuple[Entity, ...]) -> float:
    return float(next(e for e in percepts if e.id == "lounge").attrs["temperature"])


def best_of(fn: Callable[[], object], repeat: int) -> float:
    """The fastest of ``repeat`` runs, in seconds."""
    out = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=400)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions of the timings")
    args = ap.parse_args(argv)
    interp = Interpreter(load(HEATING))
    percepts = read_percepts(SCENE)

    print(f"closed loop, {args.cycles} cycles, setpoint {SETPOINT:g}, from {temperature(percepts):g}")
    heads = f"{'settle (cycles)':>15} {'overshoot':>10} {'steady error':>13} {'pays at':>8} {'utility':>9}"
    print(f"{'skill':<10} {heads}")
    for skill in SKILLS:
        results = interp.simulate(percepts, [Intention(skill, ("H1", "lounge"))], args.cycles)
        temps = [temperature(list(r.state.percepts)) for r in results]
        settle = next((i for i in range(len(temps)) if all(abs(t - SETPOINT) < 0.1 for t in temps[i:])), None)
        pays = next((i for i, r in enumerate(results) if r.utility(("warm", "lounge")) > 0.0), None)
        utility = sum(r.total_utility for r in results)
        over = max(0.0, max(temps) - SETPOINT)
        print(
            f"{skill:<10} {'never' if settle is None else settle:>15} {over:>10.3f} "
            f"{SETPOINT - temps[-1]:>13.4f} {'never' if pays is None else pays:>8} {utility:>9.2f}"
        )

    repeat = 20 if args.quick else 200
    print(f"\ncost of the memory (best of {repeat}; a shared machine: read the ratios)")
    one = {}
    for skill in SKILLS:
        plan = [Intention(skill, ("H1", "lounge"))]
        interp.cycle(percepts, plan)
        one[skill] = best_of(lambda plan=plan: interp.cycle(percepts, plan, record=False), repeat)
    print(f"{'one cycle, scalar backend':<42} " + "  ".join(f"{s} {one[s] * 1e6:6.1f} us" for s in SKILLS))
    print(f"{'':<42} PID / P {one['heat-pid'] / one['heat']:.2f}x")
    loop = interp.simulate(percepts, [Intention("heat-pid", ("H1", "lounge"))], 60)
    want = temperature(list(loop[-1].next_percepts))
    evaluators = (
        ("rollout, generated scalar", BatchEvaluator(interp), 1),
        ("64 rollouts, columnar batch", BatchEvaluator(interp, min_batch=1), 64),
    )
    for name, ev, n in evaluators:
        times = {}
        for skill in ("heat", "heat-pid"):
            plans = [(Intention(skill, ("H1", "lounge")),)] * n

            def run(ev: BatchEvaluator = ev, plans: list[tuple[Intention, ...]] = plans) -> object:
                return ev.rollouts(percepts, Ledger(), plans, 60, {("warm", "lounge")}, Budget(60, 10**9))

            got = run()
            if skill == "heat-pid":  # the planner predicts the closed loop's numbers
                assert abs(temperature(list(got[0].final_percepts)) - want) < 1e-12  # type: ignore[index]
            steps = got[0].steps  # type: ignore[index]  # a rollout stops once the motive has paid
            times[skill] = best_of(run, max(3, repeat // 20)) / steps
        print(f"{name + ', per step':<42} " + "  ".join(f"{s} {t * 1e6:6.1f} us" for s, t in times.items()))
        print(f"{'':<42} PID / P {times['heat-pid'] / times['heat']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
