"""Loading and writing plant files (TOML), and the built-in presets."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from pydantic import ValidationError

from .schema import Plant

PRESETS = ("mosaic-30m", "lab-1to15")


class PlantError(ValueError):
    """A plant file that cannot be used; the message names each key, its value and what was expected."""


def format_validation_error(err: ValidationError, source: str, *, what: str = "the plant description",
                            unit_suffixes: str = "_m, _kg, _n, _pa, _deg") -> str:
    """One line per problem of a schema-validated file (plants, run configurations): the key, the value
    and what was expected. ``what`` names the document, ``unit_suffixes`` the schema's key suffixes."""
    lines = [f"{source}: {err.error_count()} problem(s) in {what}:"]
    for e in err.errors():
        # a union's branches add their type tags to the location: the key is what the user wrote
        loc = [str(p) for p in e["loc"] if not str(p).startswith(("literal[", "float", "function-"))]
        key = ".".join(loc) or "(top level)"
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = f"unknown key (a typo, or a unit suffix other than the schema's, e.g. {unit_suffixes})"
        value = e.get("input")
        shown = "" if e["type"] == "missing" or isinstance(value, dict) else f" = {value!r}"
        lines.append(f"  - {key}{shown}: {msg}")
    return "\n".join(dict.fromkeys(lines))  # a union's two branches may say the same


def plant_from_dict(data: dict, source: str = "<dict>") -> Plant:
    """Validate a plant description given as a dict (as parsed from TOML)."""
    try:
        return Plant.model_validate(data)
    except ValidationError as err:
        raise PlantError(format_validation_error(err, source)) from None


def preset_path(name: str):
    """The packaged TOML file of a built-in preset."""
    if name not in PRESETS:
        raise PlantError(f"unknown preset {name!r}; the built-in plants are {', '.join(PRESETS)}")
    return resources.files("cabletrack.plant") / "presets" / f"{name}.toml"


def preset_text(name: str) -> str:
    """The TOML text of a built-in preset, with its comments (the reasons behind its numbers)."""
    return preset_path(name).read_text(encoding="utf-8")


def load_plant(name_or_path: str | Path) -> Plant:
    """A plant by preset name (``mosaic-30m``, ``lab-1to15``) or from a TOML file.

    Raises
    ------
    PlantError
        The file is missing, not TOML, or fails validation; the message says which key and why.
    """
    if isinstance(name_or_path, str) and name_or_path in PRESETS:
        text, source = preset_text(name_or_path), f"preset {name_or_path}"
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise PlantError(f"no plant {str(name_or_path)!r}: not a file, nor a preset ({', '.join(PRESETS)})")
        text, source = path.read_text(encoding="utf-8"), str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise PlantError(f"{source}: not valid TOML: {err}") from None
    return plant_from_dict(data, source)
