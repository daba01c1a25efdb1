"""Procedural safflower plants (pure numpy + trimesh, no MuJoCo): generation, files in and out.

Public API: `PlantConfig`, `HeadConfig`, `LeafConfig`, `StageShape`, `PRESETS`
("potted" = the product default,
"field"), `generate_plant`, `Plant`, `Head`, `Collider`, `export_plant`, `load_plant`, `load_cloud`,
`LoadedCloud`, `load_mesh`, `LoadedMesh`, `sample_surface`.
"""

from __future__ import annotations

from safflower_env.plant.config import PRESETS, HeadConfig, LeafConfig, PlantConfig, StageShape
from safflower_env.plant.generator import generate_plant
from safflower_env.plant.io import (
    LoadedCloud,
    LoadedMesh,
    export_plant,
    load_cloud,
    load_mesh,
    load_plant,
    sample_surface,
)
from safflower_env.plant.types import PART_CODES, PART_NAMES, Collider, Head, Plant

__all__ = [
    "PART_CODES",
    "PART_NAMES",
    "PRESETS",
    "Collider",
    "Head",
    "HeadConfig",
    "LeafConfig",
    "LoadedCloud",
    "LoadedMesh",
    "Plant",
    "PlantConfig",
    "StageShape",
    "export_plant",
    "generate_plant",
    "load_cloud",
    "load_mesh",
    "load_plant",
    "sample_surface",
]
