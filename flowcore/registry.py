"""Operator types, found by name through the ``flowcore.operators`` entry points.

The project registers its own in pyproject.toml; ``pip install`` of any package
that declares entry points in that group makes its operators usable in YAML.
Nothing else resolves a ``type:``: YAML never names a Python path. Code that
embeds flowcore (a notebook, a test) may also :func:`register` a class by name.
"""

from __future__ import annotations

import difflib
from functools import cache
from importlib.metadata import EntryPoint, entry_points

from flowcore.operator import Operator

GROUP = "flowcore.operators"


class UnknownOperator(LookupError):
    """No operator of that name is registered (or it failed to load)."""


_registered: dict[str, type[Operator]] = {}


@cache
def _entry_points() -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def names() -> list[str]:
    return sorted(_entry_points().keys() | _registered.keys())


def register(name: str, cls: type[Operator]) -> None:
    """Make ``cls`` usable as ``type: name`` in this process."""
    if not (isinstance(cls, type) and issubclass(cls, Operator)):
        raise TypeError(f"{cls!r} is not a flowcore Operator subclass")
    _registered[name] = cls


def suggest(name: str) -> str:
    """A 'did you mean' hint for a mistyped operator type."""
    close = difflib.get_close_matches(name, names(), n=1)
    hint = f"did you mean '{close[0]}'? " if close else ""
    return f"{hint}known operators: {', '.join(names())} (`flow operators` lists them)"


def resolve(name: str) -> type[Operator]:
    """The operator class registered as ``name``."""
    if name in _registered:
        return _registered[name]
    return _load_entry_point(name)


@cache
def _load_entry_point(name: str) -> type[Operator]:
    entry = _entry_points().get(name)
    if entry is None:
        raise UnknownOperator(f"unknown operator type '{name}'; {suggest(name)}")
    try:
        cls = entry.load()
    except Exception as error:  # a broken third-party package must not look like a typo
        raise UnknownOperator(f"operator type '{name}' ({entry.value}) failed to load: {error!r}") from error
    if not (isinstance(cls, type) and issubclass(cls, Operator)):
        raise UnknownOperator(f"operator type '{name}' ({entry.value}) is not a flowcore Operator subclass")
    return cls
