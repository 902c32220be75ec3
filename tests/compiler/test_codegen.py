"""Generated code holds no text of any file: every token of every generated source is checked."""

from __future__ import annotations

import io
import re
import tokenize

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pug_agent.cli import main
from pug_agent.compiler import ir, pyrollout
from pug_agent.compiler.codegen import (
    ATTRIBUTES,
    GENERATED,
    KEYWORDS,
    PYTHON_NAMES,
    check_tokens,
    compile_source,
    literal,
)
from pug_agent.compiler.columnar import ColumnarBackend
from pug_agent.compiler.scalar import ScalarBackend
from pug_agent.errors import ErrorList, InternalError
from pug_agent.knowledge import load, loads, parse_percepts, read_percepts
from pug_agent.memory import Entity
from pug_agent.skills import Intention, parse_intentions

from ..conftest import FIXTURES, KNOWLEDGE
from .strategies import worlds

REPOSITORY = [
    [KNOWLEDGE / "robot2d"],
    [KNOWLEDGE / "thermostat"],
    [KNOWLEDGE / "heating"],
    [KNOWLEDGE / "robot2d", KNOWLEDGE / "errands"],
    [FIXTURES / "knowledge" / "recursive.lisp"],
]


def names_in(source: str) -> set[str]:
    return {
        t.string for t in tokenize.generate_tokens(io.StringIO(source).readline) if t.type == tokenize.NAME
    }


def knowledge_names(program: ir.Program) -> set[str]:
    """Every name a program holds: types, attribute names, rule names, names compared with."""
    out: set[str] = set(program.controls)
    for rule in program.rules():
        out.add(rule.name)
        for m in rule.join.matches:
            out.add(m.type)
            out.update(name for name, _ in m.attrs)
            out.update(str(t.value) for _, t in m.attrs if t.op is ir.Op.CONST)
            out.update(str(t.value) for t in m.ids or () if t.op is ir.Op.CONST)
        for o in (rule.head, rule.target, *rule.outputs):
            if o is not None:
                out.add(o.type)
                out.update(name for name, _ in o.attrs)
    return out


def own_word(name: str) -> bool:
    """A word generated code is made of, whatever the knowledge says."""
    return name in KEYWORDS or name in PYTHON_NAMES or name in ATTRIBUTES or bool(GENERATED.fullmatch(name))


@pytest.mark.parametrize("paths", REPOSITORY, ids=lambda ps: "+".join(p.stem for p in ps))
def test_every_repository_knowledge_base_generates_only_checked_tokens(paths) -> None:  # type: ignore[no-untyped-def]
    kb = load(paths)
    source = ScalarBackend(kb.program()).compiled.source
    check_tokens(source)
    names = knowledge_names(kb.program())
    assert {"distance", "robot", "angle"} & names or {"temperature", "link"} & names
    # the knowledge's names are constants in the namespace, never tokens of the source
    assert not {n for n in names if not own_word(n)} & names_in(source)


def columnar_sources(kb, percepts, intentions) -> list[str]:  # type: ignore[no-untyped-def]
    """Every source the columnar backend generates for a scene: its kernels, a simulated step,
    and a rollout of one plan in generated scalar code on its grounding."""
    backend = ColumnarBackend(kb.program())
    g = backend.ground(percepts, intentions, steps=True)
    runs = [*(r for level in g.concepts for r in level), *g.motives, *(r for r, _ in g.skills), *g.processes]
    for run in runs:
        assert run.kernel.fn is not None  # made when first needed
    kernels = [k.source for k in backend._kernels.values()]
    rollouts = [pyrollout.rollout_function(g, dt)[0] for dt in (1.0, 0.5)]
    return [*kernels, *rollouts, g.fused()[0]]


SCENES = [
    (KNOWLEDGE / "robot2d", "table1", "(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1)"),
    # every control summed on one column but move-to's, both avoidance skills (a batch's step)
    (
        KNOWLEDGE / "robot2d",
        "table1",
        "(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1) (avoid-on-right R1 O2)",
    ),
    (KNOWLEDGE / "thermostat", "cold-kitchen", ""),
    (KNOWLEDGE / "heating", "cold-room", "(heat-pid H1 lounge) (heat-pi H1 lounge) (heat H1 lounge)"),
]


@pytest.mark.parametrize(("kb_path", "scene", "plan"), SCENES, ids=lambda x: getattr(x, "stem", x))
def test_the_columnar_backend_generates_only_checked_tokens(kb_path, scene: str, plan: str) -> None:  # type: ignore[no-untyped-def]
    kb = load(kb_path)
    percepts = read_percepts(kb_path / "scenes" / f"{scene}.percepts.lisp")
    sources = columnar_sources(kb, percepts, parse_intentions(plan))
    assert len(sources) >= 4 and sources[-2].startswith("def rol(")
    assert sources[-1].startswith("def pre(") and "\ndef stp(" in sources[-1]  # once per batch, per step
    names = knowledge_names(kb.program())
    for source in sources:
        check_tokens(source)
        assert not {n for n in names if not own_word(n)} & names_in(source)


HOSTILE_NAMES = [
    "__import__", "os", "system", "eval", "exec", "lambda", "import", "print", "open", "globals",
    "__builtins__", "exit", "x.y", "a;b", "a'b", "a\\b", "#x", "s1", "K0", "W", "raise", "def",
]  # fmt: skip


def hostile(name: str) -> str:
    return f"""
    (controls ({name} ^{name}))
    (concepts
      (({name} ^id (?a ?b) ^{name} ?x)
       :elements (({name} ^id ?a ^{name} ?x ^kind {name}) (other ^id ?b ^{name} ?y))
       :tests ((= ?x {name}) (/= ?y {name}))
       :veracity (cond ((= ?x {name}) 1.0) (t 0.0))))
    (motives
      (({name} ^id (?a ?b)) :conditions (({name} ^id (?a ?b))) :utility 2.5 :type achievement))
    (skills
      (({name} ?a) :elements (({name} ^id ?a ^{name} ?x))
       :control (({name} ^id ?a ^{name} (* 2.0 $mismatch))) :target (({name} ^id (?a {name})))))
    (processes
      (({name} ?a) :elements (({name} ^id ?a ^{name} ?x)) :changes (({name} ^id ?a ^{name} 1.5))))
    """


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_hostile_names_never_reach_the_source(name: str) -> None:
    try:
        kb = loads(hostile(name))
    except ErrorList as refused:  # a name the reader does not take is refused where it stands
        assert all(e.span is not None for e in refused.errors)
        return
    source = ScalarBackend(kb.program()).compiled.source
    check_tokens(source)
    if not own_word(name):
        assert name not in names_in(source)
    assert "'" not in source and '"' not in source and "#" not in source
    # the same names through the columnar backend (which does not run that recursive concept)
    text = hostile(name)
    for before in (f"(({name} ^id (?a ?b) ^{name} ?x)", f":conditions (({name} ^id", f":target (({name} ^id"):
        text = text.replace(before, before.replace(f"({name} ^id", f"({name}-c ^id"))
    kb = loads(text)
    scene = parse_percepts(f"({name} ^id a1 ^{name} 1.0 ^kind {name}) (other ^id b1 ^{name} 2.0)")
    for source in columnar_sources(kb, scene, [Intention(name, ("a1",))]):
        check_tokens(source)
        if not own_word(name):
            assert name not in names_in(source)


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(world=worlds(), name=st.sampled_from(HOSTILE_NAMES))
def test_generated_knowledge_with_hostile_names_gives_checked_tokens(world, name: str) -> None:  # type: ignore[no-untyped-def]
    text = re.sub(r"\b(a|b|x|y|z|k|p|q|c0|c1|s0|p0)\b", lambda m: f"{name}{m.group(1)}", world.text)
    try:
        kb = loads(text)
    except ErrorList:
        return  # a name the reader does not take, or two that became one
    check_tokens(ScalarBackend(kb.program()).compiled.source)


@pytest.mark.parametrize(
    "source",
    [
        "x = 'robot'\n",  # a string
        "x = 1  # robot\n",  # a comment
        "import os\n",  # a keyword generated code never uses
        "robot = 1\n",  # a name not generated
        "x = 1e3\n",  # a number that is not the repr of a float
        "x = 1e999\n",  # not finite
        "x = 0x10\n",
        "x = .5\n",  # a number the plain cut would read as an attribute
        "x = 1j\n",
        "x = 1_0\n",
        "x = 1.e5\n",
        "x = 0b1\n",
        "x = \xa0t1\n",  # a character no token of generated code holds
    ],
)
def test_the_token_check_refuses_what_generated_code_never_holds(source: str) -> None:
    with pytest.raises((InternalError, SyntaxError)):
        check_tokens(source)
    with pytest.raises((InternalError, SyntaxError)):
        compile_source(source, {}, "<test>")


def test_the_plain_cut_gives_the_tokenizer_s_tokens_on_every_generated_source(robot_kb) -> None:  # type: ignore[no-untyped-def]
    import io
    import tokenize

    from pug_agent.compiler.codegen import _PLAIN

    percepts = read_percepts(KNOWLEDGE / "robot2d" / "scenes" / "table1.percepts.lisp")
    plan = parse_intentions("(move-to R1 O3) (turn-to R1 O3) (avoid-on-left R1 O1)")
    sources = [ScalarBackend(robot_kb.program()).compiled.source, *columnar_sources(robot_kb, percepts, plan)]
    for source in sources:
        plain = [m.group() for m in _PLAIN.finditer(source) if m.lastgroup != "ws"]
        skip = (tokenize.NEWLINE, tokenize.NL, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER)
        made = tokenize.generate_tokens(io.StringIO(source).readline)
        tokens = [t.string for t in made if t.type not in skip]
        assert plain == tokens
        assert "".join(m.group() for m in _PLAIN.finditer(source)) == source  # every character cut


def test_numbers_are_written_as_the_repr_of_a_finite_float() -> None:
    assert literal(0.1) == "0.1" and literal(-2.0) == "(-2.0)" and literal(1e-300) == "1e-300"
    for bad in (float("inf"), float("nan")):
        with pytest.raises(InternalError):
            literal(bad)


def test_show_code_prints_a_rule_and_its_generated_function(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["check", str(KNOWLEDGE / "robot2d"), "--show-code", "move-relative"])
    out = capsys.readouterr().out
    assert code == 0
    assert out.startswith("ok: 5 file(s)")
    assert ";; process move-relative, " in out and ";;   ((move-relative ?r ?o)" in out
    body = "\n".join(line for line in out.splitlines() if not line.startswith((";;", "ok:")))
    assert body.lstrip().startswith("def nst")
    check_tokens(body.strip() + "\n")
    assert ";;   K" in out and "'distance'" in out  # what its constants are bound to
    assert main(["check", str(KNOWLEDGE / "robot2d"), "--show-code", "no-such-rule"]) == 2


def test_rules_of_one_shape_share_one_loop_nest(robot_kb) -> None:  # type: ignore[no-untyped-def]
    backend = ScalarBackend(robot_kb.program())
    runs: dict[str, set[str]] = {}
    for rule, code in backend.rule_code():
        runs.setdefault(code.splitlines()[0], set()).add(f"{rule.kind.value} {rule.name}")
    concepts = {f"concept {c.name}" for c in robot_kb.concepts}
    # robot-at, robot-facing, approaching, clear-on-left, clear-on-right: one nest for inference alone,
    # one in the whole cycle, where the motives (of the same shape) join them
    assert [names & concepts for names in runs.values() if names & concepts] == [concepts, concepts]
    assert any(names == concepts | {f"motive {m.name}" for m in robot_kb.motives} for names in runs.values())


def test_an_entity_missing_one_of_the_attributes_read_matches_no_rule_that_needs_it() -> None:
    """Attributes are read by subscript while all are there; an entity missing one is read again
    with the mark of a missing value, so it matches only the rules that do not need it, and no
    value of the entity before it is left in a read."""
    kb = loads(
        "(concepts ((both ^id ?o) :elements ((thing ^id ?o ^a ?a ^b ?b)) :veracity (/ (+ ?a ?b) 10.0))"
        " ((just-a ^id ?o) :elements ((thing ^id ?o ^a ?a)) :veracity (/ ?a 10.0)))"
    )
    backend = ScalarBackend(kb.program())
    assert "except KeyError:" in backend.compiled.source
    things = [
        Entity("thing", "T1", {"a": 1.0, "b": 2.0}),
        Entity("thing", "T2", {"a": 4.0}),
        Entity("thing", "T3", {"b": 5.0}),
    ]
    state = backend.cycle(things).state
    assert {k: round(e.veracity, 9) for k, e in state.instances.items()} == {
        ("both", "T1"): 0.3,
        ("just-a", "T1"): 0.1,
        ("just-a", "T2"): 0.4,
    }
