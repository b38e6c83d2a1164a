"""The plant description: schema, TOML loading and validation, the built-in presets."""

from .io import PRESETS, PlantError, load_plant, plant_from_dict, preset_path, preset_text
from .schema import (Aim, Cable, CableSpec, Camera, Controller, Hose, Led, MirrorField, MirrorZone, Plant,
                     Receiver, ReferenceTarget, Site, Tower, WinchSpec, Workspace)

__all__ = ["PRESETS", "PlantError", "load_plant", "plant_from_dict", "preset_path", "preset_text", "Aim", "Cable",
           "CableSpec", "Camera", "Controller", "Hose", "Led", "MirrorField", "MirrorZone", "Plant", "Receiver",
           "ReferenceTarget", "Site", "Tower", "WinchSpec", "Workspace"]
