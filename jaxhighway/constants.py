"""Physical and behavioural constants. Port of the class constants of highway_env/vehicle/
{kinematics,controller,behavior}.py and road/lane.py (highway-env 1.12.1)."""

import math

# Vehicle geometry (vehicle/kinematics.py::Vehicle)
LENGTH = 5.0  # [m]
WIDTH = 2.0  # [m]
OBSTACLE_SIZE = 2.0  # [m] RoadObject.LENGTH = WIDTH (static obstacles)
DIAGONAL = math.sqrt(LENGTH**2 + WIDTH**2)  # [m]
MAX_SPEED = 40.0  # [m/s]
MIN_SPEED = -40.0  # [m/s]

# Road (road/lane.py::AbstractLane, road/road.py::straight_road_network)
LANE_WIDTH = 4.0  # [m]
LANE_LENGTH = 10000.0  # [m]
VEHICLE_LENGTH_MARGIN = 5.0  # [m] AbstractLane.VEHICLE_LENGTH
SPEED_LIMIT = 30.0  # [m/s]

# ControlledVehicle (vehicle/controller.py)
TAU_ACC = 0.6  # [s]
TAU_HEADING = 0.2  # [s]
TAU_LATERAL = 0.6  # [s]
TAU_PURSUIT = 0.5 * TAU_HEADING  # [s]
KP_A = 1 / TAU_ACC
KP_HEADING = 1 / TAU_HEADING
KP_LATERAL = 1 / TAU_LATERAL  # [1/s]
MAX_STEERING_ANGLE = math.pi / 3  # [rad]

# Observation (envs/common/abstract.py::AbstractEnv.PERCEPTION_DISTANCE)
PERCEPTION_DISTANCE = 5.0 * MAX_SPEED  # [m]

# DiscreteMetaAction (envs/common/action.py::DiscreteMetaAction.ACTIONS_ALL)
LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = 0, 1, 2, 3, 4
