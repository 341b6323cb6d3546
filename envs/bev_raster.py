"""A bird's-eye-view raster of a scene in the ego frame, for the image backbones.

Channels (values in [0, 1]) are drawn with Pillow's polygon fill; the ego rear axle sits on the
image's vertical centre line, a quarter of the height from the bottom, x (forward) pointing up.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from navplan.data.constants import AGENT_HISTORY_TIMES
from navplan.data.geometry import absolute_to_relative, box_corners
from navplan.data.scene import Scene, drivable_areas, history_slots
from navplan.scoring.cache import ScoringCache

HISTORY_CHANNELS = ("agents_-0.5s", "agents_-1.0s", "agents_-1.5s", "agents_-2.0s")
"""Every visible agent's box at each past keyframe: the motion a single frame cannot show."""
CHANNELS = ("drivable", "route", "centerlines", "vehicles", "vulnerable", "static", "red_lights", *HISTORY_CHANNELS)
VULNERABLE = (1, 2)  # pedestrian, bicycle
STATIC = (3, 4, 5, 6)


class EgoCanvas:
    """Maps ego-frame metres to pixels of a square image: x forward = up, y left = left."""

    def __init__(self, ego: np.ndarray, pixels: int, meters_per_pixel: float):
        self.ego = np.asarray(ego[:3], dtype=np.float64)
        self.pixels = pixels
        self.scale = 1.0 / meters_per_pixel
        self.row0 = 0.75 * pixels
        self.col0 = 0.5 * pixels

    def local(self, xy: np.ndarray) -> np.ndarray:
        """Global points [N, 2] -> ego frame."""
        poses = np.column_stack([xy, np.zeros(len(xy))])
        return absolute_to_relative(self.ego, poses)[:, :2]

    def pixels_of(self, local_xy: np.ndarray) -> list[tuple[float, float]]:
        """Ego-frame points [N, 2] -> Pillow (column, row) tuples."""
        cols = self.col0 - local_xy[:, 1] * self.scale
        rows = self.row0 - local_xy[:, 0] * self.scale
        return list(zip(cols.tolist(), rows.tolist(), strict=False))


def agent_boxes(
    scene: Scene, step: int = 0, visible_only: bool = True, history: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Global corners [A, 4, 2] and categories [A] of the agents valid at keyframe `step` (of the
    scene's agent history with `history`, where the visible agents are those visible now)."""
    if not scene.num_agents:
        return np.zeros((0, 4, 2)), np.zeros(0, int)
    valid, all_poses = (
        (scene.agent_history_valid, scene.agent_history_poses) if history else (scene.agent_valid, scene.agent_poses)
    )
    keep = valid[:, step].copy()
    if visible_only and scene.agent_occluded is not None:
        keep &= ~scene.agent_occluded
    poses, sizes = all_poses[keep, step], scene.agent_sizes[keep]
    corners = box_corners(
        poses[:, 0], poses[:, 1], np.cos(poses[:, 2]), np.sin(poses[:, 2]), sizes[:, 0] / 2, sizes[:, 1] / 2
    )
    return corners[:, :4], scene.agent_categories[keep]


def rasterize(cache: ScoringCache, pixels: int, meters_per_pixel: float) -> np.ndarray:
    """[len(CHANNELS), pixels, pixels] float32 raster of the scene at t = 0."""
    scene = cache.scene
    canvas = EgoCanvas(scene.ego, pixels, meters_per_pixel)
    layers = {name: Image.new("L", (pixels, pixels), 0) for name in CHANNELS}
    draw = {name: ImageDraw.Draw(image) for name, image in layers.items()}
    route = set(cache.route_lane_ids)
    red = {
        lid
        for lid, lights in zip(scene.traffic_light_ids, scene.traffic_light_red, strict=False)
        if lights.size and lights[0]
    }
    for block in scene.map.roadblocks:
        draw["drivable"].polygon(canvas.pixels_of(canvas.local(block.polygon)), fill=255)
    for area in drivable_areas(scene.map):
        draw["drivable"].polygon(canvas.pixels_of(canvas.local(area.polygon)), fill=255)
    for lane in scene.map.lanes:
        polygon = canvas.pixels_of(canvas.local(lane.polygon))
        if lane.id in route:
            draw["route"].polygon(polygon, fill=255)
        if lane.id in red:
            draw["red_lights"].polygon(polygon, fill=255)
        if len(lane.centerline) >= 2:  # a metric cache's lanes have none
            draw["centerlines"].line(canvas.pixels_of(canvas.local(lane.centerline)), fill=255, width=1)
    corners, categories = agent_boxes(scene)
    for box, category in zip(corners, categories, strict=False):
        name = "vehicles" if category == 0 else "vulnerable" if category in VULNERABLE else "static"
        draw[name].polygon(canvas.pixels_of(canvas.local(box)), fill=255)
    for slot, index in history_slots(scene, AGENT_HISTORY_TIMES):
        name = HISTORY_CHANNELS[len(HISTORY_CHANNELS) - 1 - slot]  # slots run oldest first
        for box in agent_boxes(scene, index, history=True)[0]:
            draw[name].polygon(canvas.pixels_of(canvas.local(box)), fill=255)
    return np.stack([np.asarray(layers[name], dtype=np.float32) / 255.0 for name in CHANNELS])
