"""Cura's settings, resolved the way Cura resolves them, down to the leaf values CuraEngine reads.

CuraEngine's command line never evaluates the formulas (``"value"``) of the definition files: it takes
each setting's ``default_value`` and whatever ``-s`` gives it. Setting ``infill_sparse_density=100``
therefore changes nothing, because the engine reads ``infill_line_distance``, whose formula in
fdmprinter.def.json derives it from the density. Cura's front end evaluates all formulas through its
stacks of containers and sends the engine every resulting value; this module does the same:

- `DefinitionTree` flattens a definition's inheritance chain (fdmprinter <- ultimaker <- ultimaker2 <-
  ultimaker2_plus, fdmextruder <- ultimaker2_plus_extruder_0) with the overrides applied;
- `Formula` evaluates Cura's setting formulas with a small interpreter over Python's ``ast`` that
  accepts only arithmetic, comparisons, conditionals, a few pure functions and Cura's formula
  functions (never ``eval``);
- `SettingResolver` stacks user values over quality, material, nozzle variant and definition, with
  Cura's rules for ``settable_per_extruder``, ``limit_to_extruder`` and ``resolve`` (single extruder),
  and produces `ResolvedSettings`: one value for every setting, globally and for extruder 0.
"""

from __future__ import annotations

import ast
import configparser
import json
import math
import operator
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from acetadesk.base.errors import PrintingError


class SettingsError(PrintingError):
    """A setting name, value or formula is not usable."""


# ----------------------------------------------------------------------------------------------
# Formula evaluation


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


# ----------------------------------------------------------------------------------------------
# Definitions


def _to_bool(value: Any) -> bool:
    if isinstance(value, str):
        return value.strip().lower() in ("true", "yes", "on", "1")
    return bool(value)


def convert_value(setting_type: str, value: Any) -> Any:
    """A literal (from JSON, an .inst.cfg or the command line) as the setting's type."""
    if isinstance(value, Formula):
        return value
    try:
        if setting_type == "float":
            return float(value)
        if setting_type == "int":
            return int(float(value)) if isinstance(value, str) else int(value)
        if setting_type == "bool":
            return _to_bool(value)
        if setting_type in ("polygon", "polygons", "[int]") and isinstance(value, str):
            return ast.literal_eval(value) if value.strip() else []
    except (ValueError, SyntaxError) as exc:
        raise SettingsError(f"{value!r} is not a valid {setting_type}") from exc
    if setting_type in ("str", "enum", "extruder", "optional_extruder") and not isinstance(value, str):
        return str(value)
    return value


# Properties whose string values are formulas (Uranium's DefinitionPropertyType.Function).
_FUNCTION_PROPERTIES = {
    "value",
    "resolve",
    "limit_to_extruder",
    "enabled",
    "minimum_value",
    "maximum_value",
    "minimum_value_warning",
    "maximum_value_warning",
}
# Uranium's defaults for properties a setting may omit.
_PROPERTY_DEFAULTS = {
    "settable_per_extruder": True,
    "settable_per_mesh": True,
    "settable_per_meshgroup": True,
    "settable_globally": True,
}


@dataclass
class SettingDefinition:
    """One setting of a flattened definition: its merged properties and its place in the tree."""

    key: str
    properties: dict[str, Any]
    parent: str | None = None
    children: list[str] = field(default_factory=list)

    @property
    def type(self) -> str:
        """Cura's type name: float, int, bool, enum, str, polygon(s), [int], (optional_)extruder."""
        return str(self.properties.get("type", "str"))

    @property
    def is_leaf(self) -> bool:
        """True when no other setting derives from this one (what the engine's loader reads)."""
        return not self.children

    def get(self, name: str) -> Any:
        """A property (Function-typed ones as `Formula`), or Uranium's default, or None."""
        if name == "value" and "value" not in self.properties:
            name = "default_value"
        if name not in self.properties:
            return _PROPERTY_DEFAULTS.get(name)
        value = self.properties[name]
        if name in _FUNCTION_PROPERTIES and isinstance(value, str):
            return _formula(value)
        if name == "default_value":
            return convert_value(self.type, value)
        return value


@lru_cache(maxsize=8192)
def _formula(source: str) -> Formula:
    return Formula(source)


class DefinitionTree:
    """A machine or extruder definition with its inheritance chain flattened."""

    def __init__(self, definition_id: str, resources: Path) -> None:
        self.id = definition_id
        self.resources = resources
        self.settings: dict[str, SettingDefinition] = {}
        self.metadata: dict[str, Any] = {}
        self.name = definition_id
        self.chain: list[str] = []
        self._load(definition_id, set())

    def _find(self, definition_id: str) -> Path:
        for folder in ("definitions", "extruders"):
            path = self.resources / folder / f"{definition_id}.def.json"
            if path.is_file():
                return path
        raise SettingsError(
            f"Cura definition {definition_id!r} is not in {self.resources}; reinstall Cura's "
            "definitions with `python -m acetadesk.printing.cura_resources --install --force`"
        )

    def _load(self, definition_id: str, seen: set[str]) -> None:
        if definition_id in seen:
            raise SettingsError(f"definition {definition_id!r} inherits from itself")
        seen.add(definition_id)
        path = self._find(definition_id)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise SettingsError(f"cannot read {path}: {exc}") from exc
        parent = doc.get("inherits")
        if parent:
            self._load(parent, seen)
        self.chain.append(definition_id)
        self.name = doc.get("name", self.name)
        self.metadata.update(doc.get("metadata", {}))
        self._add_tree(doc.get("settings", {}), None)
        for key, props in doc.get("overrides", {}).items():
            if key in self.settings:
                self.settings[key].properties.update(props)
            else:  # an override may introduce a setting of its own
                self.settings[key] = SettingDefinition(key, dict(props))

    def _add_tree(self, tree: Mapping[str, Any], parent: str | None) -> None:
        for key, props in tree.items():
            own = {k: v for k, v in props.items() if k != "children"}
            if key in self.settings:
                self.settings[key].properties.update(own)
            else:
                self.settings[key] = SettingDefinition(key, own, parent)
                if parent:
                    self.settings[parent].children.append(key)
            self._add_tree(props.get("children", {}), key)

    def __contains__(self, key: str) -> bool:
        return key in self.settings

    def get(self, key: str, name: str) -> Any:
        """Property ``name`` of setting ``key``, or None when this tree does not define it."""
        setting = self.settings.get(key)
        return None if setting is None else setting.get(name)

    def value_keys(self) -> list[str]:
        """Every setting that holds a value (all but the categories), in definition order."""
        return [k for k, s in self.settings.items() if s.type != "category"]


# ----------------------------------------------------------------------------------------------
# Instance containers: user values, quality, nozzle variant, material


class _CaseSensitiveParser(configparser.ConfigParser):
    """A ConfigParser that keeps keys as written (Cura's setting keys are case-sensitive)."""

    def optionxform(self, optionstr: str) -> str:
        return optionstr


def read_inst_cfg(path: Path) -> dict[str, Any]:
    """The ``[values]`` of a Cura ``.inst.cfg``; ``=...`` values become formulas."""
    parser = _CaseSensitiveParser(interpolation=None)
    try:
        parser.read(path, encoding="utf-8")
    except (OSError, configparser.Error) as exc:
        raise SettingsError(f"cannot read {path}: {exc}") from exc
    if not parser.has_section("values"):
        return {}
    return {k: _literal_or_formula(v) for k, v in parser.items("values")}


def _literal_or_formula(value: Any) -> Any:
    if isinstance(value, str) and value.startswith("="):
        return _formula(value[1:])
    return value


# Cura's XmlMaterialProfile map from material XML keys to setting keys (Cura 4.13).
MATERIAL_SETTING_MAP = {
    "print temperature": "default_material_print_temperature",
    "heated bed temperature": "default_material_bed_temperature",
    "standby temperature": "material_standby_temperature",
    "processing temperature graph": "material_flow_temp_graph",
    "print cooling": "cool_fan_speed",
    "retraction amount": "retraction_amount",
    "retraction speed": "retraction_speed",
    "adhesion tendency": "material_adhesion_tendency",
    "surface energy": "material_surface_energy",
    "build volume temperature": "build_volume_temperature",
    "anti ooze retract position": "material_anti_ooze_retracted_position",
    "anti ooze retract speed": "material_anti_ooze_retraction_speed",
    "break preparation position": "material_break_preparation_retracted_position",
    "break preparation speed": "material_break_preparation_speed",
    "break preparation temperature": "material_break_preparation_temperature",
    "break position": "material_break_retracted_position",
    "flush purge speed": "material_flush_purge_speed",
    "flush purge length": "material_flush_purge_length",
    "end of filament purge speed": "material_end_of_filament_purge_speed",
    "end of filament purge length": "material_end_of_filament_purge_length",
    "maximum park duration": "material_maximum_park_duration",
    "no load move factor": "material_no_load_move_factor",
    "break speed": "material_break_speed",
    "break temperature": "material_break_temperature",
}
_NS = {"m": "http://www.ultimaker.com/material"}


@dataclass
class Material:
    """A material profile: its settings for one machine and nozzle, and its physical properties."""

    name: str
    settings: dict[str, Any]
    density_g_cm3: float
    diameter_mm: float


def read_material(path: Path, product: str, nozzle: str) -> Material:
    """Settings of an ``.fdm_material`` for one machine (``product``) and hotend (``nozzle``)."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise SettingsError(f"cannot read material {path}: {exc}") from exc

    def collect(element: ET.Element | None, into: dict[str, Any]) -> None:
        if element is None:
            return
        for setting in element.findall("m:setting", _NS):
            key = MATERIAL_SETTING_MAP.get(setting.get("key", ""))
            if not key:
                continue
            if key == "material_flow_temp_graph":
                points = [
                    [float(p.get("flow", 0)), float(p.get("temperature", 0))]
                    for p in setting.findall("m:point", _NS)
                ]
                into[key] = json.dumps(points)
            else:
                into[key] = (setting.text or "").strip()

    values: dict[str, Any] = {}
    settings = root.find("m:settings", _NS)
    collect(settings, values)
    if settings is not None:
        for machine in settings.findall("m:machine", _NS):
            products = {m.get("product") for m in machine.findall("m:machine_identifier", _NS)}
            if product not in products:
                continue
            collect(machine, values)
            for hotend in machine.findall("m:hotend", _NS):
                if hotend.get("id") == nozzle:
                    collect(hotend, values)
    props = root.find("m:properties", _NS)
    density = float(props.findtext("m:density", "1.24", _NS)) if props is not None else 1.24
    diameter = float(props.findtext("m:diameter", "2.85", _NS)) if props is not None else 2.85
    values.setdefault("material_diameter", diameter)
    name = root.findtext("m:metadata/m:name/m:material", path.stem, _NS)
    return Material(name=name, settings=values, density_g_cm3=density, diameter_mm=diameter)


# ----------------------------------------------------------------------------------------------
# Stacks


class _Stack:
    """A Cura container stack: instance containers (top first) over a definition, then ``next``."""

    def __init__(
        self,
        name: str,
        containers: list[dict[str, Any]],
        definition: DefinitionTree,
        next_stack: _Stack | None = None,
    ) -> None:
        self.name = name
        self.containers = containers
        self.definition = definition
        self.next = next_stack

    def raw(self, key: str, prop: str) -> Any:
        """Cura's getRawProperty: first container that has it, then the definition, then next."""
        if prop == "value":
            for container in self.containers:
                if key in container:
                    return container[key]
        value = self.definition.get(key, prop)
        if value is not None:
            return value
        return self.next.raw(key, prop) if self.next is not None else None


@dataclass
class ResolvedSettings:
    """Every setting's value as Cura would send it: for the whole print and for extruder 0."""

    global_values: dict[str, Any]
    extruder_values: dict[str, Any]
    definition: DefinitionTree
    extruder_definition: DefinitionTree
    material: Material | None = None

    def __getitem__(self, key: str) -> Any:
        """The value the engine uses for a mesh on extruder 0 (extruder first, then global)."""
        if key in self.extruder_values:
            return self.extruder_values[key]
        return self.global_values[key]

    def leaf_keys(self) -> list[str]:
        """The keys CuraEngine's JSON loader reads (settings without children)."""
        return [k for k in self.definition.value_keys() if self.definition.settings[k].is_leaf]


def engine_string(value: Any) -> str:
    """A value as Cura's front end hands it to CuraEngine (``str(value)``)."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return repr(value)
    return str(value)


class SettingResolver:
    """Evaluates a machine's settings for one extruder, Cura's way (GlobalStack + ExtruderStack).

    ``global_containers`` and ``extruder_containers`` are lists of {key: literal or Formula}, top
    first (user, quality, material, variant). Literals are converted to the setting's type here.
    """

    def __init__(
        self,
        definition: DefinitionTree,
        extruder_definition: DefinitionTree,
        global_containers: list[dict[str, Any]],
        extruder_containers: list[dict[str, Any]],
        material: Material | None = None,
    ) -> None:
        self.definition = definition
        self.extruder_definition = extruder_definition
        self.material = material
        self.global_stack = _Stack("global", [self._typed(c) for c in global_containers], definition)
        self.extruder_stack = _Stack(
            "extruder",
            [self._typed(c) for c in extruder_containers],
            extruder_definition,
            self.global_stack,
        )
        self._cache: dict[tuple[str, str, str], Any] = {}
        self._evaluating: set[tuple[str, str, str]] = set()
        self._resolving: set[str] = set()
        self._functions: dict[str, Callable[..., Any]] = {
            "extruderValue": self._extruder_value,
            "extruderValues": self._extruder_values,
            "resolveOrValue": lambda key: self.get(self.global_stack, key),
            "defaultExtruderPosition": lambda: "0",
            "anyExtruderWithMaterial": lambda key: "0",
            "anyExtruderNrWithOrDefault": lambda key: "0",
            "valueFromContainer": self._unsupported("valueFromContainer"),
            "extruderValueFromContainer": self._unsupported("extruderValueFromContainer"),
        }

    @staticmethod
    def _unsupported(name: str) -> Callable[..., Any]:
        def fail(*_args: Any) -> Any:
            raise SettingsError(f"{name}() in a profile is not supported; set the value directly")

        return fail

    def _setting_type(self, key: str) -> str | None:
        for tree in (self.extruder_definition, self.definition):
            if key in tree.settings:
                return tree.settings[key].type
        return None

    def _typed(self, container: Mapping[str, Any]) -> dict[str, Any]:
        out = {}
        for key, value in container.items():
            kind = self._setting_type(key)
            if kind is None:
                raise SettingsError(unknown_setting_message(key, self.definition))
            out[key] = convert_value(kind, _literal_or_formula(value))
        return out

    # Cura's formula functions ----------------------------------------------------------------
    def _extruder_value(self, position: Any, key: str) -> Any:
        # Single extruder: every position is extruder 0 (Cura falls back to 0 the same way).
        value = self.extruder_stack.raw(key, "value")
        return self._evaluate(self.extruder_stack, key, "value", value)

    def _extruder_values(self, key: str) -> list[Any]:
        value = self.extruder_stack.raw(key, "value")
        if value is None:
            return [self.get(self.global_stack, key)]
        return [self._evaluate(self.extruder_stack, key, "value", value)]

    # Evaluation --------------------------------------------------------------------------------
    def _evaluate(self, stack: _Stack, key: str, prop: str, value: Any) -> Any:
        if not isinstance(value, Formula):
            return value
        marker = (stack.name, key, f"{prop}:{value.source}")
        if marker in self._cache:
            return self._cache[marker]
        if marker in self._evaluating:
            raise SettingsError(f"setting {key!r} depends on itself ({value.source})")
        self._evaluating.add(marker)
        try:
            result = value.evaluate(lambda name: self._lookup(stack, name, key), self._functions)
        except SettingsError:
            raise
        except Exception as exc:  # a formula error names the setting, not a traceback
            raise SettingsError(f"cannot evaluate {key!r} = {value.source}: {exc}") from exc
        finally:
            self._evaluating.discard(marker)
        self._cache[marker] = result
        return result

    def _lookup(self, stack: _Stack, name: str, within: str) -> Any:
        if self._setting_type(name) is None:
            raise SettingsError(f"formula of {within!r} names {name!r}, which is no setting")
        return self.get(stack, name)

    def _property(self, stack: _Stack, key: str, prop: str) -> Any:
        return self._evaluate(stack, key, prop, stack.raw(key, prop))

    def get(self, stack: _Stack, key: str) -> Any:
        """Cura's getProperty(key, "value") on the global or the extruder stack."""
        if stack is self.extruder_stack:
            if not self._property(stack, key, "settable_per_extruder"):
                return self.get(self.global_stack, key)
            # limit_to_extruder can only name extruder 0 here, which is this stack.
            return self._property(stack, key, "value")
        # Global stack: "resolve" first (unless the user set the value: the top container is the
        # user's), then limit_to_extruder.
        user = self.global_stack.containers[0] if self.global_stack.containers else {}
        if self.definition.get(key, "resolve") is not None and key not in self._resolving and key not in user:
            self._resolving.add(key)
            try:
                resolved = self._property(stack, key, "resolve")
            finally:
                self._resolving.discard(key)
            if resolved is not None:
                return resolved
        limit = self._property(stack, key, "limit_to_extruder")
        if limit == -1:
            limit = "0"
        if limit is not None and str(limit) == "0" and self._property(stack, key, "settable_per_extruder"):
            return self.get(self.extruder_stack, key)
        return self._property(stack, key, "value")

    def resolve(self) -> ResolvedSettings:
        """Evaluate every setting for the whole print and for extruder 0."""
        keys = self.definition.value_keys()
        extruder_keys = keys + [k for k in self.extruder_definition.value_keys() if k not in keys]
        global_values = {k: self.get(self.global_stack, k) for k in keys}
        extruder_values = {k: self.get(self.extruder_stack, k) for k in extruder_keys}
        return ResolvedSettings(
            global_values, extruder_values, self.definition, self.extruder_definition, self.material
        )


def unknown_setting_message(key: str, definition: DefinitionTree) -> str:
    """Say that a key is not a Cura setting, suggesting the closest names."""
    import difflib

    close = difflib.get_close_matches(key, definition.settings.keys(), n=3, cutoff=0.6)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    return f"{key!r} is not a Cura setting of {definition.name}{hint}"


_TOKEN = re.compile(r"\{(\w+)(,\s*\w+)?\}")


def expand_gcode_tokens(template: str, values: Mapping[str, Any]) -> str:
    """Replace ``{setting}`` and ``{setting, extruder}`` in start/end G-code, as Cura's front end does."""

    def replace(match: re.Match[str]) -> str:
        key = match.group(1)
        return engine_string(values[key]) if key in values else match.group(0)

    return _TOKEN.sub(replace, template)
