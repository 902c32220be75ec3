"""Random draws, ``(normal MEAN SD)`` and ``(uniform LO HI)``: nominal in a cycle of the live agent,
sampled in mental simulation, reproducible, with the distributions they name, and planning that
scores a candidate by the risk measure of its samples (tests/fixtures/knowledge/drift)."""

from __future__ import annotations

import math
import statistics
from pathlib import Path

import pytest

from pug_agent.compiler.reference import Reference
from pug_agent.cycle import Interpreter
from pug_agent.draws import Draws
from pug_agent.errors import PugError
from pug_agent.knowledge import load, read_percepts
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.planning.motion import MotionParams, plan_motion
from pug_agent.planning.rollout import Budget, InterpreterEvaluator, Sampling, sampled_rollouts
from pug_agent.skills import Intention

from .conftest import ROBOT2D, TABLE1
from .schema_util import validate

DRIFT = Path(__file__).parent / "fixtures" / "knowledge" / "drift"
RETURN = Intention("return", ("C1",))


def cart(pos: float, name: str = "C1", push: float = 0.0) -> Entity:
    return Entity("cart", name, {"pos": pos, "push": push})


@pytest.fixture(scope="module")
def interp() -> Interpreter:
    return Interpreter(load(DRIFT))


def variant(tmp_path: Path, *swaps: tuple[str, str]) -> Interpreter:
    text = (DRIFT / "drift.lisp").read_text()
    for old, new in swaps:
        assert old in text
        text = text.replace(old, new)
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / "drift.lisp").write_text(text)
    return Interpreter(load(tmp_path))


def test_a_draw_is_nominal_unless_the_cycle_samples(interp: Interpreter) -> None:
    assert interp.program.stochastic
    r = interp.cycle([cart(2.0)], [RETURN])
    assert r.controls[("cart", "C1")]["push"] == -2.0  # uniform -0.2..0.2: its middle
    assert r.changes[("cart", "C1")]["pos"] == pytest.approx(-2.0 + 1.0)  # normal 1.0 0.5: its mean
    sampled = interp.cycle([cart(2.0)], [RETURN], draws=Draws(3))
    assert sampled.changes != r.changes and sampled.controls != r.controls


def test_the_same_draws_give_the_same_numbers_and_another_sample_others(interp: Interpreter) -> None:
    def change(d: Draws) -> float:
        return interp.cycle([cart(0.0)], draws=d).changes[("cart", "C1")]["pos"]

    assert change(Draws(3, 0, 0)) == change(Draws(3, 0, 0))
    assert (
        len({change(Draws(3, 0, 0)), change(Draws(3, 1, 0)), change(Draws(3, 0, 1)), change(Draws(4))}) == 4
    )


def test_draws_follow_the_distributions_they_name(interp: Interpreter) -> None:
    n = 4000
    pos = [interp.cycle([cart(0.0)], draws=Draws(11, k)).changes[("cart", "C1")]["pos"] for k in range(n)]
    assert statistics.fmean(pos) == pytest.approx(1.0, abs=4 * 0.5 / math.sqrt(n))
    assert statistics.stdev(pos) == pytest.approx(0.5, rel=0.05)
    pushes = [interp.cycle([cart(0.0)], [RETURN], draws=Draws(11, k)).controls[("cart", "C1")]["push"]
              for k in range(n)]  # fmt: skip
    assert all(-0.2 <= u < 0.2 for u in pushes)
    assert statistics.fmean(pushes) == pytest.approx(0.0, abs=4 * (0.4 / math.sqrt(12)) / math.sqrt(n))


def test_each_instance_draws_its_own_numbers_whatever_else_is_there(interp: Interpreter) -> None:
    two = interp.cycle([cart(0.0), cart(0.0, "C2")], draws=Draws(5)).changes
    three = interp.cycle([cart(0.0, "C0"), cart(0.0), cart(0.0, "C2")], draws=Draws(5)).changes
    assert two[("cart", "C1")] != two[("cart", "C2")]
    assert three[("cart", "C1")] == two[("cart", "C1")] and three[("cart", "C2")] == two[("cart", "C2")]


def test_the_reference_semantics_and_the_scalar_backend_draw_alike(interp: Interpreter) -> None:
    ref = Reference(interp.program)
    scenes = [[cart(0.5), cart(-1.0, "C2", 0.3)], [cart(2.0)]]
    for k, scene in enumerate(scenes):
        d = Draws(9, k, 2)
        from pug_agent.draws import CURRENT

        token = CURRENT.set(d)
        try:
            want = ref.cycle(scene, [RETURN])
        finally:
            CURRENT.reset(token)
        got = interp.cycle(scene, [RETURN], draws=d)
        assert got.controls == want.controls and got.changes == want.changes
        assert got.next_percepts == want.next_percepts


def test_the_columnar_backend_draws_the_scalar_backend_s_numbers(interp: Interpreter) -> None:
    columnar = Interpreter(interp.kb, backend="columnar")
    scene = [cart(0.5), cart(-1.0, "C2", 0.3), cart(2.0, "C3")]
    both = [RETURN, Intention("return", ("C2",))]
    for d in (None, Draws(9), Draws(9, 4, 7)):
        want = interp.cycle(scene, both, draws=d)
        got = columnar.cycle(scene, both, draws=d)
        assert not columnar.unsupported
        assert got.controls == want.controls and got.changes == want.changes  # to the bit


@pytest.mark.parametrize("min_batch", [1, 10**9], ids=["all in batches", "small calls generated"])
def test_sampled_rollouts_in_a_columnar_batch_are_the_scalar_ones(
    interp: Interpreter, min_batch: int
) -> None:
    from pug_agent.planning.rollout import BatchEvaluator

    plans = [(RETURN,), ()]
    sampling = Sampling(samples=6, seed=8)
    args = ([cart(3.0), cart(-2.0, "C2")], Ledger(), plans, 20, None)
    one_by_one = sampled_rollouts(InterpreterEvaluator(interp), sampling, *args, Budget(60, 10**7))
    batch = BatchEvaluator(interp, min_batch=min_batch)
    together = sampled_rollouts(batch, sampling, *args, Budget(60, 10**7))
    assert not batch.fallbacks and not batch.careful
    # the nominal rollouts of a small call generated (drawing nominally), the samples one batch
    assert batch.small == (1 if min_batch > 1 else 0)
    for a, b in zip(one_by_one, together, strict=True):
        assert b.samples == pytest.approx(a.samples, rel=1e-12) and len(set(a.samples)) == 6
        assert b.utility == pytest.approx(a.utility, rel=1e-12) and b.nominal == pytest.approx(a.nominal)


@pytest.mark.parametrize(
    "swap",
    [
        (":veracity (max 0.0 (- 1.0 (abs ?p)))", ":veracity (normal 0.5 0.1)"),
        (":utility    (- (* ?p ?p))", ":utility    (uniform -1 0)"),
    ],
    ids=["veracity", "utility"],
)
def test_a_draw_elsewhere_than_control_and_changes_is_an_error_at_its_place(
    tmp_path: Path, swap: tuple[str, str]
) -> None:
    with pytest.raises(PugError) as info:
        variant(tmp_path, swap)
    message = str(info.value)
    assert f"{tmp_path / 'drift.lisp'}:" in message and "draws a random number" in message


def sample_utilities(
    interp: Interpreter, plan: tuple[Intention, ...], sampling: Sampling, horizon: int
) -> list[float]:
    (ro,) = sampled_rollouts(
        InterpreterEvaluator(interp),
        sampling,
        [cart(5.0)],
        Ledger(),
        [plan],
        horizon,
        None,
        Budget(60, 10**7),
    )
    return list(ro.samples)


def test_the_expected_utility_of_a_known_distribution_is_its_analytic_value(interp: Interpreter) -> None:
    # from 5, one drift of N(1, 0.5^2): utility -25 at the first step, -(pos^2) at the second,
    # whose mean is -(6^2 + 0.25); its spread 4 mu^2 sigma^2 + 2 sigma^4
    k = 800
    utilities = sample_utilities(interp, (), Sampling(samples=k, seed=2), 2)
    se = math.sqrt(4 * 36 * 0.25 + 2 * 0.5**4) / math.sqrt(k)
    assert statistics.fmean(utilities) == pytest.approx(-25.0 - 36.25, abs=4 * se)
    worst = Sampling(samples=k, seed=2, risk="cvar", tail=0.1).score(utilities)
    assert worst < statistics.fmean(utilities) - 1.0  # the worst tenth lies well below the mean
    assert worst == pytest.approx(statistics.fmean(sorted(utilities)[: k // 10]))


def test_an_intention_that_applies_only_in_some_samples_is_kept(tmp_path: Path) -> None:
    # drifting around 0 on average: nominally the cart stays at 0.3, short of 0.5 where return applies
    wobbly = variant(
        tmp_path,
        ("(normal 1.0 0.5)", "(normal 0.0 1.0)"),
        (
            ":elements ((cart ^id ?c ^pos ?p))\n   :control",
            ":elements ((cart ^id ?c ^pos ?p))\n   :tests ((> (abs ?p) 0.5))\n   :control",
        ),
    )
    (ro,) = sampled_rollouts(
        InterpreterEvaluator(wobbly),
        Sampling(8, 3),
        [cart(0.3)],
        Ledger(),
        [(RETURN,)],
        10,
        None,
        Budget(60, 10**7),
    )
    nominal = InterpreterEvaluator(wobbly).rollouts(
        [cart(0.3)], Ledger(), [(RETURN,)], 10, None, Budget(60, 10**7)
    )
    assert RETURN not in nominal[0].applicable and RETURN in ro.applicable


def test_the_same_seed_gives_the_same_plan_and_another_seed_other_samples(interp: Interpreter) -> None:
    def plan(seed: int) -> tuple[tuple[Intention, ...], float]:
        found = plan_motion(interp, [cart(3.0)], params=MotionParams(horizon=30, sampling=Sampling(8, seed)))
        return found.intentions, found.utility

    first, again, other = plan(1), plan(1), plan(2)
    assert first == again and first[0] == (RETURN,)
    assert other[0] == first[0] and other[1] != first[1]


def test_one_sample_without_spread_gives_the_deterministic_plan(tmp_path: Path) -> None:
    still = variant(
        tmp_path / "a", ("(normal 1.0 0.5)", "(normal 1.0 0.0)"), ("(uniform -0.2 0.2)", "(uniform 0 0)")
    )
    plain = variant(tmp_path / "b", ("(normal 1.0 0.5)", "1.0"), ("(uniform -0.2 0.2)", "0.0"))
    assert still.program.stochastic and not plain.program.stochastic
    params = MotionParams(horizon=30, sampling=Sampling(samples=1, seed=4))
    a = plan_motion(still, [cart(3.0)], params=params)
    b = plan_motion(plain, [cart(3.0)], params=params)
    assert a.intentions == b.intentions == (RETURN,)
    assert a.utility == pytest.approx(b.utility, abs=1e-12) and a.rollout.samples == (
        pytest.approx(b.utility),
    )


def test_no_samples_plans_on_the_nominal_draws_as_a_deterministic_planner(
    interp: Interpreter, tmp_path: Path
) -> None:
    plain = variant(tmp_path, ("(normal 1.0 0.5)", "1.0"), ("(uniform -0.2 0.2)", "0.0"))
    params = MotionParams(horizon=30, sampling=Sampling(samples=0))
    a = plan_motion(interp, [cart(3.0)], params=params)
    b = plan_motion(plain, [cart(3.0)], params=params)
    assert a.intentions == b.intentions == (RETURN,)
    assert a.utility == pytest.approx(b.utility, abs=1e-9) and a.rollout.samples == ()
    sampled = plan_motion(interp, [cart(3.0)], params=MotionParams(horizon=30, sampling=Sampling(8, 1)))
    assert sampled.utility != pytest.approx(a.utility) and len(sampled.rollout.samples) == 8


def test_the_share_of_samples_clear_of_an_instance_counts_the_samples_without_its_negative_utility(
    tmp_path: Path,
) -> None:
    from pug_agent.simulation import simulate

    # away from home costs only beyond 2.5: drifting N(1, 0.5^2) a cycle from 0.3, some samples
    # get there within 2 cycles and some do not
    far = variant(tmp_path, ("(- (* ?p ?p))", "(cond ((> ?p 2.5) -1.0) (t 0.0))"))
    home = ("home", "C1")
    (ro,) = sampled_rollouts(
        InterpreterEvaluator(far), Sampling(16, 3), [cart(0.3)], Ledger(), [()], 2, None, Budget(60, 10**7)
    )
    runs = [simulate(far, [cart(0.3)], (), 2, seed=3, sample=s) for s in range(16)]
    away = [any(st.utilities.get(home, 0.0) < 0.0 for st in t.steps) for t in runs]
    assert 0 < sum(away) < 16 and ro.negative_in[home] == sum(away)
    assert ro.clear_of(home) == pytest.approx(1.0 - sum(away) / 16)
    (nominal,) = InterpreterEvaluator(far).rollouts([cart(3.0)], Ledger(), [()], 2, None, Budget(60, 10**7))
    assert nominal.samples == () and nominal.clear_of(home) == 0.0 and nominal.clear_of(("x", "y")) == 1.0


def interp_of_drift_step(scene: Path, seed: int) -> float:
    from pug_agent.knowledge import read_percepts

    r = Interpreter(load(DRIFT)).cycle(read_percepts(scene), draws=Draws(seed))
    return float(r.next_percepts[0].attrs["pos"])


def test_pug_simulate_and_pug_plan_sample_with_a_seed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from pug_agent.cli import main

    scene = tmp_path / "far.percepts.lisp"
    scene.write_text("(cart ^id C1 ^pos 3.0 ^push 0.0)\n")

    def final(*flags: str) -> float:
        assert main(["simulate", str(DRIFT), "--percepts", str(scene), "--steps", "3", "--json", *flags]) == 0
        data = json.loads(capsys.readouterr().out)
        return float(data["final_percepts"][0]["attributes"]["pos"])

    assert final() == pytest.approx(6.0)  # nominal: 1.0 a cycle
    assert main(["step", str(DRIFT), "--percepts", str(scene), "--json", "--seed", "5"]) == 0
    stepped = json.loads(capsys.readouterr().out)["next_percepts"][0]["attributes"]["pos"]
    assert stepped == interp_of_drift_step(scene, 5)
    assert final("--seed", "5") == final("--seed", "5") != final("--seed", "6")

    def planned(*flags: str) -> dict[str, object]:
        main(["plan", str(DRIFT), "--percepts", str(scene), "--horizon", "30", "--json", *flags])
        return dict(json.loads(capsys.readouterr().out))

    expected = planned("--samples", "8", "--seed", "3")
    worst = planned("--samples", "8", "--seed", "3", "--risk", "cvar", "--tail", "0.25")
    assert expected["intentions"] == worst["intentions"] == [{"skill": "return", "args": ["C1"]}]
    assert float(worst["utility"]) < float(expected["utility"])  # type: ignore[arg-type]  # a number in the JSON
    explained = planned("--samples", "8", "--seed", "3", "--explain")
    validate(explained, "cli/plan.json")
    (seed_round, *_) = explained["trace"]["rounds"]  # type: ignore[index]  # the trace's JSON
    chosen = seed_round["candidates"][seed_round["chosen"]]
    assert chosen["samples"]["risk"] == "expected" and len(chosen["samples"]["utilities"]) == 8
    assert chosen["utility"] == pytest.approx(statistics.fmean(chosen["samples"]["utilities"]))
    main(["plan", str(DRIFT), "--percepts", str(scene), "--horizon", "30", "--samples", "8", "--risk", "cvar",
          "--explain"])  # fmt: skip
    text = capsys.readouterr().out
    assert "utility: mean of the worst 10% of 8 samples; they range" in text
    with pytest.raises(SystemExit) as info:
        main(["plan", str(DRIFT), "--percepts", str(scene), "--risk", "worst"])
    assert info.value.code == 2 and "invalid choice: 'worst'" in capsys.readouterr().err
    assert main(["plan", str(DRIFT), "--percepts", str(scene), "--samples", "-1"]) == 2
    assert "samples must be 0 or more, got -1" in capsys.readouterr().err


def test_the_live_planner_says_which_samples_and_risk_figure_decided_its_plan(interp: Interpreter) -> None:
    from pug_agent.planning import motion
    from pug_agent.runtime.levels.motion import Planned
    from pug_agent.runtime.planners import motion_adapter

    plan = motion_adapter(motion, sampling=Sampling(8, 3, "cvar", 0.25))
    got = plan([cart(3.0)], interp, Ledger())
    assert isinstance(got, Planned) and got.intentions
    ((_, name, args, values),) = [w for w in got.why if w[0] == "risk"]
    assert (name, args, values["samples"], values["tail"]) == ("cvar", (), 8.0, 0.25)
    found = plan_motion(interp, [cart(3.0)], params=MotionParams(sampling=Sampling(8, 3, "cvar", 0.25)))
    assert values["measure"] == found.rollout.utility  # the score the plan was chosen by
    assert values["min"] == min(found.rollout.samples) <= values["mean"] <= values["max"]
    assert values["nominal"] == found.rollout.nominal
    # knowledge that does not draw: no risk figure
    plain = motion_adapter(motion)(read_percepts(TABLE1), Interpreter(load(ROBOT2D)), Ledger())
    assert plain.intentions and not [w for w in plain.why if w[0] == "risk"]


def test_nominal_rollouts_of_knowledge_that_draws_are_generated_and_draw_nothing(interp: Interpreter) -> None:
    from pug_agent.draws import CURRENT
    from pug_agent.planning.rollout import BatchEvaluator

    plans = [(RETURN,), ()]
    args = ([cart(3.0), cart(-2.0, "C2")], Ledger(), plans, 20, None)
    want = InterpreterEvaluator(interp).rollouts(*args, Budget(60, 10**7).start())
    ev = BatchEvaluator(interp, min_batch=10**9)
    token = CURRENT.set(Draws(5, 1, 1))  # a caller's draws are not the rollouts' (nominal)
    try:
        got = ev.rollouts(*args, Budget(60, 10**7).start())
        assert CURRENT.get() == Draws(5, 1, 1)  # and left as they were
    finally:
        CURRENT.reset(token)
    assert ev.small == 1 and not ev.careful and not ev.fallbacks
    for a, b in zip(want, got, strict=True):
        assert (a.utility, a.steps, a.applicable) == (b.utility, b.steps, b.applicable)
        for e, f in zip(a.final_percepts, b.final_percepts, strict=True):
            assert e.key == f.key and e.attrs == pytest.approx(f.attrs, abs=1e-12)
