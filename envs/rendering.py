"""`render_mode="rgb_array"` and `navplan render`: a bird's-eye view of the scene, its plans, their
simulated rollouts and what they scored.

Drawn with Pillow (no display, no matplotlib figure per frame), in the ego frame (x up the image).
Road grey, route blue, lane centrelines white, red-light lanes red; agents now filled (vehicles
navy, pedestrians and cyclists orange, static objects brown) and where the log has them at 1, 2, 3
and 4 s as fading outlines; ego green; the human future yellow rings over the plans. Each plan gets
its own colour (none red-light red): its poses as dots, its rollout as a line, a red ring and cross,
drawn last, where its rollout first collides at fault (NC < 1), and a legend line with its PDMS (v1)
or EPDMS (v2); the legend names every colour.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from navplan.core.atomic import atomic_path
from navplan.data.geometry import absolute_to_relative, ego_corners
from navplan.data.scene import drivable_areas
from navplan.envs.bev_raster import VULNERABLE, EgoCanvas, agent_boxes
from navplan.scoring.cache import ScoringCache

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
PLAN_COLOURS = (
    (60, 220, 230),
    (230, 60, 230),
    (170, 120, 255),
    (150, 230, 80),
    (255, 130, 190),
)  # none is red-light red
COLLISION = (255, 40, 40)
FUTURE_SECONDS = (1.0, 2.0, 3.0, 4.0)  # agent outlines drawn at these times, fading
STEP_S = 0.1  # the rollout's step


@dataclass(frozen=True)
class DrawnPlan:
    """A plan to draw: 8 ego-frame poses, optionally its simulated rollout [S, >=3] (global), its
    score and the rollout step of its first at-fault collision."""

    label: str
    plan: np.ndarray
    rollout: np.ndarray | None = None
    score: float | None = None
    collision_step: float | None = None


def drawn_plan(label: str, plan: np.ndarray, scores, index: int = 0) -> DrawnPlan:
    """A `DrawnPlan` from the scorer's `Scores` of that plan (row `index`)."""
    collided = scores.NC[index] < 1 and scores.collision_step is not None and np.isfinite(scores.collision_step[index])
    return DrawnPlan(
        label,
        np.asarray(plan),
        scores.states[index],
        float(scores.reward[index]),
        float(scores.collision_step[index]) if collided else None,
    )


def render_scene(
    cache: ScoringCache,
    plans: Sequence[DrawnPlan] = (),
    pixels: int = 400,
    meters_per_pixel: float = 0.25,
    legend: bool = True,
    score_name: str = "PDMS",
) -> np.ndarray:
    """uint8 image [pixels, pixels, 3] of the scene and `plans`."""
    scene = cache.scene
    canvas = EgoCanvas(scene.ego, pixels, meters_per_pixel)
    image = Image.new("RGBA", (pixels, pixels), BACKGROUND + (255,))
    draw = ImageDraw.Draw(image)
    route = set(cache.route_lane_ids)
    red = {
        lid
        for lid, lights in zip(scene.traffic_light_ids, scene.traffic_light_red, strict=False)
        if lights.size and lights[0]
    }
    for block in scene.map.roadblocks:
        draw.polygon(canvas.pixels_of(canvas.local(block.polygon)), fill=ROAD)
    for area in drivable_areas(scene.map):
        draw.polygon(canvas.pixels_of(canvas.local(area.polygon)), fill=ROAD)
    for lane in scene.map.lanes:
        if lane.id in route or lane.id in red:
            draw.polygon(canvas.pixels_of(canvas.local(lane.polygon)), fill=RED_LIGHT if lane.id in red else ROUTE)
    for lane in scene.map.lanes:
        if len(lane.centerline) >= 2:  # a metric cache's lanes have none
            draw.line(canvas.pixels_of(canvas.local(lane.centerline)), fill=CENTERLINE, width=1)
    image = _agents_over_time(image, canvas, scene)
    draw = ImageDraw.Draw(image)
    ego = ego_corners(np.zeros(1), np.zeros(1), np.zeros(1))[0, :4]
    draw.polygon(canvas.pixels_of(ego), fill=EGO, outline=(0, 0, 0))
    radius = max(1.5, 0.4 / meters_per_pixel)
    marks = []
    for colour, drawn in zip(_colours(len(plans)), plans, strict=False):
        if drawn.rollout is not None:
            local = absolute_to_relative(scene.ego[:3], np.asarray(drawn.rollout)[:, :3])[:, :2]
            draw.line(canvas.pixels_of(local), fill=colour, width=max(1, int(round(radius * 0.6))))
            if drawn.collision_step is not None:
                marks.append(canvas.pixels_of(local[int(drawn.collision_step)][None])[0])
        points = canvas.pixels_of(np.asarray(drawn.plan)[:, :2])
        draw.line([canvas.pixels_of(np.zeros((1, 2)))[0]] + points, fill=colour, width=1)
        _dots(draw, points, colour, radius)
    if scene.human_future is not None:  # over the plans, as rings: a plan on the human's path hides neither
        _rings(draw, canvas.pixels_of(scene.human_future[:, :2]), HUMAN, radius * 1.4)
    for point in marks:  # on top of everything
        _collision_mark(draw, point, radius * 3)
    if legend:
        _legend(draw, plans, score_name, scene.human_future is not None)
    return np.asarray(image.convert("RGB"), dtype=np.uint8)


def _colours(count: int) -> list[tuple[int, int, int]]:
    return [PLAN_COLOURS[i % len(PLAN_COLOURS)] for i in range(count)]


def _agent_colour(category: int) -> tuple[int, int, int]:
    return VEHICLE if category == 0 else VULNERABLE_COLOUR if category in VULNERABLE else STATIC_COLOUR


def _agents_over_time(image: Image.Image, canvas: EgoCanvas, scene) -> Image.Image:
    """Each visible agent filled where it is now and outlined, fading, where the log has it later."""
    overlay = Image.new("RGBA", image.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(overlay)
    times = np.asarray(scene.agent_times)
    for seconds in sorted(FUTURE_SECONDS, reverse=True):
        steps = np.flatnonzero(np.abs(times - seconds) < 1e-6)
        if not len(steps):
            continue
        alpha = int(200 * (1.0 - seconds / 5.0))
        for box, category in zip(*agent_boxes(scene, int(steps[0])), strict=False):
            draw.polygon(canvas.pixels_of(canvas.local(box)), outline=_agent_colour(int(category)) + (alpha,))
    image = Image.alpha_composite(image, overlay)
    draw = ImageDraw.Draw(image)
    for box, category in zip(*agent_boxes(scene), strict=False):
        draw.polygon(canvas.pixels_of(canvas.local(box)), fill=_agent_colour(int(category)), outline=(0, 0, 0))
    return image


def _collision_mark(draw: ImageDraw.ImageDraw, point, size: float) -> None:
    col, row = point
    draw.ellipse((col - size, row - size, col + size, row + size), outline=COLLISION, width=2)
    draw.line((col - size, row - size, col + size, row + size), fill=COLLISION, width=2)
    draw.line((col - size, row + size, col + size, row - size), fill=COLLISION, width=2)


def _legend(draw: ImageDraw.ImageDraw, plans: Sequence[DrawnPlan], score_name: str, human: bool) -> None:
    font = ImageFont.load_default(size=11)  # the scalable font: the bitmap one drops spaces ("PDMS0.833")
    entries = [
        (EGO, "ego"),
        (VEHICLE, "vehicles now, fading at 1-4 s"),
        (VULNERABLE_COLOUR, "pedestrians, cyclists"),
        (STATIC_COLOUR, "static objects (cones, barriers)"),
        (ROUTE, "route lanes"),
        (RED_LIGHT, "lane behind a red light"),
    ] + ([(HUMAN, "human future (rings)")] if human else [])
    for colour, drawn in zip(_colours(len(plans)), plans, strict=False):
        text = drawn.label + ("" if drawn.score is None else f": {score_name} {drawn.score:.3f}")
        if drawn.collision_step is not None:
            text += f", collides at {drawn.collision_step * STEP_S:.1f} s (red X)"
        entries.append((colour, text))
    line = 12
    width = 12 + max(int(draw.textlength(text, font=font)) for _, text in entries) + 8
    draw.rectangle((4, 4, 4 + width, 8 + line * len(entries)), fill=(0, 0, 0))
    for n, (colour, text) in enumerate(entries):
        top = 7 + n * line
        draw.rectangle((8, top + 2, 15, top + 9), fill=colour)
        draw.text((19, top), text, fill=(235, 235, 235), font=font)


def _rings(draw: ImageDraw.ImageDraw, points, colour, radius: float) -> None:
    for col, row in points:
        draw.ellipse((col - radius, row - radius, col + radius, row + radius), outline=colour, width=1)


def _dots(draw: ImageDraw.ImageDraw, points, colour, radius: float) -> None:
    for col, row in points:
        draw.ellipse((col - radius, row - radius, col + radius, row + radius), fill=colour)


def write_png(image: np.ndarray, path) -> None:
    """Write an RGB array atomically as PNG."""
    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(image).save(tmp, format="PNG")
