"""A message shown to a person on one short line: what ``pug watch`` and ``pug log show`` print.

The rule, in one place: items of one kind are grouped (``belief: (robot-at R1 O1) distance 2, ...``); a
kind of more than :data:`MANY` items is shown as its count (the agent's ``trace/trajectory`` carries some
256 simulated states: ``simulated: 256 items``); and a line stops before :data:`WIDTH` characters at an
item's end, saying how many items it leaves out (``... (+6 more)``).  ``width=None`` shows every item
(the commands' ``--full``).  Everything here reads messages in their wire form (:func:`codec.to_wire`, the
JSON of a log), never raises on a well-formed message, and shows text through :func:`errors.printable`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from pug_agent.errors import printable

WIDTH = 160  # characters of a line, about
MANY = 16  # items of one kind beyond which only their count is shown


def number(value: object) -> str:
    """A value as people read it: floats to 4 significant digits."""
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def values(named: Mapping[str, Any]) -> str:
    """``name value name value``."""
    return " ".join(f"{k} {number(v)}" for k, v in named.items())


def entity_id(ident: object) -> str:
    return " ".join(map(str, ident)) if isinstance(ident, (list, tuple)) else str(ident)


def item(i: Mapping[str, Any]) -> str:
    """One trace item: ``(name args...) name value ...``."""
    head = "(" + " ".join([str(i["name"]), *map(str, i.get("args", ()))]) + ")"
    rest = values(i.get("values", {}))
    return f"{head} {rest}" if rest else head


def joined(texts: Iterable[str], sep: str, width: int | None = WIDTH, counted: Sequence[int] = ()) -> str:
    """``texts`` joined by ``sep``, stopped before ``width`` characters at a text's end with ``... (+N
    more)``; ``counted[n]`` is how many items text ``n`` stands for (1 when not given)."""
    texts = list(texts)
    total = sum(counted) if counted else len(texts)
    out, shown = "", 0
    for n, text in enumerate(texts):
        piece = text if not out else sep + text
        if width is not None and out and len(out) + len(piece) > width:
            return printable(f"{out} ... (+{total - shown} more)")
        out += piece
        shown += counted[n] if counted else 1
    if width is not None and len(out) > 2 * width:  # one text far too long by itself
        out = out[: 2 * width] + "..."
    return printable(out)


def grouped(items: Sequence[Mapping[str, Any]], width: int | None = WIDTH) -> str:
    """Trace items grouped by kind, in the order kinds first appear; see the module's rule."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for i in items:
        groups.setdefault(str(i["kind"]), []).append(i)
    texts: list[str] = []  # each with the separator before it: "; " before a kind, ", " before an item
    counted: list[int] = []
    for kind, members in groups.items():
        lead = "; " if texts else ""
        if width is not None and len(members) > MANY:
            texts.append(f"{lead}{kind}: {len(members)} items")
            counted.append(len(members))
            continue
        for n, member in enumerate(members):
            texts.append(f"{lead}{kind}: {item(member)}" if n == 0 else f", {item(member)}")
            counted.append(1)
    return joined(texts, "", width, counted) or "(empty)"


def trace(data: Mapping[str, Any], width: int | None = WIDTH) -> str:
    """``[level cycle] kind: item, item; kind: ...``."""
    return f"[{data['level']} {data['cycle']}] {grouped(data.get('items', []), width)}"


def event(data: Mapping[str, Any], width: int | None = WIDTH) -> str:
    """``<source> kind: text`` (the data's values when there is no text)."""
    text = data.get("text") or values(data.get("data", {}))
    line = f"<{data['source']}> {data['kind']}: {text}"
    return printable(line if width is None or len(line) <= width else line[: width - 3] + "...")


def entities(items: Sequence[Mapping[str, Any]], width: int | None = WIDTH) -> str:
    """``R1 x 0 y 0 | O1 type obstacle ...``."""
    texts = [f"{entity_id(e['id'])} {values(e.get('attributes', {}))}".rstrip() for e in items]
    return joined(texts, " | ", width) or "(none)"
