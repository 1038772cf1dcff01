"""An asymmetric actor-critic for PPO: the critic sees the true state and the robot it runs on (privileged), the
actor only what the robot's sensors and runtime give it.

The training env (:class:`train.vec_train.TrainVecEnv` with ``privileged=True``) appends :data:`PRIVILEGED` to each
robot's network input; :class:`AsymmetricPolicy` feeds the whole vector to the critic and zeroes the appended part
before the actor (its first layer keeps the full width, so SB3's ``MlpExtractor`` stays as it is; the zeroed columns
never receive a gradient). The export (:func:`train.export.export`) keeps the actor's first ``actor_inputs`` columns
and the matching normalisation statistics: the shipped file's input is the sensor-only one, and the runtime never
sees a privileged value. The value function learns faster and better from the truth (pushes, a heavier payload, a
slipperier floor move the value at once rather than through a filtered estimate), which lowers the variance of the
advantages the actor is trained on (Pinto et al. 2018, "Asymmetric Actor Critic for Image-Based Robot Learning";
the privileged critic of legged_gym / RSL-RL and mjlab's ``critic`` observation group).
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

#: The privileged values appended to the network input, in order: the truth of the plant (pitch and roll, rad; the
#: true body rates at the IMU, rad/s; the true specific force, m/s^2; the true [xdot_B, ydot_B, phidot_B, ddot] and
#: the spacing d, SI units) and the robot drawn for this episode (the randomisation's factors, the ground friction,
#: motor and slide friction scales, 1.0 with an action latency).
PRIVILEGED_TRUTH: tuple[str, ...] = (
    "pitch", "roll", "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z",
    "xdot_B", "ydot_B", "phidot_B", "ddot", "d",
)
"""the plant's truth columns ``T_PITCH .. T_D`` (:mod:`odd_gym.plant`), in their order."""
PRIVILEGED_ROBOT: tuple[str, ...] = (
    "payload_mass_scale", "payload_com_height_scale", "ground_friction", "torque_constant_scale",
    "current_loop_tau_scale", "motor_friction_scale", "slide_friction_scale", "latency",
)
"""the drawn robot (:func:`odd_gym.randomization.sample`'s factors, the training env's friction scales, latency)."""
PRIVILEGED: tuple[str, ...] = PRIVILEGED_TRUTH + PRIVILEGED_ROBOT


class ActorInputs(BaseFeaturesExtractor):
    """The actor's features: the input with every column from ``actor_inputs`` on set to zero (same width)."""

    def __init__(self, observation_space: spaces.Box, actor_inputs: int) -> None:
        n = int(observation_space.shape[0])
        if not 0 < actor_inputs <= n:
            raise ValueError(f"actor_inputs must be in (0, {n}], got {actor_inputs}")
        super().__init__(observation_space, n)
        mask = torch.zeros(n)
        mask[:actor_inputs] = 1.0
        self.register_buffer("mask", mask)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return observations.flatten(1) * self.mask


class AsymmetricPolicy(ActorCriticPolicy):
    """SB3's ``MlpPolicy`` with separate feature extractors: the critic's the whole input, the actor's
    :class:`ActorInputs` (the first ``actor_inputs`` columns)."""

    def __init__(self, *args: Any, actor_inputs: int, **kwargs: Any) -> None:
        kwargs["share_features_extractor"] = False
        super().__init__(*args, **kwargs)
        self.actor_inputs = int(actor_inputs)
        # parameter-free, so the optimizer _build made is unchanged
        self.features_extractor = self.pi_features_extractor = ActorInputs(self.observation_space, self.actor_inputs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["actor_inputs"] = self.actor_inputs
        return data
