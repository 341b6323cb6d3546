"""The layout of a simulated ego state, named once (NAVSIM's `StateIndex`): rear-axle pose, then
velocities and accelerations in the body frame, steering and yaw rates."""

from __future__ import annotations

from enum import IntEnum


class StateIndex(IntEnum):
    X = 0
    Y = 1
    HEADING = 2
    VELOCITY_X = 3
    VELOCITY_Y = 4
    ACCELERATION_X = 5
    ACCELERATION_Y = 6
    STEERING_ANGLE = 7
    STEERING_RATE = 8
    ANGULAR_VELOCITY = 9
    ANGULAR_ACCELERATION = 10


STATE_SIZE = len(StateIndex)
"""11 numbers per simulated state."""
LOGGED_STATE_SIZE = StateIndex.ACCELERATION_Y + 1
"""A scene's logged ego states hold the first 7: pose, velocity, acceleration."""
