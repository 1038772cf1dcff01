"""PPO that fine-tunes a cloned actor without forgetting it: a behaviour-cloning anchor that decays.

:class:`GuidedPPO` is SB3's PPO with one more term in the loss, as in DAPG (Rajeswaran et al. 2018: a BC term beside
the policy gradient, its weight decaying) and the KL-to-the-prior regularisers of fine-tuning from demonstrations:

    loss = PPO's clipped surrogate + vf_coef * value loss + ent_coef * entropy loss
           + bc_coef(t) * mean_i sum_k (mu_theta(x_i)_k - mu_anchor(x_i)_k)^2

where ``mu`` is the actor's mean action on the rollout's own (normalised) observations, ``mu_anchor`` a frozen copy of
the actor taken by :meth:`GuidedPPO.set_anchor` when the RL phase starts (the clone), and
``bc_coef(t) = bc_final + (bc_coef - bc_final) * max(0, 1 - t / bc_decay_steps)`` with ``t`` the decisions since
the anchor was taken (``bc_final`` 0: the anchor is gone after ``bc_decay_steps``; > 0: it stays, a floor that keeps
PPO from drifting where the reward's gradient is weak). With
``bc_coef = 0`` it is PPO: the update below is SB3's (clipped surrogate on normalised advantages, MSE value loss on
the GAE returns, approximate-KL early stop at 1.5 ``target_kl``, gradient-norm clipping), written out so the anchor
term can join it. The critic warm-up before the actor moves is :class:`train.imitate.ActorFreeze` (the callback).

Logged per update: ``train/bc_coef`` and ``train/bc_loss`` (the squared distance to the anchor, in squared units of the
network's [-1, 1] outputs) beside SB3's own.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.utils import explained_variance
from torch.nn import functional as F  # noqa: N812


class GuidedPPO(PPO):
    """PPO with a decaying behaviour-cloning anchor (see the module docstring)."""

    def __init__(self, *args: Any, bc_coef: float = 0.0, bc_decay_steps: int = 1, bc_final: float = 0.0,
                 **kwargs: Any) -> None:
        if bc_coef < 0 or bc_decay_steps < 1 or not 0 <= bc_final <= bc_coef:
            raise ValueError(f"need bc_coef >= 0, bc_decay_steps >= 1 and 0 <= bc_final <= bc_coef, got {bc_coef}, "
                             f"{bc_decay_steps}, {bc_final}")
        self.bc_coef = float(bc_coef)
        self.bc_final = float(bc_final)
        self.bc_decay_steps = int(bc_decay_steps)
        self._anchor: Any = None
        self._anchor_t0 = 0
        super().__init__(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_anchor"]

    # -- the anchor ---------------------------------------------------------------------------------
    def set_anchor(self, source: PPO | None = None, t0: int | None = None) -> None:
        """Freeze a copy of ``source``'s actor (default: this model's, as it is now) as the anchor; the decay of
        ``bc_coef`` counts from step ``t0`` (default: this model's current step)."""
        src = (source if source is not None else self).policy
        self._anchor = _Actor(copy.deepcopy(src.mlp_extractor.policy_net), copy.deepcopy(src.action_net),
                              copy.deepcopy(src.pi_features_extractor))
        for p in self._anchor.parameters():
            p.requires_grad_(False)
        self._anchor_t0 = int(self.num_timesteps if t0 is None else t0)

    def current_bc_coef(self) -> float:
        if self._anchor is None or self.bc_coef == 0.0:
            return 0.0
        t = self.num_timesteps - self._anchor_t0
        return self.bc_final + (self.bc_coef - self.bc_final) * max(0.0, 1.0 - t / self.bc_decay_steps)

    def _actor_mean(self, obs: torch.Tensor) -> torch.Tensor:
        pol = self.policy
        feats = pol.pi_features_extractor(obs) if not pol.share_features_extractor else pol.features_extractor(obs)
        return pol.action_net(pol.mlp_extractor.forward_actor(feats))

    # -- the update ---------------------------------------------------------------------------------
    def train(self) -> None:
        """One PPO update on the rollout buffer, with the anchor term (see the module docstring)."""
        if self.clip_range_vf is not None:
            raise ValueError("GuidedPPO does not clip the value function (clip_range_vf must be None)")
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip = float(self.clip_range(self._current_progress_remaining))  # type: ignore[operator]
        bc = self.current_bc_coef()
        logs: dict[str, list[float]] = {k: [] for k in ("pg", "vf", "ent", "bc", "clip", "kl")}
        loss = torch.zeros(())
        stop = False
        for _ in range(self.n_epochs):
            for batch in self.rollout_buffer.get(self.batch_size):
                values, log_prob, entropy = self.policy.evaluate_actions(batch.observations, batch.actions)
                adv = batch.advantages
                if self.normalize_advantage and len(adv) > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                log_ratio = log_prob - batch.old_log_prob
                ratio = torch.exp(log_ratio)
                pg = -torch.min(adv * ratio, adv * torch.clamp(ratio, 1.0 - clip, 1.0 + clip)).mean()
                vf = F.mse_loss(batch.returns, values.flatten())
                ent = -torch.mean(-log_prob) if entropy is None else -torch.mean(entropy)
                loss = pg + self.ent_coef * ent + self.vf_coef * vf
                if bc > 0.0:
                    with torch.no_grad():
                        target = self._anchor(batch.observations)
                    bc_loss = ((self._actor_mean(batch.observations) - target) ** 2).sum(dim=1).mean()
                    loss = loss + bc * bc_loss
                    logs["bc"].append(float(bc_loss.item()))
                with torch.no_grad():
                    kl = float(torch.mean(torch.exp(log_ratio) - 1.0 - log_ratio).item())
                logs["pg"].append(float(pg.item()))
                logs["vf"].append(float(vf.item()))
                logs["ent"].append(float(ent.item()))
                logs["clip"].append(float(torch.mean((torch.abs(ratio - 1.0) > clip).float()).item()))
                logs["kl"].append(kl)
                if self.target_kl is not None and kl > 1.5 * self.target_kl:
                    stop = True
                    break
                self.policy.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
            self._n_updates += 1
            if stop:
                break
        ev = explained_variance(self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten())
        rec = self.logger.record
        rec("train/policy_gradient_loss", np.mean(logs["pg"]))
        rec("train/value_loss", np.mean(logs["vf"]))
        rec("train/entropy_loss", np.mean(logs["ent"]))
        rec("train/approx_kl", np.mean(logs["kl"]))
        rec("train/clip_fraction", np.mean(logs["clip"]))
        rec("train/loss", float(loss.item()))
        rec("train/explained_variance", ev)
        rec("train/bc_coef", bc)
        if logs["bc"]:
            rec("train/bc_loss", np.mean(logs["bc"]))
        if hasattr(self.policy, "log_std"):
            rec("train/std", torch.exp(self.policy.log_std).mean().item())
        rec("train/n_updates", self._n_updates, exclude="tensorboard")
        rec("train/clip_range", clip)


class _Actor(torch.nn.Module):
    """A frozen actor mean: features -> policy MLP -> action net."""

    def __init__(self, net: torch.nn.Module, head: torch.nn.Module, features: torch.nn.Module) -> None:
        super().__init__()
        self.net, self.head, self.features = net, head, features

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.net(self.features(obs)))
