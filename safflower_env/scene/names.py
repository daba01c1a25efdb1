"""Every MJCF element name used by SafflowerPick scenes, in one place.

`MjSpec.attach` prefixes are flat, so per-plant and per-head names carry their own index:
`plant0/head3_pick` is the picking-point site of head 3 of plant 0. The arm's names are not here: they are
the robot description's, with its prefix (`RobotDescription.names`, an `ArmNames`; `Scene.robot` holds the
description a scene was built with).
"""

from __future__ import annotations

from safflower_env.labels import CLASS_NAMES

# --- the arm's mount (scene elements; the arm's own names are `RobotDescription.names`) ---
ARM_MOUNT_BODY = "arm_mount"
PEDESTAL_GEOM = "pedestal"
TCP_REF_SITE = "tcp_ref"
"""The world-body site the TCP site servos of `controller="site"` are referred to
(`SceneConfig.tcp_ref_site`, `safflower_env.control_site`)."""
TCP_SERVO_PREFIX = "tcp_servo"


def tcp_servo(axis: int) -> str:
    """The TCP site servo of reference-frame axis `axis` (0-2: x, y, z translation; 3-5: rotation)."""
    return f"{TCP_SERVO_PREFIX}{axis}"


# --- environment ---
FLOOR_GEOM = "floor"
POT_BODY = "pot"
POT_GEOM = "pot"
SOIL_GEOM = "soil"
BED_GEOM = "bed"
RENDER_CAMERA = "render_cam"
"""The human render camera (never a sensor)."""
SENSOR_CAMERA_PREFIX = "sensor"
MAIN_LIGHT = "sun"
FILL_LIGHT = "fill"


def sensor_camera(index: int) -> str:
    """Name of fixed sensor camera `index` (`sensor0`, `sensor1`, ...)."""
    return f"{SENSOR_CAMERA_PREFIX}{index}"


# --- plants ---
def plant_prefix(plant: int) -> str:
    """Prefix of every element of plant `plant` (`plant0/`)."""
    return f"plant{plant}/"


def plant_body(plant: int) -> str:
    """Body of plant `plant`, at the stem base (`plant0`)."""
    return f"plant{plant}"


def head_body(plant: int, head: int) -> str:
    """Child body carrying head `head`'s geoms and site (`plant0/head3`)."""
    return f"{plant_prefix(plant)}head{head}"


def tuft_body(plant: int, head: int) -> str:
    """Detachable filament-tuft body of a head (harvest scenes, `plant0/head3_tuft`)."""
    return f"{plant_prefix(plant)}head{head}_tuft"


def tuft_joint(plant: int, head: int) -> str:
    """Free joint of a detachable tuft (`plant0/head3_tuft_free`)."""
    return f"{plant_prefix(plant)}head{head}_tuft_free"


def tuft_weld(plant: int, head: int) -> str:
    """Weld holding a detachable tuft on its head until a cut (`plant0/head3_tuft_weld`)."""
    return f"{plant_prefix(plant)}head{head}_tuft_weld"


def head_site(plant: int, head: int) -> str:
    """Ground-truth picking-point site; its z axis is the head axis (`plant0/head3_pick`)."""
    return f"{plant_prefix(plant)}head{head}_pick"


def head_wind_joint(plant: int, head: int, axis: str) -> str:
    """Damped spring hinge of a head for wind (`plant0/head3_wind_x`, axis "x" or "y")."""
    return f"{plant_prefix(plant)}head{head}_wind_{axis}"


def organ_geom(plant: int, organ: int, head: int = -1) -> str:
    """Visual mesh geom of one (organ, head) group: `plant0/stem`, `plant0/head3_filament`."""
    organ_name = CLASS_NAMES[organ]
    if head < 0:
        return f"{plant_prefix(plant)}{organ_name}"
    return f"{plant_prefix(plant)}head{head}_{organ_name}"


def organ_mesh(plant: int, organ: int, head: int = -1) -> str:
    """Mesh asset of one (organ, head) group (the geom name with a `_mesh` suffix)."""
    return organ_geom(plant, organ, head) + "_mesh"


def collider_geom(plant: int, organ: int, index: int, head: int = -1) -> str:
    """Primitive collider `index` of `Plant.colliders`: `plant0/stem_col7`, `plant0/head3_filament_col12`.

    The organ name is part of the name so that contacts can be told apart by name as well as by
    `Scene.geom_organ`.
    """
    return f"{organ_geom(plant, organ, head)}_col{index}"
