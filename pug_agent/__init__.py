"""pug: PUG, a cognitive architecture for embodied agents.

The public API for programs that embed the agent::

    import pug_agent as pug

    kb = pug.load("my-domain/")                         # files or folders of .lisp knowledge
    percepts = pug.read_percepts("scene.percepts.lisp")  # or pug.Entity(...) values
    agent = pug.Agent(kb)
    result = agent.step(percepts, pug.parse_intentions("(move-to R1 O3) (turn-to R1 O3)"))
    result.beliefs, result.goals, result.intentions, result.controls, result.next_percepts
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

from pug_agent.cycle import Agent, CycleResult, Interpreter
from pug_agent.errors import ErrorList, LanguageError, PugError
from pug_agent.knowledge import KnowledgeBase, load, loads, parse_percepts, read_percepts
from pug_agent.memory import Entity
from pug_agent.motives import Ledger
from pug_agent.skills import Intention, parse_intentions

DISTRIBUTION = "pug-agent"  # the name on the package index; the command is `pug`
try:
    __version__ = _version(DISTRIBUTION)
except PackageNotFoundError:  # a source tree that was not installed
    __version__ = "0+unknown"

__all__ = [
    "Agent",
    "CycleResult",
    "Entity",
    "ErrorList",
    "Intention",
    "Interpreter",
    "KnowledgeBase",
    "LanguageError",
    "Ledger",
    "PugError",
    "load",
    "loads",
    "parse_intentions",
    "parse_percepts",
    "read_percepts",
]
