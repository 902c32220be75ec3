"""One error hierarchy: every error class the package defines is a :class:`PugError`."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import pug_agent
import pug_sim
from pug_agent.errors import InternalError, PugError
from pug_agent.transport.codec import MessageError
from pug_agent.transport.protected import UnprotectedError


def defined_errors() -> list[type[BaseException]]:
    out = []
    for package in (pug_agent, pug_sim):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            module = importlib.import_module(info.name)
            for _, cls in inspect.getmembers(module, inspect.isclass):
                if issubclass(cls, BaseException) and cls.__module__ == info.name:
                    out.append(cls)
    return out


def test_every_error_class_is_a_pug_error() -> None:
    found = defined_errors()
    assert len(found) >= 10
    outside = sorted(f"{c.__module__}.{c.__qualname__}" for c in found if not issubclass(c, PugError))
    assert outside == [], outside


def test_value_errors_stay_value_errors_and_say_their_message_alone() -> None:
    assert issubclass(MessageError, ValueError) and issubclass(UnprotectedError, ValueError)
    assert str(MessageError("seq: expected an integer", "type")) == "seq: expected an integer"
    assert str(UnprotectedError("protected mode: ...")) == "protected mode: ..."


def test_an_internal_error_is_a_bug_not_bad_input(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from pug_agent import cli

    def broken(args: object) -> int:
        raise InternalError("the cycle lost its beliefs")

    monkeypatch.setattr(cli, "cmd_check", broken)
    assert cli.main(["check", "x"]) == 1  # not 2: the input was fine
    assert "internal error (a bug of pug): the cycle lost its beliefs" in capsys.readouterr().err
