"""Cura's setting formulas, evaluated by a small interpreter over Python's ``ast`` (never ``eval``).

It accepts only arithmetic, comparisons, conditionals, a few pure functions and Cura's formula
functions; anything else is a `SettingsError`.
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Callable, Mapping
from typing import Any

from acetadesk.base.errors import PrintingError


class SettingsError(PrintingError):
    """A setting name, value or formula is not usable."""


_MATH_NAMES = {
    "sqrt",
    "ceil",
    "floor",
    "log",
    "log10",
    "log2",
    "exp",
    "tan",
    "sin",
    "cos",
    "atan",
    "atan2",
    "asin",
    "acos",
    "radians",
    "degrees",
    "fabs",
    "pi",
    "e",
    "inf",
    "isnan",
    "isinf",
    "hypot",
}
_BUILTINS: dict[str, Callable[..., Any]] = {
    "min": min,
    "max": max,
    "round": round,
    "int": int,
    "float": float,
    "str": str,
    "bool": bool,
    "len": len,
    "sum": sum,
    "any": any,
    "all": all,
    "abs": abs,
    "list": list,
    "sorted": sorted,
    "map": lambda f, *its: list(map(f, *its)),
}
_BINOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.FloorDiv: operator.floordiv,
    ast.Mod: operator.mod,
    ast.Pow: operator.pow,
}
_CMPOPS: dict[type, Callable[[Any, Any], bool]] = {
    ast.Eq: operator.eq,
    ast.NotEq: operator.ne,
    ast.Lt: operator.lt,
    ast.LtE: operator.le,
    ast.Gt: operator.gt,
    ast.GtE: operator.ge,
    ast.In: lambda a, b: a in b,
    ast.NotIn: lambda a, b: a not in b,
    ast.Is: operator.is_,
    ast.IsNot: operator.is_not,
}
_ALLOWED_NODES = (
    ast.Expression,
    ast.Constant,
    ast.Name,
    ast.Load,
    ast.Store,
    ast.Attribute,
    ast.Call,
    ast.BinOp,
    ast.UnaryOp,
    ast.BoolOp,
    ast.Compare,
    ast.IfExp,
    ast.List,
    ast.Tuple,
    ast.Subscript,
    ast.Slice,
    ast.GeneratorExp,
    ast.ListComp,
    ast.comprehension,
    ast.And,
    ast.Or,
    ast.Not,
    ast.USub,
    ast.UAdd,
    *_BINOPS,
    *_CMPOPS,
)
_MAX_POWER = 1000
_MAX_SEQUENCE = 10_000


class _MathModule:
    """Stands for ``math`` inside a formula; only whitelisted attributes are reachable."""


_MATH = _MathModule()


class Formula:
    """One of Cura's setting formulas, parsed once and evaluated safely against any lookup."""

    def __init__(self, source: str) -> None:
        self.source = source
        try:
            self._tree = ast.parse(source.strip(), mode="eval")
        except SyntaxError as exc:
            raise SettingsError(f"formula {source!r} is not valid: {exc.msg}") from exc
        for node in ast.walk(self._tree):
            if not isinstance(node, _ALLOWED_NODES):
                raise SettingsError(
                    f"formula {source!r} uses {type(node).__name__}, which settings may not use"
                )
            if isinstance(node, ast.Name) and node.id.startswith("_"):
                raise SettingsError(f"formula {source!r} uses a private name")
            if isinstance(node, ast.Attribute) and (
                not isinstance(node.value, ast.Name)
                or node.value.id != "math"
                or node.attr not in _MATH_NAMES
            ):
                raise SettingsError(f"formula {source!r} uses {ast.unparse(node)}, which is not allowed")
            if isinstance(node, ast.Call) and node.keywords:
                raise SettingsError(f"formula {source!r} passes keyword arguments")
            if isinstance(node, ast.comprehension) and node.is_async:
                raise SettingsError(f"formula {source!r} is asynchronous")

    def __repr__(self) -> str:
        return f"Formula({self.source!r})"

    def evaluate(self, lookup: Callable[[str], Any], functions: Mapping[str, Callable[..., Any]]) -> Any:
        """The formula's value; names are functions, ``math`` or settings given by ``lookup``."""
        return _Interpreter(lookup, functions).run(self._tree.body, {})


class _Interpreter:
    def __init__(self, lookup: Callable[[str], Any], functions: Mapping[str, Callable[..., Any]]):
        self.lookup = lookup
        self.functions = functions

    def run(self, node: ast.AST, scope: dict[str, Any]) -> Any:
        if isinstance(node, ast.Constant):
            if not isinstance(node.value, str | int | float | bool | type(None)):
                raise SettingsError(f"constant {node.value!r} is not allowed")
            return node.value
        if isinstance(node, ast.Name):
            name = node.id
            if name in scope:
                return scope[name]
            if name == "math":
                return _MATH
            if name in self.functions:
                return self.functions[name]
            if name in _BUILTINS:
                return _BUILTINS[name]
            return self.lookup(name)
        if isinstance(node, ast.Attribute):
            return getattr(math, node.attr)
        if isinstance(node, ast.Call):
            func = self.run(node.func, scope)
            allowed = (*self.functions.values(), *_BUILTINS.values())
            is_math = isinstance(node.func, ast.Attribute)
            if not is_math and not any(func is f for f in allowed):
                raise SettingsError(f"{ast.unparse(node.func)} cannot be called in a setting formula")
            if any(isinstance(a, ast.Starred) for a in node.args):
                raise SettingsError("starred arguments are not allowed in a setting formula")
            return func(*[self.run(a, scope) for a in node.args])
        if isinstance(node, ast.BinOp):
            left, right = self.run(node.left, scope), self.run(node.right, scope)
            if isinstance(node.op, ast.Pow) and isinstance(right, int | float) and abs(right) > _MAX_POWER:
                raise SettingsError("exponent too large in a setting formula")
            if (
                isinstance(node.op, ast.Mult)
                and isinstance(left, str | list | tuple)
                and right > _MAX_SEQUENCE
            ):
                raise SettingsError("sequence too long in a setting formula")
            return _BINOPS[type(node.op)](left, right)
        if isinstance(node, ast.UnaryOp):
            value = self.run(node.operand, scope)
            if isinstance(node.op, ast.Not):
                return not value
            return -value if isinstance(node.op, ast.USub) else +value
        if isinstance(node, ast.BoolOp):
            is_and = isinstance(node.op, ast.And)
            last: Any = None
            for operand in node.values:
                last = self.run(operand, scope)
                if (not last) if is_and else last:
                    return last
            return last
        if isinstance(node, ast.Compare):
            left = self.run(node.left, scope)
            for op, comparator in zip(node.ops, node.comparators, strict=True):
                right = self.run(comparator, scope)
                if not _CMPOPS[type(op)](left, right):
                    return False
                left = right
            return True
        if isinstance(node, ast.IfExp):
            return self.run(node.body if self.run(node.test, scope) else node.orelse, scope)
        if isinstance(node, ast.List):
            return [self.run(e, scope) for e in node.elts]
        if isinstance(node, ast.Tuple):
            return tuple(self.run(e, scope) for e in node.elts)
        if isinstance(node, ast.Subscript):
            container = self.run(node.value, scope)
            if isinstance(node.slice, ast.Slice):
                parts = [
                    self.run(p, scope) if p is not None else None
                    for p in (node.slice.lower, node.slice.upper, node.slice.step)
                ]
                return container[slice(*parts)]
            return container[self.run(node.slice, scope)]
        if isinstance(node, ast.GeneratorExp | ast.ListComp):
            gen = node.generators[0]
            if len(node.generators) != 1 or not isinstance(gen.target, ast.Name):
                raise SettingsError("only simple comprehensions are allowed in a setting formula")
            var = gen.target.id
            out = []
            for item in self.run(gen.iter, scope):
                inner = {**scope, var: item}
                if all(self.run(cond, inner) for cond in gen.ifs):
                    out.append(self.run(node.elt, inner))
            return out
        raise SettingsError(f"{type(node).__name__} is not allowed in a setting formula")
