"""Printer profiles: data files in ``resources/printers/``, user-editable copies in the settings folder.

A profile names the Cura definition, nozzle variant, quality and material it builds on, the build
volume, the filament (diameter, density, price) and the user-level Cura settings that go on top
(the paper's settings for the Ultimaker 2+). `PrinterProfile.resolve` turns it into every leaf
setting CuraEngine reads. Profiles and the printing preferences are loaded and validated here only.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from acetadesk.base.errors import PrintingError
from acetadesk.base.paths import resources_dir, user_config_dir
from acetadesk.printing.slicing.cura_definitions import (
    DefinitionTree,
    Material,
    convert_value,
    read_inst_cfg,
    read_material,
)
from acetadesk.printing.slicing.cura_formula import SettingsError
from acetadesk.printing.slicing.cura_resolver import (
    ResolvedSettings,
    SettingResolver,
    expand_gcode_tokens,
    unknown_setting_message,
)
from acetadesk.printing.slicing.cura_resources import ensure_cura_resources

log = logging.getLogger(__name__)

DEFAULT_PROFILE_ID = "ultimaker2_plus_paper"
PROFILE_SCHEMA = 1

FLAVORS = {"marlin": "RepRap (Marlin/Sprinter)", "ultigcode": "UltiGCode"}
"""Our flavour names -> Cura's ``machine_gcode_flavor``. Marlin for USB (heats itself), UltiGCode for SD."""


class ProfileError(PrintingError):
    """A printer profile file is missing, unreadable or invalid."""


@dataclass(frozen=True)
class MaterialInfo:
    """The filament: what the estimate needs to turn millimetres into grams and money."""

    name: str = "PLA"
    diameter_mm: float = 2.85
    density_g_cm3: float = 1.24
    price_per_kg: float = 30.0
    currency: str = "EUR"


@dataclass(frozen=True)
class CuraBase:
    """Which of Cura's files a profile builds on (paths relative to Cura's resources folder)."""

    definition: str
    variant: str | None = None
    quality: str | None = None
    global_quality: str | None = None
    material: str | None = None
    machine_product: str = ""
    nozzle: str = ""
    extruder: str | None = None


@dataclass(frozen=True)
class PrinterProfile:
    """One printer with its slicing settings."""

    id: str
    name: str
    cura: CuraBase
    build_volume_mm: tuple[float, float, float]
    material: MaterialInfo = field(default_factory=MaterialInfo)
    baudrate: int = 250000
    flavor: str = "marlin"
    settings: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""
    source: str = ""

    def with_settings(self, overrides: Mapping[str, Any]) -> PrinterProfile:
        """A copy with more user-level settings on top."""
        return replace(self, settings={**self.settings, **overrides})

    def to_json(self) -> dict[str, Any]:
        """The profile as its data file holds it."""
        return {
            "schema": PROFILE_SCHEMA,
            "id": self.id,
            "name": self.name,
            "description": self.description,
            "cura": {k: v for k, v in asdict(self.cura).items() if v not in (None, "")},
            "build_volume_mm": list(self.build_volume_mm),
            "material": asdict(self.material),
            "connection": {"baudrate": self.baudrate},
            "flavor": self.flavor,
            "settings": dict(self.settings),
        }

    def resolve(
        self,
        overrides: Mapping[str, Any] | None = None,
        flavor: str | None = None,
        resources: Path | None = None,
    ) -> ResolvedSettings:
        """Every setting CuraEngine reads, with this profile's and ``overrides``' values applied."""
        return resolve_profile(self, overrides or {}, flavor, resources)


def _profile_from_json(doc: Mapping[str, Any], source: str) -> PrinterProfile:
    def need(mapping: Mapping[str, Any], key: str, kind: type | tuple[type, ...]) -> Any:
        if key not in mapping:
            raise ProfileError(f"printer profile {source} lacks {key!r}")
        value = mapping[key]
        if not isinstance(value, kind):
            raise ProfileError(f"printer profile {source}: {key!r} has the wrong type")
        return value

    if doc.get("schema", PROFILE_SCHEMA) != PROFILE_SCHEMA:
        raise ProfileError(
            f"printer profile {source} has schema {doc.get('schema')}; "
            f"this version reads schema {PROFILE_SCHEMA}"
        )
    cura = need(doc, "cura", dict)
    known_cura = set(CuraBase.__dataclass_fields__)
    unknown = set(cura) - known_cura
    if unknown:
        raise ProfileError(f"printer profile {source}: unknown cura entries {sorted(unknown)}")
    need(cura, "definition", str)
    volume = need(doc, "build_volume_mm", list)
    if len(volume) != 3 or not all(isinstance(v, int | float) and v > 0 for v in volume):
        raise ProfileError(f"printer profile {source}: build_volume_mm must be three positive numbers")
    material = doc.get("material", {})
    known_mat = set(MaterialInfo.__dataclass_fields__)
    if set(material) - known_mat:
        raise ProfileError(
            f"printer profile {source}: unknown material entries {sorted(set(material) - known_mat)}"
        )
    flavor = str(doc.get("flavor", "marlin")).lower()
    if flavor not in FLAVORS:
        raise ProfileError(f"printer profile {source}: flavor must be one of {sorted(FLAVORS)}")
    settings = doc.get("settings", {})
    if not isinstance(settings, dict):
        raise ProfileError(f"printer profile {source}: settings must be an object")
    mat = MaterialInfo(**material)
    if mat.diameter_mm <= 0 or mat.density_g_cm3 <= 0 or mat.price_per_kg < 0:
        raise ProfileError(f"printer profile {source}: material diameter, density and price must be positive")
    return PrinterProfile(
        id=need(doc, "id", str),
        name=need(doc, "name", str),
        cura=CuraBase(**cura),
        build_volume_mm=(float(volume[0]), float(volume[1]), float(volume[2])),
        material=mat,
        baudrate=int(doc.get("connection", {}).get("baudrate", 250000)),
        flavor=flavor,
        settings=settings,
        description=str(doc.get("description", "")),
        source=source,
    )


def bundled_profiles_dir() -> Path:
    """The read-only profiles shipped with the program."""
    return resources_dir() / "printers"


def user_profiles_dir() -> Path:
    """The user's editable profiles; bundled ones are copied here the first time."""
    path = user_config_dir() / "printers"
    path.mkdir(parents=True, exist_ok=True)
    return path


EARLIER_SHIPPED_SHA256 = {
    "ultimaker2_plus_paper.json": {
        # d8539fb: support everywhere (before the bench chose support from the build plate only)
        "cd186711ede5916aba01285e9f265c3d4be5ce5aa29ad2979d451bb288d3c192",
    },
}
"""Shipped versions of the profiles from before the copies recorded what they were copied from."""

_SHIPPED_SUFFIX = ".shipped-sha256"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _ensure_user_copies() -> None:
    """Copy shipped profiles the user has none of; refresh copies the user never changed.

    Each copy records the SHA-256 of the shipped file it came from (``NAME.json.shipped-sha256``):
    while the copy still has that hash the user has not edited it, so a newer shipped profile
    replaces it. A copy the user edited is never touched.
    """
    target = user_profiles_dir()
    for src in sorted(bundled_profiles_dir().glob("*.json")):
        dst = target / src.name
        stamp = target / (src.name + _SHIPPED_SUFFIX)
        shipped = _sha256(src)
        if dst.exists():
            current = _sha256(dst)
            recorded = stamp.read_text().strip() if stamp.is_file() else None
            untouched = current == recorded or (
                recorded is None and current in EARLIER_SHIPPED_SHA256.get(src.name, ())
            )
            if current == shipped or not untouched:
                if current == shipped and recorded != shipped:
                    stamp.write_text(shipped + "\n")
                continue
        tmp = dst.with_suffix(".json.tmp")
        shutil.copyfile(src, tmp)
        os.replace(tmp, dst)
        stamp.write_text(shipped + "\n")


def read_profile(path: Path) -> PrinterProfile:
    """Load and validate one profile file."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ProfileError(
            f"cannot read printer profile {path}: {exc}; fix the file or delete it "
            "to get the shipped one back"
        ) from exc
    if not isinstance(doc, dict):
        raise ProfileError(f"printer profile {path} is not a JSON object")
    return _profile_from_json(doc, str(path))


def load_profiles() -> dict[str, PrinterProfile]:
    """All profiles by id: the user's copies, and shipped ones the user has none of."""
    _ensure_user_copies()
    out: dict[str, PrinterProfile] = {}
    for folder in (bundled_profiles_dir(), user_profiles_dir()):
        for path in sorted(folder.glob("*.json")):
            profile = read_profile(path)
            out[profile.id] = profile  # the user's copy wins
    return out


def get_profile(profile_id: str | None = None) -> PrinterProfile:
    """A profile by id (default: the preferences' default, else the paper's UM2+ profile)."""
    profiles = load_profiles()
    wanted = profile_id or load_preferences().default_profile
    if wanted not in profiles:
        raise ProfileError(f"no printer profile {wanted!r}; available: {', '.join(sorted(profiles))}")
    return profiles[wanted]


# ------------------------------------------------------------------------------------------
# Preferences of the printing subsystem


@dataclass
class PrintingPreferences:
    """User preferences of printing, stored in ``printing.json`` in the settings folder.

    ``curaengine_path``: the slicer executable when it is not on PATH (also ``ACETADESK_CURAENGINE``).
    ``price_per_kg``: overrides the profile's filament price for cost estimates.
    """

    curaengine_path: str = ""
    default_profile: str = DEFAULT_PROFILE_ID
    price_per_kg: float | None = None


def preferences_path() -> Path:
    """Where the printing preferences live."""
    return user_config_dir() / "printing.json"


def load_preferences() -> PrintingPreferences:
    """The printing preferences (defaults when the file is absent)."""
    path = preferences_path()
    if not path.is_file():
        return PrintingPreferences()
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        known = set(PrintingPreferences.__dataclass_fields__)
        return PrintingPreferences(**{k: v for k, v in doc.items() if k in known})
    except (OSError, json.JSONDecodeError, TypeError) as exc:
        raise ProfileError(f"cannot read {path}: {exc}; fix or delete it") from exc


# ------------------------------------------------------------------------------------------
# Resolution


def parse_assignments(items: list[str] | None) -> dict[str, str]:
    """``KEY=VALUE`` strings (from ``--set``) as a dict; values stay strings until typed."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SettingsError(f"--set {item!r}: write KEY=VALUE, e.g. --set infill_sparse_density=20")
        out[key.strip()] = value.strip()
    return out


_PREPEND_BED = ("material_bed_temperature", "material_bed_temperature_layer_0")
_PREPEND_PRINT = (
    "material_print_temperature",
    "material_print_temperature_layer_0",
    "default_material_print_temperature",
    "material_initial_print_temperature",
    "material_final_print_temperature",
    "material_standby_temperature",
    "print_temperature",
)


def _mentions(gcode: str, keys: tuple[str, ...]) -> bool:
    import re

    without_comments = re.sub(r";.*", "", gcode)
    pattern = r"\{(" + "|".join(keys) + r")(,\s?\w+)?\}"
    return re.search(pattern, without_comments) is not None


_cache: dict[tuple[str, str], DefinitionTree] = {}


def _definition(definition_id: str, resources: Path) -> DefinitionTree:
    key = (definition_id, str(resources))
    if key not in _cache:
        _cache[key] = DefinitionTree(definition_id, resources)
    return _cache[key]


def resolve_profile(
    profile: PrinterProfile,
    overrides: Mapping[str, Any],
    flavor: str | None = None,
    resources: Path | None = None,
) -> ResolvedSettings:
    """Stack ``overrides`` and the profile's settings over Cura's quality, material, nozzle and
    definition, evaluate every formula, and apply what Cura's front end adds before slicing
    (start/end G-code tokens, whether the engine must heat before the start G-code)."""
    resources = resources or ensure_cura_resources(lambda text: log.info("%s", text))
    base = profile.cura
    definition = _definition(base.definition, resources)
    extruder_id = base.extruder or definition.metadata.get("machine_extruder_trains", {}).get("0")
    if not extruder_id:
        raise ProfileError(f"{base.definition} names no extruder; set cura.extruder in the profile")
    extruder = _definition(extruder_id, resources)

    user = {**profile.settings, **overrides}
    chosen_flavor = (flavor or profile.flavor).lower()
    if chosen_flavor not in FLAVORS:
        raise SettingsError(f"flavor must be one of {', '.join(sorted(FLAVORS))}, not {flavor!r}")
    user.setdefault("machine_gcode_flavor", FLAVORS[chosen_flavor])
    if flavor:
        user["machine_gcode_flavor"] = FLAVORS[chosen_flavor]

    # Cura writes a user change of a per-extruder setting into the extruder's user container,
    # and of a global-only one into the global user container; the stacks then differ exactly
    # as they do in Cura.
    global_user: dict[str, Any] = {}
    extruder_user: dict[str, Any] = {}
    for key, value in user.items():
        setting = extruder.settings.get(key) or definition.settings.get(key)
        if setting is None:
            raise SettingsError(unknown_setting_message(key, definition))
        try:
            is_formula = isinstance(value, str) and value.startswith("=")
            typed = value if is_formula else convert_value(setting.type, value)
        except SettingsError as exc:
            raise SettingsError(f"setting {key}: {exc}") from exc
        if setting.type == "enum" and isinstance(typed, str):
            options = setting.properties.get("options", {})
            if options and typed not in options:
                raise SettingsError(f"setting {key}: {typed!r} is not one of {', '.join(options)}")
        per_extruder = setting.get("settable_per_extruder")
        (extruder_user if per_extruder else global_user)[key] = typed

    def cfg(rel: str | None) -> dict[str, Any]:
        if not rel:
            return {}
        path = resources / rel
        if not path.is_file():
            raise ProfileError(
                f"profile {profile.id}: {rel} is not in {resources}; reinstall Cura's "
                "definitions (python -m acetadesk.printing.slicing.cura_resources --install --force)"
            )
        return read_inst_cfg(path)

    material: Material | None = None
    if base.material:
        path = resources / base.material
        if not path.is_file():
            raise ProfileError(f"profile {profile.id}: material {base.material} is not in {resources}")
        material = read_material(path, base.machine_product, base.nozzle)
    resolver = SettingResolver(
        definition,
        extruder,
        global_containers=[global_user, cfg(base.global_quality)],
        extruder_containers=[
            extruder_user,
            cfg(base.quality),
            material.settings if material else {},
            cfg(base.variant),
        ],
        material=material,
    )
    resolved = resolver.resolve()
    _finish_like_cura(resolved)
    return resolved


def _finish_like_cura(resolved: ResolvedSettings) -> None:
    """What Cura's StartSliceJob does after evaluation: heat-before-start flags and G-code tokens."""
    tokens = dict(resolved.extruder_values)
    tokens.update(
        {
            "print_bed_temperature": resolved.global_values.get("material_bed_temperature"),
            "print_temperature": resolved.extruder_values.get("material_print_temperature"),
            "travel_speed": resolved.extruder_values.get("speed_travel"),
            "initial_extruder_nr": 0,
        }
    )
    start = str(resolved.global_values.get("machine_start_gcode", ""))
    for values in (resolved.global_values, resolved.extruder_values):
        values["material_bed_temp_prepend"] = not _mentions(start, _PREPEND_BED)
        values["material_print_temp_prepend"] = not _mentions(start, _PREPEND_PRINT)
        for key in ("machine_start_gcode", "machine_end_gcode"):
            if key in values:
                values[key] = expand_gcode_tokens(str(values[key]), tokens)
