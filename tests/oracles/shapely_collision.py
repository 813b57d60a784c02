#!/usr/bin/env python3
"""Oracle for momad's planning collision geometry: the reference's `get_yaw` / `check_collision`
(SparseDrive / MomAD `planning_eval.py`, with torch replaced by numpy) evaluated with shapely.

Usage: shapely_collision.py IN.json OUT.json

IN.json: {"pairs": [[[x, y, l, w, yaw], [x, y, l, w, yaw]], ...],
          "trajectories": [{"traj": [[x, y], ...], "boxes": [[[x, y, l, w, yaw], ...], ...]}, ...]}
OUT.json: {"pairs": [bool, ...], "trajectories": [[bool per step], ...]}
Boxes are [x, y, length along yaw, width, yaw]; `boxes[k]` are the GT boxes of step k.
"""

import json
import sys

import numpy as np
from shapely.geometry import Polygon

EGO_LENGTH = 4.084
EGO_WIDTH = 1.85


def box3d_to_corners(box):
    """The reference's box3d_to_corners(..)[[0, 3, 7, 4], :2] for one [x, y, l, w, yaw] box."""
    corners_norm = np.stack(np.unravel_index(np.arange(8), [2] * 3), axis=1)
    corners_norm = corners_norm[[0, 1, 3, 2, 4, 5, 7, 6]] - np.array([0.5, 0.5, 0.5])
    x, y, l, w, yaw = box
    corners = np.array([l, w, 1.0])[None] * corners_norm
    rot = np.eye(3)
    rot[0, 0], rot[0, 1], rot[1, 0], rot[1, 1] = np.cos(yaw), -np.sin(yaw), np.sin(yaw), np.cos(yaw)
    corners = (rot[None] @ corners[..., None]).squeeze(-1) + np.array([x, y, 0.0])
    return corners[[0, 3, 7, 4], :2]


def polygon(box):
    return Polygon([(p[0], p[1]) for p in box3d_to_corners(box)])


def get_yaw(traj):
    traj = np.asarray(traj, dtype=np.float64)
    if np.linalg.norm(traj[-1] - traj[0]) < 0.5:
        return np.ones(traj.shape[0]) * np.pi / 2
    traj_cat = np.concatenate([np.zeros((1, 2)), traj], axis=0)
    yaw = np.zeros(traj.shape[0] + 1)
    yaw[1:-1] = np.arctan2(traj_cat[2:, 1] - traj_cat[:-2, 1], traj_cat[2:, 0] - traj_cat[:-2, 0])
    yaw[-1] = np.arctan2(traj_cat[-1, 1] - traj_cat[-2, 1], traj_cat[-1, 0] - traj_cat[-2, 0])
    return yaw[1:]


def trajectory_collisions(traj, boxes):
    yaw = get_yaw(traj)
    out = []
    for t, (p, a) in enumerate(zip(traj, yaw)):
        ego = [p[0] + 0.5 * np.cos(a), p[1] + 0.5 * np.sin(a), EGO_LENGTH, EGO_WIDTH, a]
        step = boxes[t] if t < len(boxes) else []
        ego_poly = polygon(ego)
        out.append(any(ego_poly.intersects(polygon(b)) for b in step))
    return out


def main() -> int:
    with open(sys.argv[1]) as f:
        data = json.load(f)
    result = {
        "pairs": [bool(polygon(a).intersects(polygon(b))) for a, b in data["pairs"]],
        "trajectories": [trajectory_collisions(t["traj"], t["boxes"]) for t in data["trajectories"]],
    }
    with open(sys.argv[2], "w") as f:
        json.dump(result, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
