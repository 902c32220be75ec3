"""Hostile knowledge, percept and world files: a located error and exit 2, never a traceback or a hang.

The fixtures under tests/fixtures/errors/ (run by test_errors.py) hold the small cases with their exact
messages; the big inputs (100,000 levels of nesting, a 10 MB expression) are generated here."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pug_agent import load, loads, parse_percepts, read_percepts
from pug_agent.errors import LanguageError, PugError
from pug_agent.language.limits import MAX_NESTING_CEILING, Limits
from pug_agent.language.reader import brief, read_text
from pug_sim.world import load_world, parse_world

from ..conftest import ROBOT2D, TABLE1

FIGURE1 = ROBOT2D / "scenes" / "figure1.world.lisp"
VALID_TEXTS = [p.read_text() for p in [*sorted(ROBOT2D.glob("*.lisp")), TABLE1, FIGURE1]]


@pytest.fixture
def limits_from_env(monkeypatch: pytest.MonkeyPatch) -> Iterator[Callable[[dict[str, str]], None]]:
    def use(values: dict[str, str]) -> None:
        for var, value in values.items():
            monkeypatch.setenv(var, value)

    for var in ("PUG_MAX_NESTING", "PUG_MAX_EXPRESSION_CHARS", "PUG_MAX_FILE_BYTES"):
        monkeypatch.delenv(var, raising=False)
    yield use


def _headline(call: Callable[[], object]) -> str:
    with pytest.raises(PugError) as info:
        call()
    return info.value.headline()


# --------------------------------------------------------------------------- the limits


def test_100000_nested_parentheses_are_one_located_error(tmp_path: Path) -> None:
    path = tmp_path / "deep.lisp"
    path.write_text("(concepts\n  " + "(" * 100_000)
    assert _headline(lambda: load(path)) == (
        f"{path}:2:102: error: this '(' nests deeper than the limit of 100 levels (PUG_MAX_NESTING)"
    )


@pytest.mark.parametrize("depth", [300, 400, 490, 1000])
def test_deep_but_closed_nesting_renders_without_recursion(depth: int) -> None:
    text = "(" * depth + ")" * depth
    with pytest.raises(PugError) as info:
        loads(text, "deep.lisp")
    assert info.value.headline() == (
        "deep.lisp:1:101: error: this '(' nests deeper than the limit of 100 levels (PUG_MAX_NESTING)"
    )
    _, shown, caret = info.value.render().splitlines()
    assert len(shown) < 120  # a window of the line, not all of it
    assert shown[caret.index("^")] == "("


def test_the_deepest_nesting_allowed_loads_and_prints() -> None:
    depth = 98  # (concepts (head ... :veracity <98 levels>)) is 100 levels in all
    expr = "(+ " * depth + "1" + ")" * depth
    kb = loads(f"(concepts ((near ^id ?x) :elements ((thing ^id ?x)) :veracity {expr}))", "ok.lisp")
    assert len(kb.concepts) == 1
    (form,) = read_text("(" * 100 + ")" * 100)
    assert str(form) == "(" * 100 + ")" * 100


def test_a_10_mb_expression_is_refused_before_it_is_read(tmp_path: Path) -> None:
    path = tmp_path / "big.lisp"
    body = "(concepts ((near ^id ?x) :elements ((thing ^id ?x)) :veracity (+ " + "1 " * 5_000_000 + ")))"
    path.write_text(body)
    size = path.stat().st_size
    assert _headline(lambda: load(path)) == (
        f"{path}:1:1: error: the file is {size} bytes, more than the limit of 1048576 (PUG_MAX_FILE_BYTES)"
    )
    assert _headline(lambda: loads(body, "big.lisp")) == (
        f"big.lisp:1:1: error: the file is {size} bytes, more than the limit of 1048576 (PUG_MAX_FILE_BYTES)"
    )


def test_an_expression_longer_than_its_limit_is_refused_at_its_start() -> None:
    text = "(concepts)\n\n  (concepts ((near ^id ?x) :veracity (+ " + "1 " * 200_000 + ")))"
    assert _headline(lambda: loads(text, "long.lisp")) == (
        "long.lisp:3:3: error: this expression is longer than the limit of 262144 characters "
        "(PUG_MAX_EXPRESSION_CHARS)"
    )


def test_limits_are_configurable_from_the_environment(
    limits_from_env: Callable[[dict[str, str]], None], tmp_path: Path
) -> None:
    limits_from_env({"PUG_MAX_NESTING": "3", "PUG_MAX_EXPRESSION_CHARS": "40", "PUG_MAX_FILE_BYTES": "64"})
    assert _headline(lambda: read_text("((()))(((())))", "n.lisp")) == (
        "n.lisp:1:10: error: this '(' nests deeper than the limit of 3 levels (PUG_MAX_NESTING)"
    )
    assert _headline(lambda: read_text("(a) (" + "b " * 20 + ")", "e.lisp")) == (
        "e.lisp:1:5: error: this expression is longer than the limit of 40 characters "
        "(PUG_MAX_EXPRESSION_CHARS)"
    )
    path = tmp_path / "f.lisp"
    path.write_text("(a)" * 22)
    assert _headline(lambda: read_percepts(path)) == (
        f"{path}:1:1: error: the file is 66 bytes, more than the limit of 64 (PUG_MAX_FILE_BYTES)"
    )
    assert len(read_text("(a)" * 21)) == 21  # 63 bytes: within every limit


def test_limits_given_explicitly_win_over_the_environment(
    limits_from_env: Callable[[dict[str, str]], None],
) -> None:
    limits_from_env({"PUG_MAX_NESTING": "2"})
    assert len(read_text("((((a))))", limits=Limits(max_nesting=4))) == 1
    with pytest.raises(LanguageError, match="limit of 2 levels"):
        read_text("((((a))))")


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("deep", "error: PUG_MAX_NESTING must be a whole number, got 'deep'"),
        ("0", "error: PUG_MAX_NESTING must be a whole number from 1 to 256, got 0"),
        ("100000", "error: PUG_MAX_NESTING must be a whole number from 1 to 256, got 100000"),
    ],
)
def test_a_bad_limit_is_a_clear_error(
    limits_from_env: Callable[[dict[str, str]], None], value: str, message: str
) -> None:
    limits_from_env({"PUG_MAX_NESTING": value})
    assert _headline(lambda: loads("(concepts)")) == message
    assert MAX_NESTING_CEILING == 256


# --------------------------------------------------------------------------- characters and encodings


def test_a_nul_inside_a_symbol_is_refused_in_every_reader(tmp_path: Path) -> None:
    text = "(object ^id O\x001 ^distance 2.0)"
    message = "error: control character U+0000 (NUL) is not allowed"
    assert message in _headline(lambda: parse_percepts(text, "p.lisp"))
    assert _headline(lambda: parse_percepts(text, "p.lisp")).startswith("p.lisp:1:14: ")
    assert _headline(lambda: parse_world(f"(world {text})", "w.lisp")).startswith("w.lisp:1:21: ")
    path = tmp_path / "w.world.lisp"
    path.write_bytes(FIGURE1.read_bytes().replace(b"^id O2", b"^id O\x002"))
    line = 1 + FIGURE1.read_bytes().split(b"^id O2")[0].count(b"\n")
    assert _headline(lambda: load_world(path)).startswith(f"{path}:{line}:")


def test_a_non_utf8_percepts_file_is_located(tmp_path: Path) -> None:
    path = tmp_path / "p.percepts.lisp"
    path.write_bytes(b"(robot ^id R1 ^radius 0.15)\n(object ^id O\xe91 ^distance 2.0)\n")
    assert _headline(lambda: read_percepts(path)) == (
        f"{path}:2:14: error: not UTF-8 text at byte 0xE9 (invalid continuation byte): save the file as UTF-8"
    )


def test_a_byte_order_mark_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "bom.percepts.lisp"
    path.write_bytes(b"\xef\xbb\xbf" + TABLE1.read_bytes())
    assert read_percepts(path) == read_percepts(TABLE1)


def test_only_regular_files_are_read(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.lisp"
    os.mkfifo(fifo)  # opening it would wait for a writer forever
    assert _headline(lambda: load(fifo)) == f"error: cannot read {fifo}: not a regular file"


def test_a_rendered_error_never_sends_control_characters_to_the_terminal() -> None:
    with pytest.raises(PugError) as info:
        loads('(concepts ((near ^id ?x) :elements ((thing ^id ?x ^k "\x1b]0;owned\x07")) :veracity 1))')
    rendered = info.value.render()
    assert "\x1b" not in rendered and "\x07" not in rendered
    assert "\u241b]0;owned\u2407" in rendered


def test_a_lone_surrogate_in_a_text_is_refused() -> None:
    assert _headline(lambda: read_text('(a "\ud83d")', "s.lisp")) == (
        "s.lisp:1:5: error: U+D83D is a lone surrogate, not a character"
    )


def test_a_crlf_file_renders_its_line_without_the_carriage_return() -> None:
    with pytest.raises(PugError) as info:
        loads("(concepts\r\n  ((near ^id ?x) :elements ((thing ^id ?x)) :veracity ?q))\r\n", "crlf.lisp")
    _, shown, caret = info.value.render().splitlines()
    assert shown == "    ((near ^id ?x) :elements ((thing ^id ?x)) :veracity ?q))"
    assert shown[caret.index("^") :] == "?q))"


def test_a_long_line_is_shown_as_a_window_with_the_caret_under_the_column() -> None:
    text = "(concepts ((near ^id ?x) :elements ((thing ^id ?x)) :veracity (+ " + "1 " * 5000 + "?q)))"
    with pytest.raises(PugError) as info:
        loads(text, "wide.lisp")
    headline, shown, caret = info.value.render().splitlines()
    assert headline == f"wide.lisp:1:{text.index('?q') + 1}: error: unbound variable ?q"
    assert len(shown) <= 2 + 3 + 100 + 3
    assert shown[caret.index("^") :].startswith("?q")


def test_brief_cuts_without_walking_everything() -> None:
    (form,) = read_text("(a (b (c d e f g h i j k l m n o p)))")
    assert brief(form, 12) == "(a (b (c ..."
    assert brief(form, 100) == str(form) == "(a (b (c d e f g h i j k l m n o p)))"


# --------------------------------------------------------------------------- the command line


def test_pug_check_on_hostile_files_exits_2_with_located_errors(tmp_path: Path) -> None:
    """Run as a user would, in a child process: no traceback, every error located, exit 2."""
    files = {
        "deep.lisp": b"(concepts " + b"(" * 100_000,
        "big.lisp": b"(concepts (" + b"x " * 5_000_000 + b"))",
        "latin1.lisp": "(concepts) ; caf\u00e9".encode("latin-1"),
        "nul.lisp": b"(concepts ((ne\x00ar ^id ?x)))",
    }
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    argv = [sys.executable, "-m", "pug_agent.cli", "check", *sorted(files)]
    done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    headlines = [line for line in done.stderr.splitlines() if ": error: " in line]
    assert [h.split(":")[0] for h in headlines] == sorted(files)
    assert all(h.split(": error: ")[0].count(":") == 2 for h in headlines), headlines  # FILE:LINE:COL


def test_pug_infer_and_pug_sim_report_hostile_data_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pug_agent.cli import main

    percepts = tmp_path / "bad.percepts.lisp"
    percepts.write_bytes(b"(robot ^id R\x001)")
    assert main(["infer", str(ROBOT2D), "--percepts", str(percepts)]) == 2
    assert capsys.readouterr().err.startswith(f"{percepts}:1:13: error: control character U+0000")
    world = tmp_path / "bad.world.lisp"
    world.write_bytes(b"(world " * 200)
    assert main(["sim", "--world", str(world), "--no-multicast-scouting"]) == 2
    assert capsys.readouterr().err.startswith(f"{world}:1:701: error: this '(' nests deeper")


# --------------------------------------------------------------------------- property: only PugError


_SEXP_CHARS = "()[]\"';\\ \t\n^?$.-+*/0123456789eEabcdt\x00\x1b\u00a0\u200b\u202e\ud800é"
_VALID = st.sampled_from(VALID_TEXTS)
_DEEP = st.builds(  # brackets nested up to 1,500 deep, closed or not, around random text
    lambda depth, opener, inner, closed: opener * depth + inner + (_CLOSE[opener] * depth if closed else ""),
    st.integers(0, 1_500),
    st.sampled_from(["(", "[", "(a ", "'("]),
    st.text(alphabet=_SEXP_CHARS, max_size=20),
    st.booleans(),
)
_CLOSE = {"(": ")", "[": "]", "(a ": ")", "'(": ")"}
_LONG = {  # numbers of thousands of digits, long names and strings, chains of quotes
    "number": lambda n: "(a " + "9" * n + ")",
    "name": lambda n: "(a" * 3 + "b" * n + ")" * 3,
    "string": lambda n: '(a "' + "s" * n + '")',
    "quotes": lambda n: "'" * n + "a",
}
_LONG_ATOMS = st.builds(
    lambda kind, n: _LONG[kind](n), st.sampled_from(sorted(_LONG)), st.integers(300, 5_000)
)
_TEXTS = st.one_of(
    st.text(max_size=200),
    st.text(alphabet=_SEXP_CHARS, max_size=200),
    _DEEP,
    _LONG_ATOMS,
    st.builds(  # valid knowledge, percepts and worlds with a few characters cut or added
        lambda text, edits: _mutate(text, edits),
        _VALID,
        st.lists(st.tuples(st.floats(0, 1), st.integers(0, 3), st.text(_SEXP_CHARS, max_size=3)), max_size=4),
    ),
)
_BYTES = st.one_of(
    st.binary(max_size=200),
    _TEXTS.map(lambda t: t.encode("utf-8", "surrogatepass")),
    st.builds(  # valid files with a few bytes put in
        lambda text, where, junk: _splice(text.encode(), where, junk),
        _VALID,
        st.floats(0, 1),
        st.binary(min_size=1, max_size=4),
    ),
)


def _mutate(text: str, edits: list[tuple[float, int, str]]) -> str:
    for where, cut, insert in edits:
        at = int(where * len(text))
        text = text[:at] + insert + text[at + cut :]
    return text


def _splice(data: bytes, where: float, junk: bytes) -> bytes:
    at = int(where * len(data))
    return data[:at] + junk + data[at:]


_ONLY_PUG_ERRORS = settings(
    max_examples=5_000,
    deadline=2_000,  # milliseconds for one example: a hang or a quadratic blow-up fails it
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _only_pug_error(call: Callable[[], object]) -> None:
    try:
        call()
    except PugError as exc:
        exc.render()  # rendering never fails either


@_ONLY_PUG_ERRORS
@given(_TEXTS)
def test_any_text_gives_a_result_or_a_pug_error(text: str) -> None:
    _only_pug_error(lambda: loads(text, "fuzz.lisp"))
    _only_pug_error(lambda: parse_percepts(text, "fuzz.percepts.lisp"))
    _only_pug_error(lambda: parse_world(text, "fuzz.world.lisp"))


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@_ONLY_PUG_ERRORS
@given(data=_BYTES)
def test_any_bytes_give_a_result_or_a_pug_error(fuzz_dir: Path, data: bytes) -> None:
    path = fuzz_dir / f"fuzz-{next(_NUMBERS)}.lisp"  # a new file: truncating one makes ext4 flush it
    path.write_bytes(data)
    _only_pug_error(lambda: load(path))
    _only_pug_error(lambda: read_percepts(path))
    _only_pug_error(lambda: load_world(path))
    path.unlink()


_NUMBERS = itertools.count()
