"""A knowledge base with no robot in it runs through all four kinds of element."""

from __future__ import annotations

import itertools

import pytest

from pug_agent.cycle import Interpreter
from pug_agent.knowledge import load, loads, read_percepts
from pug_agent.skills import parse_intentions

from .conftest import FIXTURES, KNOWLEDGE

THERMO = KNOWLEDGE / "thermostat"
KITCHEN = THERMO / "scenes" / "cold-kitchen.percepts.lisp"


def test_the_domain_has_no_robot() -> None:
    for path in THERMO.rglob("*.lisp"):
        assert "robot" not in path.read_text().lower()


def test_one_cycle_through_concepts_motives_skills_processes() -> None:
    kb = load(THERMO)
    r = Interpreter(kb).cycle(read_percepts(KITCHEN), parse_intentions("(heat H1 kitchen)"))
    # concepts, including a concept over a concept (comfortable over warm)
    assert r.state.veracity(("warm", "kitchen")) == pytest.approx(0.6)
    assert r.state.veracity(("draughty", "kitchen")) == pytest.approx(0.5)
    assert r.state.veracity(("comfortable", "kitchen")) == pytest.approx(0.6)
    # motives: the open window costs 0.5 per cycle; comfort is still a pending achievement
    assert r.utility(("draughty", "kitchen")) == pytest.approx(-0.5)
    assert r.utilities[("comfortable", "kitchen")].pending_achievement
    # skills: mismatch of warm is 0.4, power 2 * 0.4
    (i,) = r.intentions
    assert i.applicable and i.activation == pytest.approx(0.4)
    assert r.controls[("heater", "H1")] == {"power": pytest.approx(0.8)}
    # processes: heating +0.4, leaking -0.02 * 0.5 * (18 - 5) = -0.13; summed
    assert r.changes[("room", "kitchen")]["temperature"] == pytest.approx(0.4 - 0.13)
    room = next(e for e in r.next_percepts if e.id == "kitchen")
    assert room.attrs["temperature"] == pytest.approx(18.27)


def test_simulation_warms_the_room_but_proportional_control_stays_short_of_the_setpoint() -> None:
    kb = load(THERMO)
    results = Interpreter(kb).simulate(read_percepts(KITCHEN), parse_intentions("(heat H1 kitchen)"), 60)
    temps = [next(e for e in r.state.percepts if e.id == "kitchen").attrs["temperature"] for r in results]
    assert all(b > a for a, b in itertools.pairwise(temps))  # monotone warming
    # the heater's power falls with the gap while the window leaks: a steady error, comfort never pays
    assert 19.0 < temps[-1] < 20.0
    assert all(r.utility(("comfortable", "kitchen")) == 0.0 for r in results)


def test_an_achievement_pays_once_when_first_reached_though_it_stays_reached() -> None:
    # the same domain with a heater that keeps a bias of 0.5: it overshoots the setpoint of 20
    text = (THERMO / "thermostat.lisp").read_text()
    biased = text.replace("(* 2.0 $mismatch)", "(+ 0.5 (* 2.0 $mismatch))")
    assert biased != text
    results = Interpreter(loads(biased)).simulate(
        read_percepts(KITCHEN), parse_intentions("(heat H1 kitchen)"), 30
    )
    temps = [next(e for e in r.state.percepts if e.id == "kitchen").attrs["temperature"] for r in results]
    paid = [r.utility(("comfortable", "kitchen")) for r in results]
    first = next(i for i, t in enumerate(temps) if t >= 20.0)
    assert first > 0 and all(t >= 20.0 for t in temps[first:])  # reached, then held to the end
    assert paid[first] == 5.0
    assert paid.count(5.0) == 1
    assert sum(paid) == 5.0


def test_recursive_concepts_reach_a_fixpoint() -> None:
    kb = load(FIXTURES / "knowledge" / "recursive.lisp")
    from pug_agent.knowledge import parse_percepts

    links = parse_percepts(
        """
        (link ^id L1 ^from a ^to b ^quality 0.9)
        (link ^id L2 ^from b ^to c ^quality 0.8)
        (link ^id L3 ^from c ^to d ^quality 0.9)
        """
    )
    state = Interpreter(kb).infer(links)
    assert state.veracity(("reach", ("a", "c"))) == pytest.approx(0.72)
    assert state.veracity(("reach", ("a", "d"))) == pytest.approx(0.648)
    assert state.instances[("reach", ("a", "d"))].attrs["hops"] == 3.0
    # below threshold a belief is not used for further inference
    strict = Interpreter(kb, threshold=0.75).infer(links)
    assert strict.veracity(("reach", ("a", "c"))) == pytest.approx(0.72)  # an instance, not held
    assert ("reach", ("a", "d")) not in strict.instances
    middle = Interpreter(kb, threshold=0.7).infer(links)  # (a c) held, so (a d) is inferred from it
    assert middle.veracity(("reach", ("a", "d"))) == pytest.approx(0.648)
    assert not state.diagnostics
