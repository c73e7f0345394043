"""Sawyer table-top tasks (reach, push, multipush) on MuJoCo's official bindings.

The scene is written here: a table, a Sawyer arm (rig.envs.sawyer), a hand welded to a mocap body,
and for push one puck, for multipush two. An action is a mocap position delta, action * 0.02 m,
clipped to the hand box; each env step runs FRAME_SKIP physics substeps so the welded hand settles on
the mocap (it lags it by about a millimetre), then poses the arm so that its gripper is at the hand.
The hand's position is the point between the gripper's fingers, half their length above the tips.

One action space for every task, Box(-1, 1, (3,)), so a curriculum reach -> push -> multipush keeps
its policy: push and multipush fix the hand height at HAND_Z (their hand box is flat in z), so the
z component of the action is ignored there.

The simulated hand is an invisible capsule the size of the closed fingers, on x/y/z slide joints; the
arm only draws it. The pucks slide on x/y joints a few millimetres above the table: the table is drawn
but not simulated as a contact, the joints' friction loss and damping stand in for table friction.
That keeps the pucks flat, the physics cheap and a goal state exact to set. All motion is planar, so a
puck collides as a sphere of its radius at its centre, a height the finger capsule spans (the
cylinder's outline there): sphere-capsule and sphere-sphere contacts are exact, where the general
convex collider gave tilted normals that sent a head-on push sideways.

Every goal is reachable: a puck goal lies within PUSH_REACH (puck radius + finger radius) of the hand
box, so a hand in its box can push a puck there (`push_gap`), and the goals of the hand and the pucks
keep GOAL_SEPARATION apart, so no goal puts the hand inside a puck or two pucks in each other.

Observations are 48x48x3 uint8 images from a free camera (lookat, distance, elevation, azimuth are
parameters); the default sees every goal of every task with the arm and the pucks as its main content.
`workspace_scale` scales the hand box and the goal ranges in x and y around their centres (reach's z
range and the pucks' starts stay). Rendering is kept cheap for software OpenGL: 124-triangle link
meshes, no shadows, reflections, skybox or multisampling, and a 48x48 offscreen buffer.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rig.envs import mujoco_gl

mujoco_gl.select()  # must precede the first `import mujoco`

import mujoco  # noqa: E402

from rig.envs import sawyer  # noqa: E402

IMAGE_SIZE = 48
ACTION_SCALE = 0.02  # metres per unit action per step
FRAME_SKIP = 10  # physics substeps (of TIMESTEP) per env step
TIMESTEP = 0.002
HAND_Z = 0.06  # push and multipush hand height: the fingers span the pucks' height
HAND_MASS = 1.0
PUCK_RADIUS = 0.04
# About the closed fingers' half-width (their corners are 0.0153 m off the axis): the invisible capsule that
# pushes stands for them, from the pucks' centre height up.
FINGER_RADIUS = 0.015
PUCK_HALF_HEIGHT = 0.02
PUCK_MASS = 0.1
PUSH_REACH = PUCK_RADIUS + FINGER_RADIUS  # a hand in its box can push a puck's centre this far past it
# Table friction, on the pucks' joints: the damping (time constant 0.0125 s) stops a hit puck within
# about a centimetre, so a puck goes where the hand pushes it rather than gliding off.
PUCK_DAMPING = 8.0
PUCK_FRICTION = 0.5  # N, about mu 0.5 at the puck's weight
SUCCESS_DISTANCE = 0.06  # on goal_distance = hand distance + puck distances
GOAL_SEPARATION = 0.08  # push, multipush: every pair of goal positions (hand and pucks) this far apart
# The reference's view direction (multiworld's sawyer_init_camera_zoomed_in: elevation -45, azimuth
# 270), centred on the goals, from just far enough that reach's whole box (fingers included) and the
# pucks at their goals' corners are in the frame. The field of view is narrower than the reference's 45
# degrees: the scale then varies less with depth and a puck at the far edge is 6.2 px across, not 4.9.
CAMERA = {"lookat": (0.0, 0.57, 0.1), "distance": 1.3, "elevation": -45.0, "azimuth": 270.0}
FOVY = 25.0
PUCK_COLORS = ("0.1 0.3 0.9 1", "0.1 0.75 0.2 1")
# The push hand box is the puck goal box inset by this on every side: a goal in a corner of the puck
# box lies 0.035 * sqrt(2) = 0.049 m from the hand box's corner, inside PUSH_REACH.
PUSH_INSET = 0.035


@dataclass(frozen=True)
class Task:
    hand_low: tuple[float, float, float]
    hand_high: tuple[float, float, float]
    hand_goal_low: tuple[float, float]  # x, y; z is sampled in the hand box
    hand_goal_high: tuple[float, float]
    puck_starts: tuple[tuple[float, float], ...] = ()
    puck_goal_lows: tuple[tuple[float, float], ...] = ()
    puck_goal_highs: tuple[tuple[float, float], ...] = ()
    separation: float = 0.0


# SPEC section 4's reach box and puck goals (multiworld's SawyerXYZEnv hand box and its 40 x 20 cm puck
# goal space); the push hand box is widened to the puck goals it must reach (README, departures).
_PUSH_HAND = ((-0.2 + PUSH_INSET, 0.5 + PUSH_INSET, HAND_Z), (0.2 - PUSH_INSET, 0.7 - PUSH_INSET, HAND_Z))
TASKS = {
    "reach": Task((-0.2, 0.55, 0.05), (0.2, 0.75, 0.3), (-0.2, 0.55), (0.2, 0.75)),
    "push": Task(
        *_PUSH_HAND, _PUSH_HAND[0][:2], _PUSH_HAND[1][:2],
        puck_starts=((0.0, 0.6),), puck_goal_lows=((-0.2, 0.5),), puck_goal_highs=((0.2, 0.7),),
        separation=GOAL_SEPARATION,
    ),
    "multipush": Task(
        *_PUSH_HAND, (-0.05, _PUSH_HAND[0][1]), (0.05, _PUSH_HAND[1][1]),
        puck_starts=((0.05, 0.6), (-0.05, 0.6)),
        puck_goal_lows=((0.0, 0.5), (-0.2, 0.5)), puck_goal_highs=((0.2, 0.7), (0.0, 0.7)),
        separation=GOAL_SEPARATION,
    ),
}


def push_gap(points, hand_low, hand_high) -> np.ndarray:
    """How far each xy point lies outside the xy rectangle of the hand box (0 inside): a puck centre
    there can be pushed by a hand in the box if this is below PUSH_REACH."""
    points = np.asarray(points, dtype=np.float64)
    outside = np.maximum(np.asarray(hand_low)[:2] - points, 0) + np.maximum(points - np.asarray(hand_high)[:2], 0)
    return np.linalg.norm(outside, axis=-1)


def scene_xml(n_pucks: int) -> str:
    """The MJCF scene. The hand and puck bodies sit at the origin so that joint positions are world positions."""
    pucks = "".join(
        f"""
    <body name="puck{i}" pos="0 0 {PUCK_HALF_HEIGHT + 0.002}">
      <joint name="puck{i}_x" type="slide" axis="1 0 0" damping="{PUCK_DAMPING}" frictionloss="{PUCK_FRICTION}"/>
      <joint name="puck{i}_y" type="slide" axis="0 1 0" damping="{PUCK_DAMPING}" frictionloss="{PUCK_FRICTION}"/>
      <geom type="cylinder" size="{PUCK_RADIUS} {PUCK_HALF_HEIGHT}" mass="{PUCK_MASS}" rgba="{PUCK_COLORS[i]}"/>
      <geom type="sphere" size="{PUCK_RADIUS}" mass="0" group="3" contype="1" conaffinity="1"/>
    </body>"""
        for i in range(n_pucks)
    )
    # The finger capsule reaches from the fingers' middle down to the pucks' centre height (at HAND_Z).
    finger_low = PUCK_HALF_HEIGHT + 0.002 - HAND_Z
    # No gravity: nothing has a vertical degree of freedom but the hand, which the weld holds; the arm's
    # joints have no forces on them and keep the angles ArmPoser sets. The table reaches past the top
    # edge of every view down to 20 degrees below the horizon (the robot stands on it).
    return f"""
<mujoco model="rig_sawyer">
  <option timestep="{TIMESTEP}" gravity="0 0 0"/>
  <visual>
    <global offwidth="{IMAGE_SIZE}" offheight="{IMAGE_SIZE}" fovy="{FOVY}"/>
    <quality shadowsize="0" offsamples="0" numslices="16" numstacks="2" numquads="1"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.6 0.6 0.6" specular="0 0 0"/>
  </visual>
  <asset>{sawyer.ASSET_XML}</asset>
  <default>
    <geom contype="0" conaffinity="0" friction="0.5 0.005 0.0001"/>{sawyer.ARM_DEFAULT_XML}
  </default>
  <worldbody>
    <geom name="table" type="box" pos="0 0.4 -0.02" size="5 5 0.02" rgba="0.82 0.78 0.7 1"/>
    <body name="mocap" mocap="true"/>
    <body name="hand">
      <joint name="hand_x" type="slide" axis="1 0 0" damping="5"/>
      <joint name="hand_y" type="slide" axis="0 1 0" damping="5"/>
      <joint name="hand_z" type="slide" axis="0 0 1" damping="5"/>
      <inertial pos="0 0 0" mass="{HAND_MASS}" diaginertia="1e-4 1e-4 1e-4"/>
      <geom name="finger" type="capsule" fromto="0 0 0 0 0 {finger_low}" size="{FINGER_RADIUS}"
            group="3" contype="1" conaffinity="1"/>
    </body>{pucks}{sawyer.ARM_XML}
  </worldbody>
  <equality>
    <weld body1="mocap" body2="hand" solref="{2 * TIMESTEP} 1"/>
  </equality>
</mujoco>
"""


def _scaled(low, high, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Scale x and y of a box around its centre; a third (z) coordinate stays."""
    low, high = np.array(low, dtype=np.float64), np.array(high, dtype=np.float64)
    centre, half = (low + high) / 2, (high - low) / 2
    half[:2] *= scale
    return centre - half, centre + half


class RobotEnv(gym.Env):
    """Goal-image interface as in PointNavEnv: `reset` puts the goal's image in `info["goal_image"]`;
    every info has `goal_distance` (hand distance + puck distances, metres), `hand_distance`,
    `puck_distance`, `success`, the end effector's xy in `position` and the goal's in `goal_position`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1 / (TIMESTEP * FRAME_SKIP)}

    def __init__(
        self,
        task: str = "reach",
        workspace_scale: float = 1.0,
        camera_lookat=CAMERA["lookat"],
        camera_distance: float = CAMERA["distance"],
        camera_elevation: float = CAMERA["elevation"],
        camera_azimuth: float = CAMERA["azimuth"],
        render_mode: str | None = None,
    ):
        if task not in TASKS:
            raise ValueError(f"task must be one of {', '.join(TASKS)}, got {task!r}")
        if workspace_scale <= 0:
            raise ValueError(f"workspace_scale must be positive, got {workspace_scale}")
        mujoco_gl.require()
        self.task_name = task
        self.task = spec = TASKS[task]
        self.workspace_scale = float(workspace_scale)
        self.render_mode = render_mode
        self.n_pucks = len(spec.puck_starts)
        self.hand_low, self.hand_high = _scaled(spec.hand_low, spec.hand_high, workspace_scale)
        self.hand_goal_low, self.hand_goal_high = _scaled(spec.hand_goal_low, spec.hand_goal_high, workspace_scale)
        self.puck_goal_ranges = [
            _scaled(lo, hi, workspace_scale) for lo, hi in zip(spec.puck_goal_lows, spec.puck_goal_highs)
        ]
        # The hand starts at the centre of its box, but on the robot's side (low y) where pucks start in it.
        self.hand_start = (self.hand_low + self.hand_high) / 2
        if self.n_pucks:
            self.hand_start[1] = self.hand_low[1]
        self.puck_starts = np.array(spec.puck_starts, dtype=np.float64).reshape(-1, 2)
        clearance = np.linalg.norm(self.puck_starts - self.hand_start[:2], axis=1) - PUSH_REACH
        if np.any(clearance <= 0):
            raise ValueError(f"workspace_scale {workspace_scale} starts the hand inside a puck in {task}")
        corners = [corner for lo, hi in self.puck_goal_ranges for corner in itertools.product(*zip(lo, hi))]
        if corners and push_gap(corners, self.hand_low, self.hand_high).max() >= PUSH_REACH:
            raise ValueError(f"workspace_scale {workspace_scale} puts puck goals beyond the hand's reach in {task}")

        self.model = mujoco.MjModel.from_xml_string(scene_xml(self.n_pucks))
        self.data = mujoco.MjData(self.model)
        self._pucks = slice(3, 3 + 2 * self.n_pucks)  # qpos: the hand's x, y, z, each puck's x, y, the arm's
        # The arm's seed pose: the gripper at the middle of the hand box.
        self.arm = sawyer.ArmPoser(self.model, (self.hand_low + self.hand_high) / 2)
        self._goal_data = mujoco.MjData(self.model)  # scratch state the goal image is rendered from
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.lookat[:] = camera_lookat
        self.camera.distance = camera_distance
        self.camera.elevation = camera_elevation
        self.camera.azimuth = camera_azimuth
        self._renderer = None  # made at the first render, so an env can be built before a fork

        self.observation_space = spaces.Box(0, 255, (IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        self.goal_hand = self.hand_start.copy()
        self.goal_pucks = self.puck_starts.copy()

    # State ----------------------------------------------------------------------------------------
    @property
    def hand_position(self) -> np.ndarray:
        return self.data.qpos[:3].copy()

    @property
    def puck_positions(self) -> np.ndarray:
        return self.data.qpos[self._pucks].reshape(-1, 2).copy()

    def _place(self, data, hand: np.ndarray, pucks: np.ndarray) -> None:
        """`data` at rest in that state, the arm posed from its seed (so a state has one image)."""
        mujoco.mj_resetData(self.model, data)
        data.qpos[:3] = hand
        data.qpos[self._pucks] = np.asarray(pucks, dtype=np.float64).reshape(-1)
        data.mocap_pos[0] = hand
        self.arm.pose(data, hand, from_home=True)
        mujoco.mj_forward(self.model, data)

    def set_positions(self, hand, pucks=()) -> None:
        """Put the hand (xyz, clipped to its box) and the pucks (xy each) there, at rest."""
        self._place(self.data, np.clip(hand, self.hand_low, self.hand_high), pucks)

    # Goals ----------------------------------------------------------------------------------------
    def _sample_goal(self) -> tuple[np.ndarray, np.ndarray]:
        for _ in range(10_000):  # the SPEC's ranges need about two tries; a tiny workspace may need more
            hand = self.np_random.uniform(self.hand_low, self.hand_high)
            hand[:2] = self.np_random.uniform(self.hand_goal_low, self.hand_goal_high)
            pucks = np.array([self.np_random.uniform(lo, hi) for lo, hi in self.puck_goal_ranges]).reshape(-1, 2)
            points = np.vstack([hand[None, :2], pucks])
            gaps = np.linalg.norm(points[:, None] - points[None], axis=-1)[np.triu_indices(len(points), 1)]
            if np.all(gaps > self.task.separation):
                return hand, pucks
        raise RuntimeError(
            f"no goal with every pair {self.task.separation} m apart at workspace_scale {self.workspace_scale}"
        )

    # Rendering ------------------------------------------------------------------------------------
    def _render_data(self, data) -> np.ndarray:
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.model, IMAGE_SIZE, IMAGE_SIZE, max_geom=self.model.ngeom)
            except Exception as error:  # noqa: BLE001 - any GL failure gets the same one-line advice
                raise mujoco_gl.render_error(error) from error
            flags = self._renderer.scene.flags
            for flag in ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX", "mjRND_FOG", "mjRND_HAZE"):
                flags[getattr(mujoco.mjtRndFlag, flag)] = False
        self._renderer.update_scene(data, camera=self.camera)
        return self._renderer.render()

    def render_state(self, hand, pucks=()) -> np.ndarray:
        """The image of the scene with the hand and pucks there (the live state is untouched)."""
        self._place(self._goal_data, hand, pucks)
        return self._render_data(self._goal_data)

    def render(self):
        return self._render_data(self.data)

    # Gymnasium API --------------------------------------------------------------------------------
    def _info(self) -> dict:
        hand, pucks = self.hand_position, self.puck_positions
        # np.linalg.norm's arithmetic (the root of the dot product; of x * x + y * y for each puck), not its dispatch.
        offset = (hand - self.goal_hand)[: 2 if self.n_pucks else 3]
        hand_distance = math.sqrt(offset.dot(offset))
        puck_distance = float(sum(math.sqrt(x * x + y * y) for x, y in (pucks - self.goal_pucks).tolist()))
        distance = hand_distance + puck_distance
        return {
            "goal_distance": distance,
            "hand_distance": hand_distance,
            "puck_distance": puck_distance,
            "success": distance < SUCCESS_DISTANCE,
            "position": hand[:2].copy(),
            "goal_position": self.goal_hand[:2].copy(),
            "puck_positions": pucks,
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.goal_hand, self.goal_pucks = self._sample_goal()
        self._place(self.data, self.hand_start, self.puck_starts)
        info = self._info()
        info["goal_image"] = self.render_state(self.goal_hand, self.goal_pucks)
        return self.render(), info

    def step(self, action):
        # np.minimum(np.maximum(...)) is np.clip's arithmetic without its Python-level dispatch.
        delta = np.minimum(np.maximum(np.asarray(action, dtype=np.float64).reshape(3), -1.0), 1.0) * ACTION_SCALE
        mocap = self.data.mocap_pos[0]
        np.minimum(np.maximum(mocap + delta, self.hand_low), self.hand_high, out=mocap)
        mujoco.mj_step(self.model, self.data, nstep=FRAME_SKIP)
        # From its last angles; this also computes the positions (and the image) of the state after the step.
        self.arm.pose(self.data, self.data.qpos[:3])
        info = self._info()
        # Episodes never terminate early; the TimeLimit wrapper truncates them at l steps.
        return self.render(), -info["goal_distance"], False, False, info

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
