"""The scripted pick-and-place demonstrator of ``robosuite-pick4`` (robosuite ``PickPlace``, one Panda,
OSC_POSE delta control, all four objects in bin 1).

Design (measured in ../shared/notes/robosuite-and-libero.md §1.4, reimplemented here):

- phases: above the target (+10 cm, gripper yaw aligned with the object) → descend to the grasp height
  → close until the fingers have closed and stopped → lift to z = 1.05 → carry over the target's own
  bin → lower to z = 0.90 → open until the fingers are opening → retreat to z = 1.15 (robosuite counts
  an object as placed only once the gripper is about 7 cm away from it);
- every phase change reads what the policy observes (suite version 2): the grip site's position and
  velocity, the finger joints' positions and velocities, the objects' poses. Version 1 closed for 12
  and opened for 10 counted steps and detected a stall from the previous step's position, so a state
  policy saw one observation labelled "hold" several times and "move on" once (measured: the fingers
  stop 1-4 steps before the counted close ends; they hardly move in the first 6 steps of the open);
  the lift, once the fingers stop, and the retreat, once they are opening, make both decisions
  functions of the observation. What is left hidden: the attempt's grasp point and yaw (fixed when an
  attempt starts, from the object's pose, which does not move before it is touched), the retry count,
  an 8-step guard before a stall counts and the 80-step give-up of a move phase;
- position: P-control ``clip(10 (target − site), −1, 1)``; orientation: ``clip(2 axisangle(R* Rᵀ))``
  towards a top-down gripper whose closing axis (the grip site's x axis) makes the object's yaw plus
  a per-object offset (``GRASP_YAW``: across each box's narrow side), taken modulo
  π (the two fingers are symmetric): version 7 turns onto the grasp that leaves the wrist joint in a fixed
  window (``grasp_turn``: from the start pose nearly always the same way, up to π), and the hover ends
  only once the gripper is turned; version 3 took the nearer of the two;
- after the lift, robosuite's own grasp check (``env._check_grasp``); a failed grasp re-approaches the
  object where it now is, up to ``RETRIES`` times.

It reads only the simulator state (positions, orientations, contacts), has no randomness of its own,
and returns 7-d actions ``[dx, dy, dz, dax, day, daz, grip]`` in [−1, 1] (grip −1 open, +1 close).
"""
from __future__ import annotations

import numpy as np

# the closing axis's yaw relative to the object's x axis: across the narrow side of each box (measured:
# the other choice misses the cereal box every time); the can is round, either works
GRASP_YAW = {"Milk": 0.0, "Bread": np.pi / 2, "Cereal": np.pi / 2, "Can": np.pi / 2}
HOVER = 0.10  # m above the grasp point before descending
LIFT_Z, LOWER_Z, RETREAT_Z = 1.05, 0.90, 1.15
FINGER_STILL = 0.01  # m/s: both finger joints slower than this have stopped
CLOSED_BELOW = 0.035  # m: finger joint 0 below this has left the open position (0.04)
OPENING = 0.06  # m/s: the fingers separate faster than this once an open is under way
OPEN_GAP = 0.075  # m: finger separation (joint 0 − joint 1) of a fully open gripper
OPEN_STOP = 0.037  # m: a finger joint beyond this is at its open stop (0.04)
RETRIES = 2
POS_GAIN, ROT_GAIN = 10.0, 2.0
WRIST_TOP = 0.9  # rad: the highest wrist joint (Panda joint 7, limits ±2.90) a grasp turn ends at (version 7)
YAW_TOL = 0.1  # rad: the hover ends once the gripper is also this close to its grasp yaw (version 7)
TOL = 0.01  # m: a waypoint is reached within this distance
PHASE_STEPS = 80  # a move phase gives up waiting for its waypoint after this many steps
STALL = 0.001  # m per step: a move phase slower than this (observed velocity × step) has stalled (contact)


def _axisangle(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis × angle) of the rotation matrix ``R`` (angle in [0, π])."""
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(c))
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = np.linalg.norm(v)
    if angle < 1e-9 or s < 1e-12:
        return np.zeros(3)
    return v / s * angle


def topdown(yaw: float) -> np.ndarray:
    """The grip site's rotation with its z axis pointing down and its x axis (closing) at ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def wrap_half_pi(a: float) -> float:
    """``a`` modulo π, in [−π/2, π/2)."""
    return float((a + np.pi / 2) % np.pi - np.pi / 2)


def grasp_turn(offset: float, wrist: float) -> float:
    """The yaw turn (rad) onto one of the two symmetric grasps, ``offset`` modulo π: the one after which the
    wrist joint (``wrist``, rad; a positive yaw turn lowers it one for one) lies in (WRIST_TOP − π, WRIST_TOP]
    (suite version 7). From the start pose (wrist ≈ 0.77 rad) that is a turn in [−0.13, π − 0.13): nearly
    always the same way, so the first command is +1 or small wherever the object lies. Version 3 took the
    nearer grasp (``wrap_half_pi``: a turn in [−π/2, π/2)), whose first command flips from +1 to −1 as the
    object's yaw crosses a boundary: a step function of the observation at the first step, where nothing
    else tells a policy which way to turn (issue 21, docs/results.md)."""
    turn = wrap_half_pi(offset)
    after = wrist - turn
    if after > WRIST_TOP:
        turn += np.pi
    elif after <= WRIST_TOP - np.pi:
        turn -= np.pi
    return float(turn)


def site_velocity(sim, site: int) -> np.ndarray:
    """The linear velocity (m/s, world frame) of MuJoCo site ``site`` of a robosuite ``sim``."""
    import mujoco

    m, d = sim.model._model, sim.data._data
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, None, site)
    return jacp @ d.qvel


class PickPlaceExpert:
    """One episode's demonstrator for the object ``target`` (``Milk``, ``Bread``, ``Cereal`` or ``Can``)
    in a reset robosuite ``PickPlace`` env. ``act()`` gives the next action; ``finished`` is True once
    it has retreated after the release (or given up after ``RETRIES`` failed grasps)."""

    def __init__(self, env, target: str):
        self.env, self.target = env, target
        self.robot = env.robots[0]
        self.obj = next(o for o in env.objects if o.name == target)
        self.body = env.obj_body_id[target]
        self.bin = np.asarray(env.target_bin_placements[env.object_to_id[target.lower()]], dtype=np.float64)
        self.site = self.robot.eef_site_id["right"]
        self.gq = self.robot._ref_gripper_joint_pos_indexes["right"][:2]
        self.gv = self.robot._ref_gripper_joint_vel_indexes["right"][:2]
        self.retries = 0
        self.finished = False
        self._start("hover")

    # -- state ------------------------------------------------------------------------------------------
    def _site(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.env.sim.data
        return np.array(d.site_xpos[self.site]), np.array(d.site_xmat[self.site]).reshape(3, 3)

    def _object(self) -> tuple[np.ndarray, float]:
        d = self.env.sim.data
        R = np.array(d.body_xmat[self.body]).reshape(3, 3)
        return np.array(d.body_xpos[self.body]), float(np.arctan2(R[1, 0], R[0, 0]))

    def _wrist(self) -> float:
        """The wrist joint's angle (Panda joint 7, in the observation)."""
        return float(self.env.sim.data.qpos[self.robot._ref_joint_pos_indexes[-1]])

    def _yaw_error(self) -> float:
        """|grasp yaw − the grip site's yaw|, wrapped to [0, π]."""
        _, R = self._site()
        d = self.yaw - float(np.arctan2(R[1, 0], R[0, 0]))
        return abs(float(np.arctan2(np.sin(d), np.cos(d))))

    def _fingers(self) -> tuple[np.ndarray, np.ndarray]:
        """The two finger joints' positions and velocities (both in the observation)."""
        d = self.env.sim.data
        return np.array(d.qpos[self.gq]), np.array(d.qvel[self.gv])

    def _closed(self) -> bool:
        """The fingers have left the open position and stopped (on the object, or on nothing)."""
        q, v = self._fingers()
        return bool(q[0] < CLOSED_BELOW and np.all(np.abs(v) < FINGER_STILL))

    def _opening(self) -> bool:
        """An open is under way (the fingers separate fast) or done: fully open, or one finger back at
        its open stop while the other is held by the object (both still; measured on the can)."""
        q, v = self._fingers()
        return bool(v[0] - v[1] > OPENING or q[0] - q[1] > OPEN_GAP
                    or (max(q[0], -q[1]) > OPEN_STOP and np.all(np.abs(v) < FINGER_STILL)))

    def grasped(self) -> bool:
        return bool(self.env._check_grasp(gripper=self.robot.gripper["right"], object_geoms=self.obj.contact_geoms))

    def _start(self, phase: str) -> None:
        self.phase, self.t = phase, 0
        pos, yaw = self._object()
        if phase == "hover":  # fix the grasp yaw and point from the object's pose at the start of an attempt
            _, R = self._site()
            cur = float(np.arctan2(R[1, 0], R[0, 0]))
            self.yaw = cur + grasp_turn(yaw + GRASP_YAW[self.target] - cur, self._wrist())
            self.grasp = pos  # the body origin (grasping 2-4 cm lower measured worse for the can and cereal)

    # -- control --------------------------------------------------------------------------------------------
    def _move(self, goal: np.ndarray, grip: float) -> tuple[np.ndarray, bool]:
        pos, R = self._site()
        a = np.zeros(7)
        a[:3] = np.clip(POS_GAIN * (goal - pos), -1.0, 1.0)
        a[3:6] = np.clip(ROT_GAIN * _axisangle(topdown(self.yaw) @ R.T), -1.0, 1.0)
        a[6] = grip
        moved = float(np.linalg.norm(site_velocity(self.env.sim, self.site))) * self.env.control_timestep
        # reached, or stalled against contact (moved under STALL m in a step, after a few steps)
        return a, bool(np.linalg.norm(goal - pos) < TOL or (self.t > 8 and moved < STALL))

    def act(self) -> np.ndarray:
        self.t += 1
        p = self.phase
        above = self.grasp + np.array([0.0, 0.0, HOVER])
        if p == "hover":  # above the grasp point, and turned onto the grasp (a turn can take up to π)
            a, done = self._move(above, -1.0)
            done, nxt = done and self._yaw_error() < YAW_TOL, "descend"
        elif p == "descend":
            a, done = self._move(self.grasp, -1.0)
            nxt = "close"
        elif p == "close":
            a, _ = self._move(self.grasp, 1.0)
            done, nxt = self._closed(), "lift"
        elif p == "lift":
            pos, _ = self._site()
            a, done = self._move(np.array([pos[0], pos[1], LIFT_Z]), 1.0)
            nxt = "check"
        elif p == "check":
            a, _ = self._move(self._site()[0], 1.0)
            if self.grasped():
                done, nxt = True, "carry"
            else:
                self.retries += 1
                done, nxt = True, ("release_retry" if self.retries <= RETRIES else "give_up")
        elif p == "release_retry":
            a, _ = self._move(self._site()[0], -1.0)
            done, nxt = self._opening(), "hover"
        elif p == "carry":
            a, done = self._move(np.array([self.bin[0], self.bin[1], LIFT_Z]), 1.0)
            nxt = "lower"
        elif p == "lower":
            a, done = self._move(np.array([self.bin[0], self.bin[1], LOWER_Z]), 1.0)
            nxt = "release"
        elif p == "release":
            a, _ = self._move(np.array([self.bin[0], self.bin[1], LOWER_Z]), -1.0)
            done, nxt = self._opening(), "retreat"
        elif p in ("retreat", "give_up"):
            pos, _ = self._site()
            a, done = self._move(np.array([pos[0], pos[1], RETREAT_Z]), -1.0)
            nxt = "end"
        else:  # end: hold still, open
            a, _ = self._move(self._site()[0], -1.0)
            self.finished, done, nxt = True, False, "end"
        if p in ("hover", "descend", "lift", "carry", "lower", "retreat", "give_up") and self.t >= PHASE_STEPS:
            done = True
        if done:
            self._start(nxt)
        return np.clip(a, -1.0, 1.0)
