"""`render_mode="rgb_array"`: a bird's-eye view of the scene, the plan and its simulated rollout.

Drawn with Pillow (no display, no matplotlib figure per frame). Colours: road grey, route blue,
lane centrelines white, vehicles navy, pedestrians and cyclists orange, static objects brown,
red-light lanes red, ego green, human future yellow dots, plan red dots, rollout magenta line.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from PIL import Image, ImageDraw

from navplan.envs.atomic import atomic_path
from navplan.envs.bev_raster import VULNERABLE, EgoCanvas, agent_boxes
from navplan.envs.geometry import absolute_to_relative, ego_corners
from navplan.envs.scoring.cache import ScoringCache

BACKGROUND = (32, 36, 40)
ROAD = (96, 96, 96)
ROUTE = (70, 110, 170)
CENTERLINE = (200, 200, 200)
RED_LIGHT = (200, 40, 40)
VEHICLE = (40, 60, 160)
VULNERABLE_COLOUR = (240, 140, 30)
STATIC_COLOUR = (140, 100, 60)
EGO = (40, 200, 90)
HUMAN = (240, 220, 60)
PLAN = (230, 50, 50)
ROLLOUT = (230, 60, 230)


def render_scene(
    cache: ScoringCache,
    plan: Optional[np.ndarray] = None,
    rollout: Optional[np.ndarray] = None,
    pixels: int = 400,
    meters_per_pixel: float = 0.25,
) -> np.ndarray:
    """uint8 image [pixels, pixels, 3]. `plan` [8, 3] ego frame; `rollout` [S, >=3] global states."""
    scene = cache.scene
    canvas = EgoCanvas(scene.ego, pixels, meters_per_pixel)
    image = Image.new("RGB", (pixels, pixels), BACKGROUND)
    draw = ImageDraw.Draw(image)
    route = set(cache.route_lane_ids)
    red = {lid for lid, lights in zip(scene.traffic_light_ids, scene.traffic_light_red) if lights.size and lights[0]}
    for block in scene.map.roadblocks:
        draw.polygon(canvas.pixels_of(canvas.local(block.polygon)), fill=ROAD)
    for area in scene.map.carpark_areas:
        draw.polygon(canvas.pixels_of(canvas.local(area.polygon)), fill=ROAD)
    for lane in scene.map.lanes:
        if lane.id in route or lane.id in red:
            draw.polygon(canvas.pixels_of(canvas.local(lane.polygon)), fill=RED_LIGHT if lane.id in red else ROUTE)
    for lane in scene.map.lanes:
        draw.line(canvas.pixels_of(canvas.local(lane.centerline)), fill=CENTERLINE, width=1)
    corners, categories = agent_boxes(scene)
    for box, category in zip(corners, categories):
        colour = VEHICLE if category == 0 else VULNERABLE_COLOUR if category in VULNERABLE else STATIC_COLOUR
        draw.polygon(canvas.pixels_of(canvas.local(box)), fill=colour, outline=(0, 0, 0))
    ego = ego_corners(np.zeros(1), np.zeros(1), np.zeros(1))[0, :4]
    draw.polygon(canvas.pixels_of(ego), fill=EGO, outline=(0, 0, 0))
    radius = max(1.5, 0.4 / meters_per_pixel)
    if scene.human_future is not None:
        _dots(draw, canvas.pixels_of(scene.human_future[:, :2]), HUMAN, radius * 0.8)
    if rollout is not None:
        local = absolute_to_relative(scene.ego[:3], np.asarray(rollout)[:, :3])[:, :2]
        draw.line(canvas.pixels_of(local), fill=ROLLOUT, width=max(1, int(round(radius))))
    if plan is not None:
        points = canvas.pixels_of(np.asarray(plan)[:, :2])
        draw.line([canvas.pixels_of(np.zeros((1, 2)))[0]] + points, fill=PLAN, width=1)
        _dots(draw, points, PLAN, radius)
    return np.asarray(image, dtype=np.uint8)


def _dots(draw: ImageDraw.ImageDraw, points, colour, radius: float) -> None:
    for col, row in points:
        draw.ellipse((col - radius, row - radius, col + radius, row + radius), fill=colour)


def write_png(image: np.ndarray, path) -> None:
    """Write an RGB array atomically as PNG."""
    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(image).save(tmp, format="PNG")
