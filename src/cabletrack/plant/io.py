"""Loading and writing plant files (TOML), and the built-in presets."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from pydantic import ValidationError

from .schema import Plant

PRESETS = ("mosaic-30m", "lab-1to15")


class PlantError(ValueError):
    """A plant file that cannot be used; the message names each key, its value and what was expected.

    problems: for schema failures, one dict per problem with 'key', 'value' and 'expected' (else empty).
    """

    def __init__(self, message: str, problems: list[dict] | None = None):
        super().__init__(message)
        self.problems = list(problems or [])


def validation_problems(err: ValidationError, *, unit_suffixes: str = "_m, _kg, _n, _pa, _deg") -> list[dict]:
    """The problems of a schema validation as dicts: key (dotted), value (None when missing), expected."""
    out = []
    for e in err.errors():
        # a union's branches add their type tags to the location: the key is what the user wrote
        loc = [str(p) for p in e["loc"] if not str(p).startswith(("literal[", "float", "function-"))]
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = f"unknown key (a typo, or a unit suffix other than the schema's, e.g. {unit_suffixes})"
        value = None if e["type"] == "missing" or isinstance(e.get("input"), dict) else e.get("input")
        item = {"key": ".".join(loc) or "(top level)", "value": value, "expected": msg,
                "missing": e["type"] == "missing"}
        if item not in out:  # a union's two branches may say the same
            out.append(item)
    return out


def format_validation_error(err: ValidationError, source: str, *, what: str = "the plant description",
                            unit_suffixes: str = "_m, _kg, _n, _pa, _deg") -> str:
    """One line per problem of a schema-validated file (plants, run configurations): the key, the value
    and what was expected. ``what`` names the document, ``unit_suffixes`` the schema's key suffixes."""
    lines = [f"{source}: {err.error_count()} problem(s) in {what}:"]
    for q in validation_problems(err, unit_suffixes=unit_suffixes):
        shown = "" if q["value"] is None else f" = {q['value']!r}"
        lines.append(f"  - {q['key']}{shown}: {q['expected']}")
    return "\n".join(dict.fromkeys(lines))  # a union's two branches may say the same


def plant_from_dict(data: dict, source: str = "<dict>") -> Plant:
    """Validate a plant description given as a dict (as parsed from TOML)."""
    try:
        return Plant.model_validate(data)
    except ValidationError as err:
        raise PlantError(format_validation_error(err, source),
                         [{k: v for k, v in q.items() if k != "missing"} for q in validation_problems(err)]) from None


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
        source = str(path)
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as err:
            raise PlantError(f"{source}: not UTF-8 text (byte {err.start} is 0x{err.object[err.start]:02x}); "
                             "expected a TOML file encoded as UTF-8 (save it as UTF-8)") from None
        except OSError as err:
            raise PlantError(f"{source}: cannot be read ({err.strerror or err})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise PlantError(f"{source}: not valid TOML: {err}") from None
    return plant_from_dict(data, source)
