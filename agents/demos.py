"""Learning from the scripted policies' demonstrations: collection, behaviour cloning, and `DemoSAC`.

The harvest is a long task (reach a neck to within the 5 mm neck band, close the blades there, on to the
next head, for 2-6 heads) whose reward a randomly exploring agent almost never earns: SAC alone harvested 0 %
of the heads after 40 000 steps. `safflower train-agent --demo-episodes N` bootstraps it from the scripted
harvester (`agents.scripted.ScriptedHarvester`): behaviour cloning, then RL from the cloned policy, as in
"overcoming exploration with demonstrations" (Nair et al. 2018) and BC-then-PPO fine-tuning:

1. `collect_demonstrations`: episodes of the scripted policy on the training bank, oracle targets (for
   SAC their transitions also go into the replay buffer and stay there);
2. `behaviour_clone`: the policy's deterministic action is fitted to the demonstrated actions (mean
   squared error; the rare cut steps weighted up), its exploration noise set small;
3. PPO (the harvest recipe): SB3's PPO from that policy, with a small step size and clip range (its
   trust region keeps the updates near the clone while the value function learns);
   SAC: `warm_critic` (the critics evaluate the clone on the demonstrations) and `DemoSAC`, SB3's SAC
   whose every update is followed by a Q-filtered behaviour-cloning step (measured: its actor still drifts
   off the clone within a few hundred updates, see the README).

The demonstrations' env steps count towards the run's `steps`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import SAC

__all__ = ["DemoSAC", "Demonstrations", "behaviour_clone", "collect_demonstrations", "warm_critic"]

CUT_STEP_WEIGHT = 5.0
"""Loss weight of demonstrated steps that close the cutter (about 1 step in 40 of a harvest): without it the
cloned policy's cut timing is the first thing it loses."""


@dataclass
class Demonstrations:
    """Transitions of the scripted policy (float32 arrays, one row per env step).

    Attributes:
        obs: (T, D) observations.
        actions: (T, A) actions in [-1, 1].
        weights: (T, A) behaviour-cloning loss weights (`CUT_STEP_WEIGHT` on the cutter command of a cut).
        episodes: episodes collected.
        stats: the scripted policy's scores on them (`harvest_rate` or `success_rate`, `steps`).
    """

    obs: np.ndarray
    actions: np.ndarray
    weights: np.ndarray
    episodes: int
    stats: dict[str, float]


def collect_demonstrations(
    env: Any, policy: Any, episodes: int, seed: int, buffer: Any = None, harvest: bool = False
) -> Demonstrations:
    """Run `episodes` episodes of `policy` on `env` (reset seeds `seed + i`).

    Args:
        env: a flat-observation env (`obs_mode="state"`), with its time limit.
        policy: a scripted policy with `reset(obs, info)` and `__call__(obs[, info])`.
        episodes: number of episodes, >= 1.
        seed: first reset seed.
        buffer: an SB3 replay buffer (one env) that receives every transition as SB3's own collection stores
            it (time-limit truncation kept apart from termination), or None.
        harvest: the policy is a harvester (it is called with the step info; cut steps are weighted).

    Returns:
        The `Demonstrations`.
    """
    obs_rows, act_rows = [], []
    successes = heads = harvestable = 0
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        policy.reset(obs, info)
        done = False
        while not done:
            action = np.asarray(policy(obs, info) if harvest else policy(obs), dtype=np.float32)
            next_obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            if buffer is not None:
                buffer.add(
                    np.asarray(obs)[None], np.asarray(next_obs)[None], action[None],
                    np.array([reward], np.float32), np.array([done]),
                    [{"TimeLimit.truncated": truncated and not terminated}],
                )  # fmt: skip
            obs_rows.append(np.asarray(obs, dtype=np.float32))
            act_rows.append(action)
            obs = next_obs
        successes += bool(info.get("is_success", False))
        heads += int(info.get("heads_harvested", 0))
        harvestable += int(info.get("harvestable_heads", 0))
    actions = np.stack(act_rows)
    weights = np.ones_like(actions)
    if harvest:
        weights[actions[:, -1] > 0, -1] = CUT_STEP_WEIGHT
    stats: dict[str, float] = {"steps": len(act_rows), "episodes": episodes}
    if harvest:
        stats["harvest_rate"] = heads / harvestable if harvestable else 0.0
    else:
        stats["success_rate"] = successes / episodes
    return Demonstrations(np.stack(obs_rows), actions, weights, episodes, stats)


MEAN_CLAMP = 1.5
"""An unsquashed Gaussian policy's (PPO's) mean is fitted after clamping to +-1.5: the env clips actions to
[-1, 1], so a mean beyond the box's edge acts as the edge and costs nothing."""


def _deterministic(actor: Any, obs: Any) -> Any:
    """The deterministic action of an SB3 SAC actor (tanh of its mean) or the clamped mean of an
    `ActorCriticPolicy` (PPO)."""
    if hasattr(actor, "action_net"):
        latent = actor.mlp_extractor.forward_actor(actor.extract_features(obs))
        return actor.action_net(latent).clamp(-MEAN_CLAMP, MEAN_CLAMP)
    return actor(obs, deterministic=True)


def _bc_loss(actor: Any, demos: Demonstrations, idx: np.ndarray, mask: Any = None) -> Any:
    """Weighted squared error of the actor's deterministic actions on demonstration rows `idx`."""

    obs = torch.as_tensor(demos.obs[idx])
    target = torch.as_tensor(demos.actions[idx])
    weight = torch.as_tensor(demos.weights[idx])
    err = (_deterministic(actor, obs) - target) ** 2 * weight
    if mask is not None:
        err = err * mask
    return err.mean()


def behaviour_clone(
    model: Any,
    demos: Demonstrations,
    iterations: int,
    rng: np.random.Generator,
    batch_size: int = 256,
    init_std: float | tuple[float, ...] | None = 0.1,
    lr: float | None = None,
) -> float:
    """Fit an SB3 model's deterministic action to the demonstrations with the policy's own optimiser (Adam):
    SAC's actor (tanh of its mean), or PPO's `ActorCriticPolicy` mean (its action head and policy branch;
    the value branch is left to PPO).

    `init_std`: the policy's Gaussian (before SAC's tanh) then starts with this standard deviation (one
    value or one per action entry) in every state, so that the first RL updates explore around the cloned
    action rather than over the whole action box (SB3 starts it at 1); None leaves it. `lr`: the optimiser's
    step size while cloning (restored after).

    Returns:
        The loss of the last batch.
    """

    ppo = hasattr(model.policy, "action_net")
    actor = model.policy if ppo else model.actor
    if init_std is not None:
        with torch.no_grad():
            if ppo:
                std = np.broadcast_to(np.asarray(init_std, dtype=np.float32), actor.log_std.shape)
                actor.log_std.copy_(torch.as_tensor(np.log(std)))
            else:
                std = np.broadcast_to(np.asarray(init_std, dtype=np.float32), actor.log_std.bias.shape)
                actor.log_std.weight.zero_()
                actor.log_std.bias.copy_(torch.as_tensor(np.log(std)))
    groups = actor.optimizer.param_groups
    saved = [g["lr"] for g in groups]
    if lr is not None:
        for g in groups:
            g["lr"] = float(lr)
    loss = float("nan")
    n = len(demos.actions)
    for _ in range(iterations):
        value = _bc_loss(actor, demos, rng.integers(n, size=batch_size))
        actor.optimizer.zero_grad()
        value.backward()
        actor.optimizer.step()
        loss = float(value.detach())
    for g, old_lr in zip(groups, saved):
        g["lr"] = old_lr
    return loss


def warm_critic(model: SAC, steps: int, batch_size: int = 256) -> float:
    """`steps` TD updates of `model`'s critics on its replay buffer with the actor fixed (policy evaluation
    of the cloned policy, SAC's soft targets and Polyak averaging).

    Returns:
        The critic loss of the last batch.
    """

    loss = float("nan")
    ent = model.log_ent_coef.detach().exp() if model.log_ent_coef is not None else model.ent_coef_tensor
    critic, target = model.critic, model.critic_target
    for _ in range(steps):
        batch = model.replay_buffer.sample(batch_size)
        with torch.no_grad():
            next_a, next_logp = model.actor.action_log_prob(batch.next_observations)
            next_qs = torch.cat(target(batch.next_observations, next_a), dim=1)
            next_q = torch.min(next_qs, dim=1, keepdim=True)[0]
            next_q = next_q - ent * next_logp.reshape(-1, 1)
            y = batch.rewards + (1 - batch.dones) * model.gamma * next_q
        value = 0.5 * sum(F.mse_loss(q, y) for q in critic(batch.observations, batch.actions))
        critic.optimizer.zero_grad()
        value.backward()
        critic.optimizer.step()
        with torch.no_grad():
            for tp, p in zip(target.parameters(), critic.parameters()):
                tp.mul_(1 - model.tau).add_(model.tau * p)
        loss = float(value.detach())
    return loss


class DemoSAC(SAC):
    """SB3's SAC with a Q-filtered behaviour-cloning step after every gradient step (see the module doc).

    Args:
        demonstrations: the `Demonstrations` the actor is pulled towards (`set_demonstrations`); None: plain
            SAC.
        bc_weight: weight of the behaviour-cloning loss, >= 0 (0: plain SAC).
        **kwargs: SAC's.
    """

    def __init__(
        self, *args: Any, bc_weight: float = 1.0, q_filter: bool = True, actor_delay: int = 0,
        actor_lr_scale: float = 1.0, **kwargs: Any,
    ) -> None:  # fmt: skip
        super().__init__(*args, **kwargs)
        self.bc_weight = float(bc_weight)
        self.q_filter = bool(q_filter)
        self.actor_delay = int(actor_delay)
        self.actor_lr_scale = float(actor_lr_scale)
        self._actor_from: int | None = None
        self.demonstrations: Demonstrations | None = None
        self._bc_rng = np.random.default_rng(self.seed)

    def set_demonstrations(self, demos: Demonstrations | None) -> None:
        """The demonstrations of the behaviour-cloning steps."""
        self.demonstrations = demos

    def _update_learning_rate(self, optimizers: Any) -> None:
        super()._update_learning_rate(optimizers)
        for group in self.actor.optimizer.param_groups:
            group["lr"] = group["lr"] * self.actor_lr_scale

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if self._actor_from is None:
            self._actor_from = self.num_timesteps + self.actor_delay
        if self.num_timesteps < self._actor_from:  # the critics first learn the cloned policy's own data
            self._update_learning_rate([self.critic.optimizer])
            loss = warm_critic(self, gradient_steps, batch_size)
            self.logger.record("train/critic_loss", loss)
            return
        super().train(gradient_steps, batch_size)
        demos = self.demonstrations
        if demos is None or self.bc_weight <= 0:
            return

        self.policy.set_training_mode(True)
        n = len(demos.actions)
        for _ in range(gradient_steps):
            idx = self._bc_rng.integers(n, size=batch_size)
            obs = torch.as_tensor(demos.obs[idx])
            with torch.no_grad():  # the Q filter: clone only where the demonstration is rated higher
                q_demo = torch.min(torch.cat(self.critic(obs, torch.as_tensor(demos.actions[idx])), 1), 1)[0]
                q_pi = torch.min(torch.cat(self.critic(obs, self.actor(obs, deterministic=True)), 1), 1)[0]
                mask = (q_demo >= q_pi).float() if self.q_filter else torch.ones_like(q_pi)
                mask = mask.reshape(-1, 1)
            value = self.bc_weight * _bc_loss(self.actor, demos, idx, mask)
            self.actor.optimizer.zero_grad()
            value.backward()
            self.actor.optimizer.step()
        self.logger.record("train/bc_loss", float(value.detach()))
        self.logger.record("train/bc_q_filter", float(mask.mean()))
