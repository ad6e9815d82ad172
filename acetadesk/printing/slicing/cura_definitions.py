"""Cura's definition files (``*.def.json``) and instance containers (``*.inst.cfg``, ``*.xml.fdm_material``).

`DefinitionTree` flattens a definition's inheritance chain (fdmprinter <- ultimaker <- ultimaker2 <-
ultimaker2_plus, fdmextruder <- ultimaker2_plus_extruder_0) with the overrides applied;
`read_inst_cfg` reads user values, quality and nozzle variants, `read_material` a material's
settings for one printer and nozzle.
"""

from __future__ import annotations

import ast
import configparser
import json
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from acetadesk.printing.slicing.cura_formula import Formula, SettingsError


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
            "definitions with `python -m acetadesk.printing.slicing.cura_resources --install --force`"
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
    return {k: literal_or_formula(v) for k, v in parser.items("values")}


def literal_or_formula(value: Any) -> Any:
    """A setting value from a container: a formula where it is one (``=...``), else the literal."""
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
