"""Procedural safflower plants (pure numpy + trimesh, no MuJoCo): generation, files in and out.

Public API: `PlantConfig`, `HeadConfig`, `LeafConfig`, `StageShape`, `PRESETS`
("potted" = the product default, "field", "dwarf", "spiny", "branchy", held-out "tall_spineless"),
`preset_config` ("mixed": a training variety per seed), `TRAINING_VARIETIES`, `AppearanceConfig`,
`APPEARANCES`, `generate_plant`, `Plant`, `Head`, `Collider`, `export_plant`, `load_plant`, `load_cloud`,
`LoadedCloud`, `load_mesh`, `LoadedMesh`, `sample_surface`.
"""

from __future__ import annotations

from safflower_env.plant.appearance import APPEARANCES, AppearanceConfig
from safflower_env.plant.config import (
    PRESETS,
    TRAINING_VARIETIES,
    HeadConfig,
    LeafConfig,
    PlantConfig,
    StageShape,
    preset_config,
)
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
    "APPEARANCES",
    "PART_CODES",
    "PART_NAMES",
    "PRESETS",
    "TRAINING_VARIETIES",
    "AppearanceConfig",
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
    "preset_config",
    "sample_surface",
]
