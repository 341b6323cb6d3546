"""Every constant that comes from NAVSIM / nuPlan, in one place, with the upstream name beside it.

Sources: nuPlan `get_pacifica_parameters`, NAVSIM `BatchLQRTracker`, `BatchKinematicBicycleModel`,
`PDMScorerConfig` (v1.1) and `pdm_scorer.yaml` (v2.2), `pdm_comfort_metrics.py`.
"""

from __future__ import annotations

import math

# --- Pacifica vehicle (nuPlan get_pacifica_parameters) ---------------------------------------
EGO_LENGTH = 5.176  # length
EGO_WIDTH = 2.297  # width
EGO_FRONT_LENGTH = 4.049  # front_length: rear axle -> front bumper
EGO_REAR_LENGTH = 1.127  # rear_length: rear axle -> rear bumper
EGO_HALF_LENGTH = EGO_LENGTH / 2.0
EGO_HALF_WIDTH = EGO_WIDTH / 2.0
REAR_AXLE_TO_CENTER = EGO_HALF_LENGTH - EGO_REAR_LENGTH  # rear_axle_to_center = 1.461
WHEEL_BASE = 3.089  # wheel_base
EGO_HEIGHT = 1.777

# --- sampling ----------------------------------------------------------------------------------
PLAN_POSES = 8  # TrajectorySampling(time_horizon=4, interval_length=0.5)
PLAN_INTERVAL_S = 0.5  # NAVSIM_INTERVAL_LENGTH
SIM_DT = 0.1  # proposal_sampling.interval_length
SIM_STEPS = 40  # proposal_sampling.num_poses
SIM_STATES = SIM_STEPS + 1  # 41 states, t = 0..4 s
KEYFRAME_DT = 0.5
AGENT_HISTORY_TIMES = (-2.0, -1.5, -1.0, -0.5)  # the agent keyframes before now an observation shows

# --- BatchLQRTracker ---------------------------------------------------------------------------
LQR_Q_LONGITUDINAL = 10.0  # q_longitudinal
LQR_R_LONGITUDINAL = 1.0  # r_longitudinal
LQR_Q_LATERAL = (1.0, 10.0, 0.0)  # q_lateral
LQR_R_LATERAL = 1.0  # r_lateral
LQR_HORIZON = 10  # tracking_horizon
LQR_JERK_PENALTY = 1e-4  # jerk_penalty
LQR_CURVATURE_RATE_PENALTY = 1e-2  # curvature_rate_penalty
LQR_INITIAL_CURVATURE_PENALTY = 1e-10  # INITIAL_CURVATURE_PENALTY
LQR_STOPPING_GAIN = 0.5  # stopping_proportional_gain
LQR_STOPPING_VELOCITY = 0.2  # stopping_velocity

# --- BatchKinematicBicycleModel ----------------------------------------------------------------
MAX_STEERING_ANGLE = math.pi / 3  # max_steering_angle
ACCEL_TIME_CONSTANT = 0.2  # accel_time_constant
STEERING_TIME_CONSTANT = 0.05  # steering_angle_time_constant

# --- PDMScorerConfig ---------------------------------------------------------------------------
WEIGHT_PROGRESS = 5.0  # progress_weight
WEIGHT_TTC = 5.0  # ttc_weight
WEIGHT_COMFORT = 2.0  # comfortable_weight (v1)
WEIGHT_LANE_KEEPING = 2.0  # lane_keeping_weight (v2)
WEIGHT_HISTORY_COMFORT = 2.0  # history_comfort_weight (v2)
WEIGHT_EXTENDED_COMFORT = 2.0  # two_frame_extended_comfort_weight (v2)
DRIVING_DIRECTION_HORIZON_S = 1.0  # driving_direction_horizon
DRIVING_DIRECTION_COMPLIANCE_M = 2.0  # driving_direction_compliance_threshold
DRIVING_DIRECTION_VIOLATION_M = 6.0  # driving_direction_violation_threshold
TTC_STOPPED_SPEED = 5e-3  # stopped_speed_threshold
TTC_FUTURE_STEPS = (0, 3, 6, 9)  # np.arange(0, 10, 3)
PROGRESS_DISTANCE_THRESHOLD = 5.0  # progress_distance_threshold (v1.1 and v2)
COLLISION_STOPPED_SPEED = 5e-2  # get_collision_type stopped_speed_threshold
AGENT_AHEAD_DEG = 30.0  # is_agent_ahead angle_tolerance
AGENT_BEHIND_DEG = 150.0  # is_agent_behind angle_tolerance
LANE_KEEPING_DEVIATION_M = 0.5  # lane_keeping_deviation_limit
LANE_KEEPING_STEPS = 20  # ceil(lane_keeping_horizon_window 2.0 s / 0.1 s)
V2_TTC_LAST_STEP = 31  # v2 cache holds 41 maps: k + 9 <= 40

# --- comfort bounds (pdm_comfort_metrics.py) ---------------------------------------------------
MAX_ABS_MAG_JERK = 8.37
MAX_ABS_LAT_ACCEL = 4.89
MAX_LON_ACCEL = 2.40
MIN_LON_ACCEL = -4.05
MAX_ABS_YAW_ACCEL = 1.93
MAX_ABS_LON_JERK = 4.13
MAX_ABS_YAW_RATE = 0.95
EC_ACCELERATION = 0.7  # acceleration_threshold
EC_JERK = 0.5  # jerk_threshold
EC_YAW_RATE = 0.1  # yaw_rate_threshold
EC_YAW_ACCEL = 0.1  # yaw_accel_threshold

# --- PDM-Closed (metric_cache_processor.py) ----------------------------------------------------
PDM_SPEED_FRACTIONS = (0.2, 0.4, 0.6, 0.8, 1.0)  # speed_limit_fraction
PDM_FALLBACK_SPEED = 15.0  # fallback_target_velocity
PDM_MIN_GAP = 1.0  # min_gap_to_lead_agent
PDM_HEADWAY = 1.5  # headway_time
PDM_ACCEL_MAX = 1.5  # accel_max
PDM_DECEL_MAX = 3.0  # decel_max
PDM_IDM_EXPONENT = 10  # acceleration_exponent
PDM_LATERAL_OFFSETS = (-1.0, 1.0)  # lateral_offsets
PDM_TRAJECTORY_POSES = 50  # future_sampling num_poses
PDM_LEADING_AGENT_UPDATE = 2  # leading_agent_update_rate
PDM_OBSERVATION_RES = 2  # observation_sample_res (planner's own forecast)
MAP_RADIUS = 100.0  # map_radius
MAX_DYNAMIC_OBJECTS = {"vehicle": 50, "pedestrian": 25, "bicycle": 10}  # MAX_DYNAMIC_OBJECTS
MAX_STATIC_OBJECTS = 50  # MAX_STATIC_OBJECTS

# --- two-stage aggregation (scene_aggregator.py) -----------------------------------------------
TWO_STAGE_SIGMA_SQ = 0.1  # sigma^2 of the Gaussian follow-up weights [m^2]
EC_MAX_FRAME_GAP_S = 0.55  # frames paired for EC lie 0 < dt < 0.55 s apart (also the one-stage run's pairing)

# --- categories --------------------------------------------------------------------------------
CATEGORIES = ("vehicle", "pedestrian", "bicycle", "traffic_cone", "barrier", "czone_sign", "generic_object")
AGENT_CATEGORIES = frozenset({0, 1, 2})  # AGENT_TYPES: vehicle, pedestrian, bicycle (ego excluded)

# --- navplan's observation (not NAVSIM's): what a planner, and the generated human, sees at t = 0 ----
OBSERVED_AGENTS = 32  # the nearest visible agents an observation lists
OBSERVED_AGENT_RADIUS_M = 80.0  # within this distance of the ego
