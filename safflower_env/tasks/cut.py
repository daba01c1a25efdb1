"""What one closing of the cutter's blades does (ground truth; the harvest task's scoring and reward only).

`evaluate_cut` takes a head off when its true neck lies between the blades and its axis across them, and
samples the blades' closing sweep with rays for every other organ they meet (`HarvestTask` calls it on each
cut; `CutOutcome` is what it found).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import mujoco
import numpy as np

from safflower_env.bank import TARGET_PLANT, BankEntry
from safflower_env.labels import FILAMENT, FRUIT_BALL, LEAF, STEM
from safflower_env.robot import CutterDescription

__all__ = ["CutOutcome", "CutTolerances", "evaluate_cut", "outcome_dict"]


class CutTolerances(Protocol):
    """The cut's tolerances (`HarvestConfig` has them): the largest angle between the head axis and tool y,
    degrees, and the half width along tool y of the band the neck must lie in, metres."""

    max_axis_angle_deg: float
    neck_band_m: float


@dataclass(frozen=True)
class CutOutcome:
    """What one closing of the blades did (ground truth; scoring and reward only).

    Attributes:
        harvested: harvestable heads of the target plant taken off (neck between the blades, aligned).
        cut_non_harvestable: non-harvestable heads taken off (a false cut).
        damaged: heads whose florets or fruit ball the blades hit without taking them off.
        stem, leaf: whether the blades cut through a stem (or peduncle) / a leaf (a false cut).
    """

    harvested: tuple[int, ...] = ()
    cut_non_harvestable: tuple[int, ...] = ()
    damaged: tuple[int, ...] = ()
    stem: bool = False
    leaf: bool = False

    @property
    def false_cut(self) -> bool:
        """The cut went through a stem, a leaf or a non-harvestable head."""
        return self.stem or self.leaf or bool(self.cut_non_harvestable)

    @property
    def empty(self) -> bool:
        """Nothing was between the blades."""
        return not (self.harvested or self.cut_non_harvestable or self.damaged or self.stem or self.leaf)


_RAY_Y = (-0.8, 0.0, 0.8)  # fractions of the half blade width across which the blades' sweep is sampled
_RAY_Z = 8  # samples along the blade length
_VISUAL_GROUP = np.array([0, 0, 1, 0, 0, 0], dtype=np.uint8)  # the plants' detailed meshes (group 2)


def evaluate_cut(
    entry: BankEntry,
    data: mujoco.MjData,
    tcp: np.ndarray,
    tcp_mat: np.ndarray,
    cutter: CutterDescription,
    cfg: CutTolerances,
    attached: set[int],
    flange_body: int,
) -> CutOutcome:
    """What closing the blades at TCP pose (`tcp` (3,), `tcp_mat` (3, 3) world columns x, y, z) cuts.

    A head of the target plant still `attached` is taken off when its true neck (picking point) lies in the
    jaw (|x| <= the jaw half width, |y| <= `neck_band_m`, z within the blade length) and its axis is within
    `max_axis_angle_deg` of tool y. The blades' closing sweep is sampled with rays across the jaw (along
    tool x, from either blade's inner face, on the plants' visual meshes): every other organ they meet is
    cut too (florets or fruit ball of another head: damage; a stem or a leaf: a false cut).
    """
    heads = {h.head: h for h in entry.true_heads}
    half = cutter.jaw_half_m
    z_lo, z_hi = cutter.jaw_z_m
    cos_max = math.cos(math.radians(cfg.max_axis_angle_deg))
    taken: list[int] = []
    for hid in sorted(attached):
        h = heads.get(hid)
        if h is None:
            continue
        site = entry.scene.head_sites[(TARGET_PLANT, hid)]
        v = tcp_mat.T @ (data.site_xpos[site] - tcp)
        axis = data.site_xmat[site].reshape(3, 3)[:, 2]
        inside = abs(v[0]) <= half and abs(v[1]) <= cfg.neck_band_m and z_lo <= v[2] <= z_hi
        if inside and abs(float(axis @ tcp_mat[:, 1])) >= cos_max:
            taken.append(hid)
    hit = _swept_geoms(entry, data, tcp, tcp_mat, cutter, flange_body)
    sc = entry.scene
    damaged, stem, leaf = set(), False, False
    for g in hit:
        organ, head, plant = int(sc.geom_organ[g]), int(sc.geom_head[g]), int(sc.geom_plant[g])
        if organ in (FILAMENT, FRUIT_BALL) and head >= 0:
            if plant == TARGET_PLANT and head in attached and head not in taken:
                damaged.add(head)
        elif organ == STEM:
            stem = True
        elif organ == LEAF:
            leaf = True
    good = tuple(h for h in taken if heads[h].harvestable)
    bad = tuple(h for h in taken if not heads[h].harvestable)
    return CutOutcome(good, bad, tuple(sorted(damaged)), stem, leaf)


def _swept_geoms(
    entry: BankEntry,
    data: mujoco.MjData,
    tcp: np.ndarray,
    tcp_mat: np.ndarray,
    cutter: CutterDescription,
    flange: int,
) -> set[int]:
    """Plant geoms the closing blades meet: rays across the jaw from both blades' inner faces."""
    half = cutter.jaw_half_m
    z_lo, z_hi = cutter.jaw_z_m
    x_axis = np.ascontiguousarray(tcp_mat[:, 0], dtype=np.float64)
    geomid = np.zeros(1, dtype=np.int32)
    hits: set[int] = set()
    for fy in _RAY_Y:
        y = fy * cutter.blade_width_m / 2
        for z in np.linspace(z_lo + 0.002, z_hi - 0.001, _RAY_Z):
            for sign in (1.0, -1.0):
                origin = tcp + tcp_mat @ np.array([-sign * half, y, z])
                vec = sign * x_axis
                dist = mujoco.mj_ray(entry.model, data, origin, vec, _VISUAL_GROUP, 1, flange, geomid)
                if 0.0 <= dist <= 2 * half and geomid[0] >= 0 and entry.scene.geom_plant[geomid[0]] >= 0:
                    hits.add(int(geomid[0]))
    return hits


def outcome_dict(outcome: CutOutcome) -> dict[str, Any]:
    """A `CutOutcome` as the step info's `cut` dict."""
    return {
        "harvested": list(outcome.harvested),
        "cut_non_harvestable": list(outcome.cut_non_harvestable),
        "damaged": list(outcome.damaged),
        "stem": outcome.stem,
        "leaf": outcome.leaf,
        "false_cut": outcome.false_cut,
        "empty": outcome.empty,
    }
