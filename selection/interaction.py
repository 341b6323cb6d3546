"""Plan-scene interaction features for the trajectory scorer: what PDMS's sub-scores depend on,
measured between a candidate plan and the observation (never the true future), in torch so the
scorer computes them in its forward pass.

Per plan pose (t = 0.5 .. 4 s), against the agents extrapolated at constant velocity (the
observation's x, y, heading, vx, vy, length, width): the smallest box clearance to an agent ahead
and to one behind (separating-axis gaps between the ego box and each agent box's bounding box in
the plan pose's frame; negative = overlap), the same ahead with the ego pushed forward by 0.5 s
and 1 s of its own speed (TTC's projection), the number of overlapping agents; against the map:
the distance from the ego centre to the nearest lane / connector point and to the nearest on-route
one, and the cosine between the plan heading and that lane's direction. Per plan: progress along
the route, path length, extreme longitudinal / lateral accelerations, jerk and yaw rate, and the
ego speed now. Distances are clipped to [-5, 20] m and scaled by 1/10.
"""

from __future__ import annotations

import numpy as np
import torch

from navplan.data.constants import (
    EGO_HALF_LENGTH,
    EGO_HALF_WIDTH,
    PLAN_INTERVAL_S,
    REAR_AXLE_TO_CENTER,
)

PER_POSE = 8
PER_PLAN = 7
FEATURES = 8 * PER_POSE + PER_PLAN
FAR = 20.0


def _scaled(distance: torch.Tensor) -> torch.Tensor:
    return distance.clamp(-5.0, FAR) / 10.0


def _agent_clearance(obs: dict[str, torch.Tensor], plans: torch.Tensor) -> dict[str, torch.Tensor]:
    """[B, C, T] clearances ahead / behind / projected, and overlap counts."""
    agents, mask = obs["agents"], obs["agents_mask"] > 0.5  # [B, N, 15], [B, N]
    t = PLAN_INTERVAL_S * torch.arange(1, plans.shape[2] + 1, dtype=plans.dtype)  # [T]
    ax = agents[:, None, None, :, 0] + agents[:, None, None, :, 4] * t[None, None, :, None]  # [B, 1, T, N]
    ay = agents[:, None, None, :, 1] + agents[:, None, None, :, 5] * t[None, None, :, None]
    px, py, ph = (plans[..., k, None] for k in range(3))  # [B, C, T, 1]
    cos_p, sin_p = torch.cos(ph), torch.sin(ph)
    cx, cy = px + REAR_AXLE_TO_CENTER * cos_p, py + REAR_AXLE_TO_CENTER * sin_p  # ego box centre
    rx, ry = ax - cx, ay - cy
    dx, dy = cos_p * rx + sin_p * ry, -sin_p * rx + cos_p * ry  # agent centre in the plan pose's frame
    cos_a, sin_a = agents[:, None, None, :, 2], agents[:, None, None, :, 3]
    cos_d, sin_d = (cos_a * cos_p + sin_a * sin_p).abs(), (sin_a * cos_p - cos_a * sin_p).abs()
    half_l, half_w = agents[:, None, None, :, 6] / 2, agents[:, None, None, :, 7] / 2
    ext_x, ext_y = cos_d * half_l + sin_d * half_w, sin_d * half_l + cos_d * half_w
    gap_y = dy.abs() - (EGO_HALF_WIDTH + ext_y)
    far = torch.full_like(dx, 1e3)
    valid = mask[:, None, None, :]

    def clearance(shift: torch.Tensor | float, where: torch.Tensor) -> torch.Tensor:
        gap = torch.maximum((dx - shift).abs() - (EGO_HALF_LENGTH + ext_x), gap_y)
        return torch.where(valid & where, gap, far).amin(-1)

    # [B, C, T, 1]
    step = torch.diff(plans[..., :2], dim=2, prepend=torch.zeros_like(plans[..., :1, :2])).norm(dim=-1, keepdim=True)
    speed = step / PLAN_INTERVAL_S
    ahead, behind = dx > 0, dx <= 0
    overlap = torch.maximum(dx.abs() - (EGO_HALF_LENGTH + ext_x), gap_y) < 0
    return {
        "ahead": clearance(0.0, ahead),
        "behind": clearance(0.0, behind),
        "ttc_05": clearance(0.5 * speed, ahead),
        "ttc_10": clearance(1.0 * speed, ahead),
        "overlaps": (overlap & valid).sum(-1).to(plans.dtype),
    }


def _map_terms(obs: dict[str, torch.Tensor], plans: torch.Tensor) -> dict[str, torch.Tensor]:
    """[B, C, T] distance to the nearest lane point, to the nearest on-route one, heading agreement."""
    lines, mask = obs["map_polylines"], obs["map_mask"] > 0.5  # [B, M, P, 2], [B, M]
    on_route = (obs["map_attributes"][..., 0] > 0.5) & mask
    b, m, p, _ = lines.shape
    points = lines.reshape(b, 1, 1, m * p, 2)
    direction = torch.diff(lines, dim=2, append=lines[:, :, -1:] + (lines[:, :, -1:] - lines[:, :, -2:-1]))
    heading = torch.atan2(direction[..., 1], direction[..., 0]).reshape(b, 1, 1, m * p)
    ph = plans[..., 2]
    centre = plans[..., :2] + REAR_AXLE_TO_CENTER * torch.stack([torch.cos(ph), torch.sin(ph)], -1)
    distance = (centre[..., None, :] - points).norm(dim=-1)  # [B, C, T, M * P]
    big = torch.full_like(distance, 1e3)
    any_lane = mask[:, None, None, :, None].expand(b, 1, 1, m, p).reshape(b, 1, 1, m * p)
    route = on_route[:, None, None, :, None].expand(b, 1, 1, m, p).reshape(b, 1, 1, m * p)
    lane_distance = torch.where(any_lane, distance, big)
    nearest = lane_distance.argmin(-1, keepdim=True)
    agreement = torch.cos(ph - torch.gather(heading.expand_as(distance), -1, nearest).squeeze(-1))
    has_lane = any_lane.any(-1)
    return {
        "lane": lane_distance.amin(-1),
        "route": torch.where(route, distance, big).amin(-1),
        "agreement": torch.where(has_lane, agreement, torch.ones_like(agreement)),
    }


def _plan_terms(obs: dict[str, torch.Tensor], plans: torch.Tensor) -> torch.Tensor:
    """[B, C, PER_PLAN]: route progress, path length, kinematic extremes, ego speed now."""
    dt = PLAN_INTERVAL_S
    xy = torch.cat([torch.zeros_like(plans[..., :1, :2]), plans[..., :2]], dim=2)  # from the ego now
    velocity = torch.diff(xy, dim=2) / dt  # [B, C, T, 2]
    heading = plans[..., 2]
    lon = velocity[..., 0] * torch.cos(heading) + velocity[..., 1] * torch.sin(heading)
    acc = torch.diff(lon, dim=2) / dt
    yaw_rate = torch.diff(torch.cat([torch.zeros_like(heading[..., :1]), heading], dim=2), dim=2) / dt
    yaw_rate = torch.atan2(torch.sin(yaw_rate * dt), torch.cos(yaw_rate * dt)) / dt
    lateral = lon * yaw_rate
    jerk = torch.diff(acc, dim=2) / dt
    route = obs["route"][..., :2]  # [B, R, 2]
    spacing = (route[:, 1:] - route[:, :-1]).norm(dim=-1).mean(-1).clamp(min=1e-3)  # [B]
    end = plans[..., -1, :2]  # [B, C, 2]
    index = (end[:, :, None, :] - route[:, None]).norm(dim=-1).argmin(-1).to(plans.dtype)  # [B, C]
    speed_now = obs["ego_status"][..., 4:6].norm(dim=-1)[:, None].expand_as(index)
    path = torch.diff(xy, dim=2).norm(dim=-1).sum(-1)
    terms = [
        index * spacing[:, None] / 40.0,
        path / 40.0,
        acc.amax(-1) / 5,
        acc.amin(-1) / 5,
        lateral.abs().amax(-1) / 5,
        jerk.abs().amax(-1) / 10,
        speed_now / 10,
    ]
    return torch.stack(terms, dim=-1).clamp(-10.0, 10.0)


def interaction_features(obs: dict[str, torch.Tensor], plans: torch.Tensor) -> torch.Tensor:
    """obs [B, ...], plans [B, C, T, 3] (metres, ego frame) -> [B, C, FEATURES]."""
    plans = plans.to(torch.float32)
    agents = _agent_clearance(obs, plans)
    lanes = _map_terms(obs, plans)
    per_pose = torch.stack(
        [
            _scaled(agents["ahead"]),
            _scaled(agents["behind"]),
            _scaled(agents["ttc_05"]),
            _scaled(agents["ttc_10"]),
            agents["overlaps"].clamp(max=3.0),
            _scaled(lanes["lane"]),
            _scaled(lanes["route"]),
            lanes["agreement"],
        ],
        dim=-1,
    )
    return torch.cat([per_pose.flatten(2), _plan_terms(obs, plans)], dim=-1)


def interaction_features_numpy(obs: dict, plans: np.ndarray) -> np.ndarray:
    """numpy in, numpy out: obs [B, ...] (the BEV raster is not needed), plans [B, C, T, 3] -> [B, C, FEATURES]."""
    tensors = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in obs.items() if k != "bev"}
    return interaction_features(tensors, torch.as_tensor(plans, dtype=torch.float32)).numpy()
