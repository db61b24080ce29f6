"""Every name an operator counts is declared in its ``counts``, and every name declared there is counted.

The guard: an operator's counts are shown to users by name in the run summary (``NAME=N``), and ``flow operators
NAME`` says what each means, from the operator's ``counts`` (:attr:`flowcore.Operator.counts`). A name counted but
not declared is a number no one can read; a name declared but no longer counted explains what never shows.

The names are read off the source (``ast``) of the operator's class and of the operator classes it derives from:
the string constant that each ``self.count(...)`` passes first. A first argument that is not a constant (an
f-string, a variable) must be in :data:`DYNAMIC`, which gives every value it can take; none of them is unbounded
(the f-strings range over the operator's input ports or two fields), so no ``counts`` entry is a pattern. Counters
of a controller that an operator forwards (:data:`CONTROLLERS`) are read off the controller class's source: the
keys of the dicts it assigns to ``self.counts``, and the names it indexes ``self.counts`` with. Names the runtime
counts for any operator (:data:`RUNTIME_COUNTS`) are not the operator's to declare.
"""

from __future__ import annotations

import ast
import importlib.util
import inspect
import textwrap
from pathlib import Path

import pytest

from flowcore import api, registry
from flowcore.operator import Operator

RUNTIME_COUNTS = set(api.RUNTIME_COUNTS)
"""Counted by the runtime, not the operator: ``restarts`` (flowcore/runtime/runner.py, ``on_error: restart``)."""

CONTROLLERS = {
    "JointPDOperator": ("operators.joint_pd", "JointPDController"),
    "SwivelControlOperator": ("operators.swivel.swivel_control", "SwivelController"),
    "MujocoOperator": ("operators.mujoco_sim", "ArmSimulator"),
}
"""Operator class -> (module, class) of the controller whose ``counts`` it forwards to its own counters."""

GUARDED_EVENTS = {"took_over", "returned", "dropped"}
"""What :meth:`operators.swivel.in_dcnn.guarded.GuardedHead.learn` returns besides None: ``INDCNN.event``."""

DIRECTIONS = {"harder", "easier", "same"}
"""What :attr:`operators.physio.fuzzy_adapt.Adaptation.direction` is."""


def _controller_counts(operator: type[Operator]) -> set[str]:
    module, name = CONTROLLERS[operator.__name__]
    return _counts_keys(_class_node(_module_tree(module), name))


DYNAMIC = {
    ("KalmanFusionOperator", "f'late_{port}'"): lambda cls: {f"late_{port}" for port in cls.inputs},
    # the field of the port: an angle's position, a velocity's velocity
    ("KalmanFusionOperator", "f'refused_{field}'"): lambda cls: {"refused_position", "refused_velocity"},
    ("CycleOperator", "f'refused_{port}'"): lambda cls: {f"refused_{port}" for port in cls.inputs},
    ("FuzzyAdaptOperator", "decision.direction"): lambda cls: DIRECTIONS,
    ("INDCNNOperator", "self.model.event"): lambda cls: GUARDED_EVENTS,
    # for what, total in self.model.strategy.counts.items()
    ("INDCNNOperator", "what"): lambda cls: _counts_keys(
        _class_node(_module_tree("operators.swivel.in_dcnn.query"), "QueryStrategy")
    ),
    ("SwivelControlOperator", "what"): _controller_counts,  # for what, total in self.controller.counts.items()
    ("MujocoOperator", "what"): _controller_counts,  # for what, total in self.sim.counts.items()
}
"""(operator class that makes the call, its first argument's source) -> the names it can count, of the
registered operator class."""


def _module_tree(module: str) -> ast.Module:
    """The parsed source of ``module``, not imported (a controller's module may import MuJoCo or Pinocchio)."""
    return ast.parse(Path(importlib.util.find_spec(module).origin).read_text())


def _class_node(tree: ast.Module, name: str) -> ast.ClassDef:
    return next(node for node in ast.walk(tree) if isinstance(node, ast.ClassDef) and node.name == name)


def _is_self_counts(node: ast.AST) -> bool:
    return (
        isinstance(node, ast.Attribute)
        and node.attr == "counts"
        and isinstance(node.value, ast.Name)
        and node.value.id == "self"
    )


def _counts_keys(node: ast.ClassDef) -> set[str]:
    """The names a controller class counts: the keys of ``self.counts = {...}`` and of ``self.counts["NAME"]``."""
    keys = set()
    for child in ast.walk(node):
        if isinstance(child, ast.Assign) and any(map(_is_self_counts, child.targets)):
            keys |= {key.value for key in child.value.keys if isinstance(key, ast.Constant)}
        if isinstance(child, ast.Subscript) and _is_self_counts(child.value) and isinstance(child.slice, ast.Constant):
            keys.add(child.slice.value)
    return keys


def _operator_classes(cls: type[Operator]) -> list[type[Operator]]:
    """``cls`` and the operator classes it derives from, not :class:`Operator` itself."""
    return [
        base for base in cls.__mro__ if isinstance(base, type) and issubclass(base, Operator) and base is not Operator
    ]


def _count_calls(cls: type[Operator]) -> list[tuple[str, ast.expr]]:
    """(class, first argument) of each ``self.count(...)`` in the source of ``cls``'s own body."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    return [
        (cls.__name__, node.args[0])
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and node.func.attr == "count"
        and isinstance(node.func.value, ast.Name)
        and node.func.value.id == "self"
        and node.args
    ]


def counted(cls: type[Operator]) -> set[str]:
    """Every name an operator of class ``cls`` can count: its literal ones, the values of its dynamic ones
    (:data:`DYNAMIC`), and its controller's (:data:`CONTROLLERS`)."""
    names = set()
    for base in _operator_classes(cls):
        for owner, argument in _count_calls(base):
            if isinstance(argument, ast.Constant) and isinstance(argument.value, str):
                names.add(argument.value)
                continue
            source = ast.unparse(argument)
            assert (owner, source) in DYNAMIC, (
                f"{owner} counts self.count({source}, ...), a name that is not a constant: add to DYNAMIC in "
                f"tests/test_counts.py every value it can take (and declare each in {cls.__name__}.counts)"
            )
            names |= DYNAMIC[owner, source](cls)
    if cls.__name__ in CONTROLLERS:
        names |= _controller_counts(cls)
    return names


OPERATORS = registry.names()


@pytest.mark.parametrize("name", OPERATORS)
def test_every_count_is_declared_and_every_declared_name_counted(name):
    cls = registry.resolve(name)
    names = counted(cls)
    undeclared = sorted(names - cls.counts.keys())
    assert not undeclared, (
        f"operator '{name}' ({cls.__module__}.{cls.__qualname__}) counts {undeclared} but its counts declares "
        f"no meaning for them: add each to {cls.__qualname__}.counts, for `flow operators {name}`"
    )
    stale = sorted(cls.counts.keys() - names)
    assert not stale, f"operator '{name}' declares {stale} in its counts but never counts them" + (
        " (the runtime counts those, for any operator)" if set(stale) & RUNTIME_COUNTS else ""
    )
    for count, meaning in cls.counts.items():
        assert isinstance(meaning, str) and meaning.strip(), f"operator '{name}': count {count!r} has no meaning"


def test_the_dynamic_names_and_controllers_are_still_there():
    """Each entry of DYNAMIC is a call some registered operator still makes, each controller still counts, and
    GUARDED_EVENTS and DIRECTIONS are still what their sources say: the table cannot go stale either."""
    calls = {
        (owner, ast.unparse(argument))
        for name in OPERATORS
        for base in _operator_classes(registry.resolve(name))
        for owner, argument in _count_calls(base)
    }
    assert not DYNAMIC.keys() - calls, f"DYNAMIC has entries no operator calls: {sorted(DYNAMIC.keys() - calls)}"
    for operator, (module, controller) in CONTROLLERS.items():
        assert _counts_keys(_class_node(_module_tree(module), controller)), f"{controller} counts nothing"
    guarded = _class_node(_module_tree("operators.swivel.in_dcnn.guarded"), "GuardedHead")
    strings = {node.value for node in ast.walk(guarded) if isinstance(node, ast.Constant)}
    assert GUARDED_EVENTS <= strings, f"GuardedHead no longer names {sorted(GUARDED_EVENTS - strings)}"
    direction = next(
        node
        for node in ast.walk(_class_node(_module_tree("operators.physio.fuzzy_adapt"), "Adaptation"))
        if isinstance(node, ast.FunctionDef) and node.name == "direction"
    )
    returned = {
        node.value
        for statement in ast.walk(direction)
        if isinstance(statement, ast.Return)
        for node in ast.walk(statement)
        if isinstance(node, ast.Constant) and isinstance(node.value, str)
    }
    assert returned == DIRECTIONS, f"Adaptation.direction is one of {sorted(returned)}, DIRECTIONS {sorted(DIRECTIONS)}"
