"""The Sawyer arm drawn in the robot envs, and the inverse kinematics that poses it.

The kinematic chain (link frames, joint axes, inertias) is Metaworld 3.1.1's `xyz_base.xml`, the
maintained descendant of multiworld's Sawyer that the reference's envs use; the link meshes are convex
hulls of its meshes (`scripts/vendor_sawyer_meshes.py`, MIT licence in assets/sawyer/LICENSE). The
gripper is closed: two fingers, as the reference's push and reach keep it.

The arm is drawn, not simulated: after every physics step `ArmPoser` turns its joints so that the
gripper sits at the simulated hand and points down (the reference's mocap orientation). Joint j2, the
upper arm's roll, stays at the reference's initial angle, so six joints meet the six-dof pose and a hand
position has one arm pose, whatever path led there: the image of a state is a function of the state,
and a goal image can be reached exactly (the reference drags its 7-dof arm by a weld, whose elbow drifts).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rig.envs import mujoco_gl

try:  # np.linalg.solve's LAPACK kernel without its checks and wrapping, half of a pose's time: a private numpy API
    from numpy.linalg._umath_linalg import solve1 as _lapack_solve

    def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _lapack_solve(a, b, signature="dd->d")
except ImportError:  # a numpy without it: the public call, the same numbers
    _solve = np.linalg.solve

mujoco_gl.select()  # must precede the first `import mujoco`

import mujoco  # noqa: E402

ASSETS = Path(__file__).resolve().parent / "assets" / "sawyer"
MESHES = ("base", "l0", "head", "l1", "l2", "l3", "l4", "l5", "l6", "eGripperBase")
JOINTS = tuple(f"right_j{i}" for i in range(7))
# Sawyer's joint ranges in Metaworld's model; the arm's joints are left unlimited in the scene (nothing
# simulates them) and a test checks that the poses stay inside these.
JOINT_RANGES = ((-3.0503, 3.0503), (-3.8, -0.5), (-3.0426, 3.0426), (-3.0439, 3.0439),
                (-2.9761, 2.9761), (-2.9761, 2.9761), (-4.7124, 4.7124))
# multiworld's initial arm angles (sawyer_push_nips.py): the seed the first pose is solved from.
REST = np.array([1.78026069, -0.684415781, -0.154549231, 2.30672090, 1.93111471, 0.127854012, 1.49353907])
HELD = 2  # index of the joint kept at REST (j2)
GRIPPER_DOWN = np.array([1.0, 0.0, 1.0, 0.0]) / np.sqrt(2.0)  # the reference's mocap quaternion
ARM_RGBA = "0.6 0.1 0.1 1"
FINGER_HALF = (0.045, 0.005, 0.008)  # half-sizes: length (down), thickness (closing), width
FINGER_OFFSET = 0.008  # each finger's centre from the gripper's axis

ASSET_XML = "".join(f'<mesh name="{name}" file="{ASSETS / name}.stl"/>' for name in MESHES)
# Metaworld's chain: link right_l<i> (mesh l<i>) turns about its z axis on joint right_j<i>. Its frame in
# its parent's (pos, quat) and its inertia (pos, quat, mass, diagonal); the head rides on right_l0.
LINKS = (
    ("0 0 0.08", "1 0 0 0", "0.024366 0.010969 0.14363", "0.894823 0.00899958 -0.170275 0.412573", 5.3213,
     "0.0651588 0.0510944 0.0186218"),
    ("0.081 0.05 0.237", "0.5 -0.5 0.5 0.5", "-0.0030849 -0.026811 0.092521",
     "0.424888 0.891987 0.132364 -0.0794296", 4.505, "0.0224339 0.0221624 0.0097097"),
    ("0 -0.14 0.1425", "0.707107 0.707107 0 0", "-0.00016044 -0.014967 0.13582",
     "0.707831 -0.0524761 0.0516007 0.702537", 1.745, "0.0257928 0.025506 0.00292515"),
    ("0 -0.042 0.26", "0.707107 -0.707107 0 0", "-0.0048135 -0.0281 -0.084154",
     "0.902999 0.385391 -0.0880901 0.168247", 2.5097, "0.0102404 0.0096997 0.00369622"),
    ("0 -0.125 -0.1265", "0.707107 0.707107 0 0", "-0.0018844 0.0069001 0.1341",
     "0.803612 0.031257 -0.0298334 0.593582", 1.1136, "0.0136549 0.0135493 0.00127353"),
    ("0 0.031 0.275", "0.707107 -0.707107 0 0", "0.0061133 -0.023697 0.076416",
     "0.404076 0.9135 0.0473125 0.00158335", 1.5625, "0.00474131 0.00422857 0.00190672"),
    ("0 -0.11 0.1053", "0.0616248 0.06163 -0.704416 0.704416", "-8.0726e-06 0.0085838 -0.0049566",
     "0.479044 0.515636 -0.513069 0.491322", 0.3292, "0.000360258 0.000311068 0.000214974"),
)
HEAD_XML = '<body name="head" pos="0 0 0.2965"><geom mesh="head"/></body>'
_FINGER = f'size="{" ".join(map(str, FINGER_HALF))}" rgba="0.25 0.25 0.25 1"'
# Below right_l6: the gripper's base, its black ring and the gripper frame (Metaworld's `hand` body),
# whose origin lies between the fingers, half their length above the tips.
HAND_XML = f"""<body name="right_hand" pos="0 0 0.0245" quat="0.707107 0 0 0.707107">
  <geom mesh="eGripperBase" pos="0 0 0.03"/>
  <geom type="cylinder" size="0.035 0.014" pos="0 0 0.015" rgba="0.1 0.1 0.1 1"/>
  <body name="gripper" pos="0 0 0.12" quat="-1 0 1 0">
    <geom type="box" pos="0 {-FINGER_OFFSET} 0" {_FINGER}/>
    <geom type="box" pos="0 {FINGER_OFFSET} 0" {_FINGER}/>
  </body>
</body>"""
# Bodies without a joint need no inertial.
ARM_XML = '<body name="right_arm_base_link" childclass="sawyer"><geom mesh="base"/>' + "".join(
    f'<body name="right_l{i}" pos="{pos}" quat="{quat}">'
    f'<inertial pos="{ipos}" quat="{iquat}" mass="{mass}" diaginertia="{inertia}"/>'
    f'<joint name="right_j{i}" axis="0 0 1"/><geom mesh="l{i}"/>' + (HEAD_XML if i == 0 else "")
    for i, (pos, quat, ipos, iquat, mass, inertia) in enumerate(LINKS)
) + HAND_XML + "</body>" * (len(LINKS) + 1)
ARM_DEFAULT_XML = f"""
<default class="sawyer">
  <geom type="mesh" group="1" contype="0" conaffinity="0" rgba="{ARM_RGBA}"/>
</default>"""


class ArmPoser:
    """Sets the arm's joints in an MjData of a scene holding ARM_XML so that the gripper frame is at a
    point, pointing down: Newton steps on the six free joints (their 6x6 Jacobian is square and, over
    the envs' boxes, far from singular)."""

    TOLERANCE = 1e-5  # pose error (metres, radians) taken as met: a thousandth of a pixel, often 1 step
    MAX_ITERATIONS = 60
    MAX_STEP = 0.3  # radians per joint per iteration: far targets converge instead of overshooting

    def __init__(self, model: mujoco.MjModel, home: np.ndarray):
        self.model = model
        self.qpos = np.array([model.jnt_qposadr[model.joint(name).id] for name in JOINTS])
        dofs = np.array([model.jnt_dofadr[model.joint(name).id] for name in JOINTS])
        # The chain's hinges are consecutive in qpos: `pose` works on that slice, a view.
        if not np.array_equal(self.qpos, np.arange(len(JOINTS)) + self.qpos[0]):
            raise ValueError("the arm's joints must be consecutive in qpos")
        self._arm = slice(self.qpos[0], self.qpos[0] + len(JOINTS))
        self._free = np.flatnonzero(np.arange(len(JOINTS)) != HELD)
        self._free_dofs = dofs[self._free]
        self.body = model.body("gripper").id
        # A pose runs after every physics step and is a few dozen small MuJoCo and numpy calls: its buffers
        # are made once and written in place.
        self._jac = np.zeros((6, model.nv))  # translation rows, then rotation rows
        self._jacp, self._jacr = self._jac[:3], self._jac[3:]
        self._jacobian = np.zeros((6, len(JOINTS) - 1))
        self._error = np.zeros(6)  # position, then orientation
        self._error_position, self._error_rotation = self._error[:3], self._error[3:]
        self._step = np.zeros(len(JOINTS))  # the held joint's entry stays 0
        self._quat = np.zeros(4)
        self._delta = np.zeros(4)
        scratch = mujoco.MjData(model)
        scratch.qpos[self.qpos] = REST
        self.pose(scratch, home)
        self.home = scratch.qpos[self.qpos].copy()
        """joint angles with the gripper at `home`: the seed of `pose(..., from_home=True)`"""

    def pose(self, data: mujoco.MjData, point, from_home: bool = False) -> None:
        """Turn the arm's joints in `data` (from their present angles, or from `home`) until the gripper is
        at `point`; leaves `data`'s kinematics computed for the arm's new angles."""
        arm = data.qpos[self._arm]
        if from_home:
            arm[:] = self.home
        model, error, jacobian, step = self.model, self._error, self._jacobian, self._step
        position, orientation = data.xpos[self.body], data.xquat[self.body]  # views, updated by mj_kinematics
        for _ in range(self.MAX_ITERATIONS):
            mujoco.mj_kinematics(model, data)
            np.subtract(point, position, out=self._error_position)
            mujoco.mju_negQuat(self._quat, orientation)
            mujoco.mju_mulQuat(self._delta, GRIPPER_DOWN, self._quat)
            mujoco.mju_quat2Vel(self._error_rotation, self._delta, 1.0)
            if error.dot(error) < self.TOLERANCE**2:
                return
            mujoco.mj_comPos(model, data)
            mujoco.mj_jacBody(model, data, self._jacp, self._jacr, self.body)
            self._jac.take(self._free_dofs, axis=1, out=jacobian)
            # Through the kernel a singular Jacobian gives NaN (and a warning), and the loop runs out.
            step[self._free] = _solve(jacobian, error)
            largest = np.abs(step).max()
            if largest > self.MAX_STEP:
                step *= self.MAX_STEP / largest
            arm += step
        raise RuntimeError(f"the arm cannot put its gripper at {np.round(point, 3).tolist()}")
