"""Small SE(2) helpers shared by the simulation, the scorer and the generators."""

from __future__ import annotations

from enum import IntEnum

import numba
import numpy as np

from navplan.data.constants import EGO_HALF_LENGTH, EGO_HALF_WIDTH, REAR_AXLE_TO_CENTER


class PoseIndex(IntEnum):
    """A pose's numbers [..., 3] (tuplan's `SE2Index`); a point's are its first two."""

    X = 0
    Y = 1
    HEADING = 2


XY = slice(PoseIndex.X, PoseIndex.Y + 1)
"""A pose's or a state's position."""


class BoxIndex(IntEnum):
    """The rows of an oriented box [..., 5, 2] (tuplan's `BBCoordsIndex`): four corners, then the centre."""

    FRONT_LEFT = 0
    REAR_LEFT = 1
    REAR_RIGHT = 2
    FRONT_RIGHT = 3
    CENTER = 4


BOX_CORNERS = slice(BoxIndex.FRONT_LEFT, BoxIndex.FRONT_RIGHT + 1)
"""A box's four corners, in order around it."""


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """NAVSIM's `normalize_angle`: atan2(sin, cos), into [-pi, pi]."""
    return np.arctan2(np.sin(angle), np.cos(angle))


def principal_value(angle: np.ndarray) -> np.ndarray:
    """nuPlan's `principal_value`: (a + pi) mod 2 pi - pi, into [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def relative_to_absolute(origin: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Ego-frame poses [..., 3] -> global, as nuPlan's `relative_to_absolute_poses` (matrix product)."""
    x0, y0, h0 = origin[0], origin[1], origin[2]
    c0, s0 = np.cos(h0), np.sin(h0)
    c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    out = np.empty(poses.shape, dtype=np.float64)
    out[..., 0] = c0 * poses[..., 0] + -s0 * poses[..., 1] + x0
    out[..., 1] = s0 * poses[..., 0] + c0 * poses[..., 1] + y0
    out[..., 2] = np.arctan2(s0 * c + c0 * s, c0 * c + -s0 * s)
    return out


def absolute_to_relative(origin: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Global poses [..., 3] -> the ego frame of `origin` (x forward, y left)."""
    dx, dy = poses[..., 0] - origin[0], poses[..., 1] - origin[1]
    c, s = np.cos(origin[2]), np.sin(origin[2])
    out = np.empty(poses.shape, dtype=np.float64)
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    out[..., 2] = wrap_angle(poses[..., 2] - origin[2])
    return out


def ego_corners(x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Pacifica footprint from rear-axle poses: [..., 5, 2] = FL, RL, RR, FR, centre (BBCoordsIndex).

    Mirrors NAVSIM's `translate_lon_and_lat` term by term (cos(h + pi/2), not -sin h), so corner
    coordinates agree with upstream to the last bit where the map tests hit polygon edges.
    """
    c, s = np.cos(heading), np.sin(heading)
    cl, sl = np.cos(heading + np.pi / 2), np.sin(heading + np.pi / 2)
    cx = x + (0.0 * cl + REAR_AXLE_TO_CENTER * c)
    cy = y + (0.0 * sl + REAR_AXLE_TO_CENTER * s)
    return box_corners(cx, cy, c, s, EGO_HALF_LENGTH, EGO_HALF_WIDTH, cl, sl)


def box_corners(cx, cy, c, s, half_length, half_width, cl=None, sl=None) -> np.ndarray:
    """Oriented boxes [..., 5, 2]: FL, RL, RR, FR, centre."""
    if cl is None:
        cl, sl = -s, c
    lon_x, lon_y = half_length * c, half_length * s
    lat_x, lat_y = half_width * cl, half_width * sl
    out = np.empty(np.broadcast(cx, c, half_length).shape + (5, 2), dtype=np.float64)
    out[..., 0, 0], out[..., 0, 1] = cx + (lat_x + lon_x), cy + (lat_y + lon_y)
    out[..., 1, 0], out[..., 1, 1] = cx + (lat_x - lon_x), cy + (lat_y - lon_y)
    out[..., 2, 0], out[..., 2, 1] = cx + (-lat_x - lon_x), cy + (-lat_y - lon_y)
    out[..., 3, 0], out[..., 3, 1] = cx + (-lat_x + lon_x), cy + (-lat_y + lon_y)
    out[..., 4, 0], out[..., 4, 1] = cx, cy
    return out


@numba.njit(cache=True)
def _ego_boxes(x, y, heading, rear_to_center, half_length, half_width):
    n = x.shape[0]
    out = np.empty((n, 5, 2))
    for i in range(n):
        c, s = np.cos(heading[i]), np.sin(heading[i])
        cl, sl = np.cos(heading[i] + np.pi / 2), np.sin(heading[i] + np.pi / 2)
        cx = x[i] + (0.0 * cl + rear_to_center * c)
        cy = y[i] + (0.0 * sl + rear_to_center * s)
        lon_x, lon_y = half_length * c, half_length * s
        lat_x, lat_y = half_width * cl, half_width * sl
        out[i, 0, 0], out[i, 0, 1] = cx + (lat_x + lon_x), cy + (lat_y + lon_y)
        out[i, 1, 0], out[i, 1, 1] = cx + (lat_x - lon_x), cy + (lat_y - lon_y)
        out[i, 2, 0], out[i, 2, 1] = cx + (-lat_x - lon_x), cy + (-lat_y - lon_y)
        out[i, 3, 0], out[i, 3, 1] = cx + (-lat_x + lon_x), cy + (-lat_y + lon_y)
        out[i, 4, 0], out[i, 4, 1] = cx, cy
    return out


def ego_boxes(states: np.ndarray) -> np.ndarray:
    """`ego_corners` of simulated states [..., 11] (x, y, heading first): [..., 5, 2], compiled,
    the same operations in the same order."""
    flat = states.reshape(-1, states.shape[-1])
    out = _ego_boxes(
        np.ascontiguousarray(flat[:, 0]),
        np.ascontiguousarray(flat[:, 1]),
        np.ascontiguousarray(flat[:, 2]),
        REAR_AXLE_TO_CENTER,
        EGO_HALF_LENGTH,
        EGO_HALF_WIDTH,
    )
    return out.reshape(states.shape[:-1] + (5, 2))
