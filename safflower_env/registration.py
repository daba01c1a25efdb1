"""Gymnasium registration of SafflowerPick environments (one `register` per id and version).

Every id is the one env class, `safflower_env.env:SafflowerPickEnv`; a task is a registration keyword
(`task="harvest"`, resolved through `safflower_env.tasks.TASKS`), as Gymnasium-Robotics' Fetch variants are,
and a version is a set of default keyword arguments (`VERSION_DEFAULTS`): v1 differs from v0 in its
defaults only (an argument given to `gym.make` still wins).

- v0 (`SafflowerPick-v0`, `SafflowerHarvest-v0`): `EnvConfig`'s defaults; its episodes are pinned
  (`tests/test_env_pinned.py`).
- v1 (`SafflowerPick-v1`, `SafflowerHarvest-v1`): `plant_contact="sensed"` (the plant yields freely; the
  arm-plant contacts are found once per control step for the reward and `info["contacts"]` and never
  enter the physics) and `fruit_ball_collider="sphere"` (the fruit balls' near-spherical ellipsoids as
  spheres of the same volume): the faster step under motion (`bench/env_step.py`), within the tolerances
  of v0 that `tests/test_env_versions.py` states (contact counts per organ, damage, the scripted agents'
  results).
- v2 (`SafflowerPick-v2`, `SafflowerHarvest-v2`): v1 with `controller="site"` (MuJoCo position servos on
  the TCP site, `safflower_env.control_site`, in place of the Python IK: the Cartesian setpoint is held in C
  at every physics substep), a faster step than v1's, within the tolerances of v1 that
  `tests/test_env_versions.py` states (the scripted picker's success, damage and episode length, contact
  steps per organ; the scripted harvester's cuts). Another control law: the same actions move the arm
  along another path, so a policy trained on v0 / v1 is re-evaluated, not assumed, on v2.
- v3 (`SafflowerPick-v3`, `SafflowerHarvest-v3`): v2 with `frame_skip=3` (three physics substeps of 1/60 s
  per 20 Hz control step instead of five of 0.01 s; the same control rate, actions and time limit): the
  fastest step and the latest version, within the tolerances of v2 that `tests/test_env_versions.py`
  states (the scripted picker's success, damage, episode length, contact steps per organ and final
  distance; the scripted harvester's cuts). A coarser physics step is allowed only with the sensed plant
  contacts and the site servos (`EnvConfig.frame_skip`): the compliant plant contacts and the joint servos
  were measured to drift at it (longer episodes, more contacts), so v0 / v1 keep 0.01 s.

Gymnasium's passive env checker is off (`disable_env_checker=True`): the env passes the full
`gymnasium.utils.env_checker.check_env` in its tests, and the passive wrapper breaks after a failed first
reset (its first step then fails inside the checker with "cannot unpack non-iterable NoneType", upstream,
also for CartPole). `gym.make(..., disable_env_checker=False)` turns it back on; after a failed first reset
such an env must be made again.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Any

import gymnasium as gym

ENV_ID = "SafflowerPick-v0"
MAX_EPISODE_STEPS = 100
"""100 control steps at 20 Hz = 5 s of simulated time."""
HARVEST_ENV_ID = "SafflowerHarvest-v0"
HARVEST_MAX_EPISODE_STEPS = 600
"""600 control steps at 20 Hz = 30 s of simulated time for one plant (the bank's plants have 2-6
harvestable heads; the scripted harvester takes about 2.4 s per head)."""
TASK_ENV_IDS = {"reach": ENV_ID, "harvest": HARVEST_ENV_ID}
"""The v0 env id of each task name (`safflower_env.tasks.TASKS`); `ENV_IDS[version]` for another version."""
ENV_ID_V1 = "SafflowerPick-v1"
HARVEST_ENV_ID_V1 = "SafflowerHarvest-v1"
ENV_ID_V2 = "SafflowerPick-v2"
HARVEST_ENV_ID_V2 = "SafflowerHarvest-v2"
ENV_ID_V3 = "SafflowerPick-v3"
HARVEST_ENV_ID_V3 = "SafflowerHarvest-v3"
ENV_IDS: dict[str, dict[str, str]] = {
    "v0": TASK_ENV_IDS,
    "v1": {"reach": ENV_ID_V1, "harvest": HARVEST_ENV_ID_V1},
    "v2": {"reach": ENV_ID_V2, "harvest": HARVEST_ENV_ID_V2},
    "v3": {"reach": ENV_ID_V3, "harvest": HARVEST_ENV_ID_V3},
}
"""The env id of each version and task name: `ENV_IDS["v1"]["harvest"] == "SafflowerHarvest-v1"`."""
LATEST_VERSION = "v3"
VERSION_DEFAULTS: MappingProxyType[str, MappingProxyType[str, Any]] = MappingProxyType(
    {
        "v0": MappingProxyType({}),
        # The fruit balls' near-spherical ellipsoids as spheres of the same volume: a cheaper contact pass
        # (bench/env_step.py, `sensing_pass`) with the same contacts within the tested tolerances. The
        # tufts' and leaves' flat ellipsoids stay: as spheres they would change what the reward counts.
        "v1": MappingProxyType({"plant_contact": "sensed", "fruit_ball_collider": "sphere"}),
        # v1 with MuJoCo's TCP site servos in place of the Python IK (bench/env_step.py, bench/step_parts.py).
        "v2": MappingProxyType(
            {"plant_contact": "sensed", "fruit_ball_collider": "sphere", "controller": "site"}
        ),
        # v2 at three physics substeps of 1/60 s per control step instead of five of 0.01 s
        # (bench/env_step.py).
        "v3": MappingProxyType(
            {
                "plant_contact": "sensed",
                "fruit_ball_collider": "sphere",
                "controller": "site",
                "frame_skip": 3,
            }
        ),
    }
)
"""The default keyword arguments of each version (on top of `EnvConfig`'s defaults)."""
MAX_STEPS = {"reach": MAX_EPISODE_STEPS, "harvest": HARVEST_MAX_EPISODE_STEPS}
"""The registered time limit of each task's env, control steps (the same in every version)."""
ENTRY_POINT = "safflower_env.env:SafflowerPickEnv"


def env_id(task: str = "reach", version: str = "v0") -> str:
    """The registered id of `task` ("reach", "harvest") in `version` ("v0" ... "v3"); else ValueError."""
    if version not in ENV_IDS:
        raise ValueError(f"version={version!r} is invalid; valid versions: {', '.join(ENV_IDS)}")
    if task not in ENV_IDS[version]:
        raise ValueError(f"task={task!r} is invalid; valid tasks: {', '.join(ENV_IDS[version])}")
    return ENV_IDS[version][task]


def task_and_version(id_: str) -> tuple[str, str]:
    """(task, version) of a registered SafflowerPick id (`env_id`'s inverse); ValueError otherwise."""
    for version, ids in ENV_IDS.items():
        for task, known in ids.items():
            if known == id_:
                return task, version
    raise ValueError(f"{id_!r} is not a SafflowerPick env id; valid: {', '.join(sorted(REGISTERED_IDS))}")


REGISTERED_IDS = frozenset(i for ids in ENV_IDS.values() for i in ids.values())
"""Every registered SafflowerPick / SafflowerHarvest id."""


def register_envs() -> None:
    """Register every version's `SafflowerPick` and `SafflowerHarvest` ids once (idempotent)."""
    for version, ids in ENV_IDS.items():
        for task, id_ in ids.items():
            if id_ in gym.registry:
                continue
            kwargs = dict(VERSION_DEFAULTS[version])
            if task != "reach":
                kwargs["task"] = task
            gym.register(
                id=id_,
                entry_point=ENTRY_POINT,
                max_episode_steps=MAX_STEPS[task],
                disable_env_checker=True,
                kwargs=kwargs,
            )
