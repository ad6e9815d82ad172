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

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from acetadesk.printing.slicing.cura_definitions import (
    DefinitionTree,
    Material,
    convert_value,
    literal_or_formula,
)
from acetadesk.printing.slicing.cura_formula import Formula, SettingsError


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
            out[key] = convert_value(kind, literal_or_formula(value))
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
