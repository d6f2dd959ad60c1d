"""TensorDict key names shared by every part of firl-torchrl (one concept, one place).

The physics keys are written by :class:`~firl_torchrl.transforms.MujocoKinematics` (or by an
env that computes them itself, such as ``DirectionalTerrain``) and read by
:class:`~firl_torchrl.transforms.FinslerTransform`.

=========================  ============  ===================================================
key                        shape         meaning
=========================  ============  ===================================================
``("physics", "qvel")``     ``[..., nv]``  generalised velocity ``v`` of the energy term
``("physics", "mass_matrix")`` ``[..., nv, nv]`` joint-space mass matrix ``M(x)`` (SPD)
``("physics", "body_linvel")`` ``[..., 3]``  root-body linear velocity, world frame
``("physics", "up")``       ``[..., 3]``   uphill unit vector in the terrain tangent plane
``("physics", "normal")``   ``[..., 3]``   terrain unit normal (pointing away from the ground)
``("physics", "heading")``  ``[..., 3]``   body heading projected into the tangent plane, unit
``("physics", "power")``    ``[..., 1]``   mechanical power ``sum_j |actuator_force_j * actuator_velocity_j|`` (W)
``("physics", "contact_force")`` ``[..., 1]`` peak contact normal force at this state (N)
``("physics", "root_pos")`` ``[..., 3]``   root-body position, world frame (m)
``"finsler_cost"``          ``[..., 1]``   the local cost ``F(x, v)`` (float32)
=========================  ============  ===================================================
"""

from __future__ import annotations

PHYSICS = "physics"
QVEL = (PHYSICS, "qvel")
MASS_MATRIX = (PHYSICS, "mass_matrix")
BODY_LINVEL = (PHYSICS, "body_linvel")
UP = (PHYSICS, "up")
NORMAL = (PHYSICS, "normal")
HEADING = (PHYSICS, "heading")
POWER = (PHYSICS, "power")
CONTACT_FORCE = (PHYSICS, "contact_force")
ROOT_POS = (PHYSICS, "root_pos")
#: the keys FinslerTransform reads by default
COST_KEYS = (QVEL, MASS_MATRIX, BODY_LINVEL, UP, NORMAL, HEADING)
#: the evaluation quantities MujocoKinematics also writes (``extras=True``)
EXTRA_KEYS = (POWER, CONTACT_FORCE, ROOT_POS)
PHYSICS_KEYS = COST_KEYS + EXTRA_KEYS

FINSLER_COST = "finsler_cost"

#: the untouched task reward kept by ``FinslerTransform(reward_coef>0)``
TASK_REWARD = "task_reward"
#: the shaping coefficient in use, written by ``FinslerTransform(reward_coef="auto")``
SHAPING_COEF = "shaping_coef"

# -- task progress (every registered task writes these; see firl_torchrl.envs) -------------
#: the sub-TensorDict of the task's per-step progress
TASK = "task"
#: steps since the reset (TorchRL's ``StepCounter``), ``[..., 1]`` int64
STEP_COUNT = "step_count"
#: along-slope distance travelled since the reset (m), ``[..., 1]`` float32
TASK_DISTANCE = (TASK, "distance")
#: the step ended in a fall (the task's unhealthy termination), ``[..., 1]`` bool
TASK_FALL = (TASK, "fall")
#: the target has been reached (at this step), ``[..., 1]`` bool
TASK_SUCCESS = (TASK, "success")
#: root position at the reset (carried through the episode), ``[..., 3]`` float32
TASK_START = (TASK, "start_pos")

# -- per-episode accumulators (EnergyMeter) ---------------------------------------------------
EPISODE = "episode"
EPISODE_ENERGY = (EPISODE, "energy")
EPISODE_DISTANCE = (EPISODE, "distance")
EPISODE_PEAK_FORCE = (EPISODE, "peak_contact_force")
EPISODE_FINSLER = (EPISODE, "finsler_cost")
EPISODE_LENGTH = (EPISODE, "length")
#: EnergyMeter's carried reset-time root position and forward direction, ``[..., 3]``
EPISODE_START_POS = (EPISODE, "start_pos")
EPISODE_FORWARD = (EPISODE, "forward")

# -- distributional critic ------------------------------------------------------------------
#: a scalar value ``[..., 1]`` (TorchRL's name; the nested-CVaR critic's ``V_alpha(x)``)
STATE_VALUE = "state_value"
#: the action-conditioned nested critic's mean of the one-step target given (x, a), ``[..., 1]``
STATE_ACTION_MEAN = "state_action_mean"
#: the critic's predicted atoms ``[..., K]`` (return distribution of the state)
STATE_VALUE_QUANTILES = "state_value_quantiles"
#: the distributional TD targets written by CVaRGAE ``[..., K]``
VALUE_TARGET_QUANTILES = "value_target_quantiles"

#: the risk-premium critic's termination-event head at (x, a)
#: (:func:`firl_torchrl.modules.make_risk_premium_critic`, read by the premium objectives)
PREMIUM_EVENT_LOGIT = ("premium", "event_logit")
PREMIUM_Y_OTHER = ("premium", "y_other")
PREMIUM_Y_EVENT = ("premium", "y_event")
#: the premium ``kappa(x_t, a_t)`` written by the risk-premium estimator (``[..., 1]``)
PREMIUM_KAPPA = ("premium", "kappa")
#: the one-step target ``y_t`` the premium head regresses onto (``[..., 1]``)
PREMIUM_TARGET = ("premium", "target")
