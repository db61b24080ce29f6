"""Operator types, found by name through the ``flowcore.operators`` entry points.

The project registers its own in pyproject.toml; ``pip install`` of any package
that declares entry points in that group makes its operators usable in YAML.
Nothing else resolves a ``type:``: YAML never names a Python path. Code that
embeds flowcore (a notebook, a test) may also :func:`register` a class by name.

A name that two distributions register (a package's ``map`` beside flowcore's) resolves to neither: which one
``importlib.metadata`` lists last would win, silently, so the name is refused, naming both distributions.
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
def _entry_points() -> dict[str, list[EntryPoint]]:
    """Name -> the entry points of that name, one per distribution and object (a distribution found twice on the
    path, as an editable install may be, counts once)."""
    found: dict[str, list[EntryPoint]] = {}
    for entry in entry_points(group=GROUP):
        same = found.setdefault(entry.name, [])
        if all(_origin(other) != _origin(entry) for other in same):
            same.append(entry)
    return found


def _origin(entry: EntryPoint) -> tuple[str, str]:
    """The distribution that declares ``entry``, and the object it names."""
    return (entry.dist.name if entry.dist else "?"), entry.value


def _distribution(entry: EntryPoint) -> str:
    """``entry``'s distribution, version and object, in words: ``flowcore 0.1.0 (operators.basic:MapOperator)``."""
    dist = entry.dist
    return f"{dist.name} {dist.version} ({entry.value})" if dist else entry.value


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
    entries = _entry_points().get(name)
    if not entries:
        raise UnknownOperator(
            f"unknown operator type '{name}'; {suggest(name)}; an operator of your own package is known once the "
            f'package, with its [project.entry-points."{GROUP}"], is installed in this environment (pip install -e '
            f"PACKAGE_FOLDER: docs/operators.md, 'Packaging and registering')"
        )
    if len(entries) > 1:
        raise UnknownOperator(
            f"operator type '{name}' is registered by {len(entries)} distributions: "
            f"{' and '.join(_distribution(entry) for entry in entries)}; one would silently take "
            f"the other's place, so neither is used: uninstall one, or have it register its "
            f'operator under another name (its [project.entry-points."{GROUP}"])'
        )
    entry = entries[0]
    try:
        cls = entry.load()
    except Exception as error:  # a broken third-party package must not look like a typo
        raise UnknownOperator(f"operator type '{name}' ({entry.value}) failed to load: {error!r}") from error
    if not (isinstance(cls, type) and issubclass(cls, Operator)):
        raise UnknownOperator(f"operator type '{name}' ({entry.value}) is not a flowcore Operator subclass")
    return cls
