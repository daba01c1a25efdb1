"""SafflowerPick-v0 with oracle targets is pinned: fixed seeds give exactly these observations and rewards.

The digests below were computed from the code as it was before the perception targets stopped using the
ground truth (issue 13; main at 2856946, MuJoCo 4.1.0, numpy 2.4.6, x86-64). Any change of the oracle task's
behaviour, observation layout, reward or random-number use changes them and fails this test. If such a change
is intended, bump the env version (the env docstring's Version History) and recompute the digests with
`python tests/test_env_pinned.py`. A MuJoCo upgrade may change the last bits of the physics: recompute then,
after checking that only the low bits moved (the rounded values pinned next to each digest must still hold).
"""

from __future__ import annotations

import safflower_env  # noqa: F401  (first: registers the env and selects headless EGL before mujoco loads)

# isort: split
import hashlib

import gymnasium as gym
import numpy as np
import pytest

STEPS = 25
SEEDS = (0, 1, 2)
CASES: dict[str, dict] = {
    "state_dense": dict(obs_mode="state", reward_type="dense"),
    "goal_sparse": dict(obs_mode="goal", reward_type="sparse"),
    "state_wind_home": dict(obs_mode="state", wind=True, tool_orientation="home"),
}
PINNED: dict[str, tuple[str, tuple[float, ...]]] = {
    # case: (sha256 of the episodes, (first target x, y, z of seed 0, return of seed 0) rounded to 1e-9)
    "goal_sparse": (
        "a5eb9acd174a0e51cbc839e86099168f0ada3c91255328c67ce957f70a70fe66",
        (0.109607675, 0.038271403, 0.622323783, -25.0),
    ),
    "state_dense": (
        "4984b4c3088f8b9e1555aa3503e23cb5690de41a01ec90bb758b2f0a148c608b",
        (0.109607675, 0.038271403, 0.622323783, -7.913885778),
    ),
    "state_wind_home": (
        "bd85b912e073f853a265cc5fbbad3e2ee8f4aa6d89f2a4e527a08dae9429bf14",
        (0.109607675, 0.038271403, 0.622323783, -7.634498895),
    ),
}


def _flat(obs) -> np.ndarray:
    if isinstance(obs, dict):
        return np.concatenate([np.asarray(obs[k], dtype=np.float64).ravel() for k in sorted(obs)])
    return np.asarray(obs, dtype=np.float64).ravel()


def run_case(kwargs: dict) -> tuple[str, tuple[float, ...]]:
    """Episodes of SEEDS under a fixed action sequence: (sha256 over obs, rewards, flags, distances, head,
    bank index), and a few rounded values for a readable failure."""
    env = gym.make("SafflowerPick-v0", target_source="oracle", plant_bank_size=2, **kwargs)
    h = hashlib.sha256()
    summary: list[float] = []
    try:
        for seed in SEEDS:
            obs, info = env.reset(seed=seed)
            h.update(_flat(obs).tobytes())
            h.update(np.array([info["head"], info["bank_index"]], dtype=np.int64).tobytes())
            target = np.asarray(env.unwrapped._target, dtype=np.float64)
            ret = 0.0
            rng = np.random.default_rng(seed)  # the actions, independent of the env's generator
            for _ in range(STEPS):
                action = rng.uniform(-1.0, 1.0, size=env.action_space.shape).astype(np.float32)
                obs, reward, term, trunc, info = env.step(action)
                ret += float(reward)
                h.update(_flat(obs).tobytes())
                h.update(np.array([reward, info["distance"], info["true_distance"]], np.float64).tobytes())
                h.update(bytes([bool(term), bool(trunc), bool(info["is_success"])]))
                if term or trunc:
                    break
            if seed == SEEDS[0]:
                summary = [*target.tolist(), ret]
    finally:
        env.close()
    return h.hexdigest(), tuple(round(v, 9) for v in summary)


@pytest.mark.parametrize("case", sorted(CASES))
def test_oracle_episodes_are_pinned(case):
    digest, values = run_case(CASES[case])
    want_digest, want_values = PINNED[case]
    assert values == pytest.approx(want_values, abs=1e-9), (case, values)
    assert digest == want_digest, (case, digest)


if __name__ == "__main__":
    for name in sorted(CASES):
        print(f"    {name!r}: {run_case(CASES[name])!r},")
