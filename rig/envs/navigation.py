"""Multiworld's multi-object 2-D point navigation, drawn with numpy (no physics engine).

The point moves by the action (a position delta) inside the arena [-4, 4]^2. Up to three of the four
sides of a square of half-size 1.5 are walls; a wall blocks the point as a box inflated by the ball
radius. Observations are 48x48x3 uint8 images; the goal is never drawn in them.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

ARENA = 4.0
BALL_RADIUS = 1.2
IMAGE_SIZE = 48
WALL_HALF_SIZE = 1.5
WALL_THICKNESS = 0.1
SUCCESS_RADIUS = 0.5  # multiworld's Point2DEnv target_radius
POINT_COLOR = np.array([0, 0, 255], dtype=np.uint8)

# The four sides as boxes (x0, x1, y0, y1): left, right, bottom, top.
_H, _T = WALL_HALF_SIZE, WALL_THICKNESS / 2
WALL_BOXES = np.array(
    [
        [-_H - _T, -_H + _T, -_H, _H],
        [_H - _T, _H + _T, -_H, _H],
        [-_H, _H, -_H - _T, -_H + _T],
        [-_H, _H, _H - _T, _H + _T],
    ]
)
# What the point's centre may not enter: each wall inflated by the ball radius.
BLOCKED_BOXES = WALL_BOXES + np.array([-BALL_RADIUS, BALL_RADIUS, -BALL_RADIUS, BALL_RADIUS])

# Pixel centres in world coordinates; the image spans [-(4 + r), 4 + r], row 0 at the top.
_EXTENT = ARENA + BALL_RADIUS
_PIXEL = 2 * _EXTENT / IMAGE_SIZE
_CENTRES = -_EXTENT + _PIXEL * (np.arange(IMAGE_SIZE) + 0.5)
_PX_X = _CENTRES[None, :]  # columns, left to right
_PX_Y = _CENTRES[::-1, None]  # rows, top to bottom


def _wall_pixels() -> np.ndarray:
    """Boolean masks (4, 48, 48) of the wall sides, at least one pixel thick."""
    half = max(WALL_THICKNESS / 2, _PIXEL / 2)
    masks = []
    for x0, x1, y0, y1 in WALL_BOXES:
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        hx, hy = max((x1 - x0) / 2, half), max((y1 - y0) / 2, half)
        masks.append((np.abs(_PX_X - cx) <= hx) & (np.abs(_PX_Y - cy) <= hy))
    return np.stack(masks)


WALL_PIXELS = _wall_pixels()


def render_frames(positions: np.ndarray, colors: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Draw a batch of scenes in one call.

    positions (B, 2) point centres, colors (B, 3) uint8, walls (B, 4) bool: which sides stand.
    Returns (B, 48, 48, 3) uint8: white background, the point a filled disc, the walls black.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    dx = _PX_X[None] - positions[:, 0, None, None]
    dy = _PX_Y[None] - positions[:, 1, None, None]
    disc = dx * dx + dy * dy <= BALL_RADIUS**2  # (B, 48, 48)
    wall = np.einsum("bw,whv->bhv", np.asarray(walls, dtype=np.uint8), WALL_PIXELS.astype(np.uint8)) > 0
    frames = np.full((positions.shape[0], IMAGE_SIZE, IMAGE_SIZE, 3), 255, dtype=np.uint8)
    frames[disc] = np.repeat(np.asarray(colors, dtype=np.uint8).reshape(-1, 3), disc.sum(axis=(1, 2)), axis=0)
    frames[wall] = 0
    return frames


def _blocked(position: np.ndarray, walls: np.ndarray) -> bool:
    x, y = position
    boxes = BLOCKED_BOXES[walls]
    return bool(np.any((boxes[:, 0] < x) & (x < boxes[:, 1]) & (boxes[:, 2] < y) & (y < boxes[:, 3])))


def _move(position: np.ndarray, delta: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Sweep one axis at a time; a move that would enter a blocked box stops at its first face."""
    position = position.copy()
    boxes = BLOCKED_BOXES[walls]
    for axis, other in ((0, 1), (1, 0)):
        start = position[axis]
        end = float(np.clip(start + delta[axis], -ARENA, ARENA))
        for box in boxes:
            lo, hi = box[2 * axis], box[2 * axis + 1]
            if not box[2 * other] < position[other] < box[2 * other + 1]:
                continue
            if start <= lo < end:
                end = lo
            elif end < hi <= start:
                end = hi
        position[axis] = end
    return position


class PointNavEnv(gym.Env):
    """Goal-image interface: `reset` puts the goal's image in `info["goal_image"]`; every step puts
    the state distance to the goal in `info["goal_distance"]`, `info["success"]` and the point's
    position in `info["position"]` (for coverage plots)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, walls: str = "none", random_color: bool = False, render_mode: str | None = None):
        if walls not in ("none", "multi"):
            raise ValueError(f"walls must be 'none' or 'multi', got {walls!r}")
        self.walls_mode = walls
        self.random_color = random_color
        self.render_mode = render_mode
        self.observation_space = spaces.Box(0, 255, (IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self._walls = np.zeros(4, dtype=bool)
        self._color = POINT_COLOR
        self._position = np.zeros(2)
        self._goal = np.zeros(2)

    def _sample_free_position(self) -> np.ndarray:
        while True:
            position = self.np_random.uniform(-ARENA, ARENA, size=2)
            if not _blocked(position, self._walls):
                return position

    def _sample_walls(self) -> np.ndarray:
        walls = np.zeros(4, dtype=bool)
        if self.walls_mode == "multi":
            # Shuffle the sides, take three, keep each with probability 1/2: 15 layouts.
            sides = self.np_random.permutation(4)[:3]
            walls[sides] = self.np_random.random(3) < 0.5
        return walls

    def render_position(self, position: np.ndarray) -> np.ndarray:
        """The observation the current episode's scene would show with the point at `position`."""
        return render_frames(position[None], self._color[None], self._walls[None])[0]

    def _info(self) -> dict:
        distance = float(np.linalg.norm(self._position - self._goal))
        return {
            "goal_distance": distance,
            "success": distance < SUCCESS_RADIUS,
            "position": self._position.copy(),
            "goal_position": self._goal.copy(),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._walls = self._sample_walls()
        if self.random_color:
            self._color = self.np_random.integers(0, 256, size=3).astype(np.uint8)
        self._position = self._sample_free_position()
        self._goal = self._sample_free_position()
        info = self._info()
        info["goal_image"] = self.render_position(self._goal)
        info["walls"] = self._walls.copy()
        return self.render_position(self._position), info

    def step(self, action):
        delta = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self._position = _move(self._position, delta, self._walls)
        info = self._info()
        # Episodes never terminate early; the TimeLimit wrapper truncates them at l steps.
        return self.render_position(self._position), -info["goal_distance"], False, False, info

    def render(self):
        return self.render_position(self._position)
