"""Percepts in columns: a frame is a sequence of entities, made from entities or from arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pug_agent.errors import PugError
from pug_agent.frame import Frame
from pug_agent.knowledge import read_percepts
from pug_agent.memory import Entity

from .conftest import TABLE1


def test_a_frame_of_entities_gives_the_same_entities_back() -> None:
    percepts = read_percepts(TABLE1)
    frame = Frame.of(percepts)
    assert len(frame) == len(percepts)
    assert list(frame) == percepts  # same types, ids, attributes and veracities, in order
    assert frame[1] == percepts[1]


def test_a_frame_built_from_arrays() -> None:
    frame = Frame.build(
        {
            "robot": (["R1"], {"radius": [0.15]}),
            "object": (["O1", "O2"], {"distance": np.array([2.0, math.nan]), "type": ["obstacle", None]}),
        }
    )
    assert [e.key for e in frame] == [("robot", "R1"), ("object", "O1"), ("object", "O2")]
    assert frame[1].attrs == {"distance": 2.0, "type": "obstacle"}
    assert frame[2].attrs == {}  # NaN and None: no such attribute
    assert isinstance(frame[1].attrs["distance"], float)


@pytest.mark.parametrize(
    ("types", "message"),
    [
        ({"t": (["A", "A"], {})}, "an id is given twice"),
        ({"t": (["A"], {"x": [1.0, 2.0]})}, "2 values for 1 entities"),
        ({"t": (["A"], {"x": [math.inf]})}, "not finite"),
        ({"t": (["A"], {"x": [object()]})}, "not a number or a name"),
    ],
)
def test_a_bad_frame_is_refused_with_the_type_and_attribute(types, message: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(PugError, match=message):
        Frame.build(types)


def test_entities_are_checked_as_every_cycle_checks_them() -> None:
    with pytest.raises(PugError, match="not a finite number or a name"):
        Frame.of([Entity("t", "A", {"x": math.nan})])
    frame = Frame.of([Entity("t", "A", {"x": 3}), Entity("t", "A", {"x": 4})])  # whole numbers; the later one
    assert list(frame) == [Entity("t", "A", {"x": 4.0})]


def test_a_derived_frame_shares_ids_and_names() -> None:
    frame = Frame.of(read_percepts(TABLE1))
    moved = frame.with_numbers({("object", "distance"): np.array([1.0, 2.0, 3.0])})
    assert moved.vocab is frame.vocab and moved.tables["object"].ids is frame.tables["object"].ids
    assert [e.attrs["distance"] for e in moved if e.type == "object"] == [1.0, 2.0, 3.0]
    assert [e.attrs["distance"] for e in frame if e.type == "object"] != [1.0, 2.0, 3.0]
