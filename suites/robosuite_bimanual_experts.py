"""Scripted demonstrators for robosuite's two-arm tasks (two Pandas, ``env_configuration="parallel"``).

Design measured in ../shared/notes/robosuite-bimanual.md, reimplemented here. Common to all three:

- each arm is driven by P-control of its grip site (``robot.eef_site_id["right"]``) towards a
  waypoint: position ``clip(10 (p* − p))``, orientation ``clip(2 axisangle(R* Rᵀ))``, both errors
  rotated into the robot base frame (the identity in "parallel"); a unit action moves the default
  OSC_POSE delta controller by 0.05 m / 0.5 rad. The controlled point may be a held object's point
  instead of the site (the peg's middle, the hole's centre);
- ``R0 = [[0,1,0],[1,0,0],[0,0,-1]]`` is the top-down site frame of the default pose; its x axis (the
  finger-closing axis) is world y. A grasp yaw ψ means ``Rz(ψ) R0``, so the fingers close along
  ``(−sin ψ, cos ψ)``; ψ is taken modulo π into [−π/2, π/2] (the fingers are symmetric);
- a script is a list of phases of fixed length; a phase's waypoints are computed from the live state
  when it starts (or on every step for ``live`` phases), so nothing is taken from the reset but the
  task's geometry. The script has no randomness of its own; after its last phase it keeps holding the
  last waypoints and ``finished`` is True.

Per task (steps per episode in brackets):

- **TwoArmLift** [155]: each arm takes the pot handle on its side (``pot_handle0`` / ``pot_handle1``
  sites, chosen by y), grasp yaw = pot yaw so the fingers close across the bar; grasp point = handle
  site − 0.5 cm in z. Both arms at once: handle + 10 cm (40) → grasp point (30) → close (15) →
  + 25 cm (50) → hold (20). Success (pot bottom > table + 0.10) may be read at any step; it holds
  from the lift to the end.
- **TwoArmHandover** [360]: the hammer's handle axis u points from the handle geom to the head geom.
  Robot0 (robot1 waits at its start pose): above handle point + 4.5 cm along u (40) → down (30) →
  close (15) → up 18 cm (25) → carry to (−0.25, 0, 1.05) while yawing so that the free end (−u)
  points +y (70; position and yaw ramped over 50 steps). That turn ends at a gripper yaw of ±90°;
  −90° drives joint 7 into its limit once the arm reaches over (the arm then stalls short of the
  carry point), so the yaw stops at −45° and the free end points 45° off +y, towards −x. Robot1 (robot0 holds): above handle point − 5 cm along u, the free end, taken
  from the live pose (60) → down (30) → close (15). Then robot0 opens (25) → straight up 12 cm (25)
  → backs off 15 cm along −y (25). Read success at the end (it needs robot0 to have let go).
- **TwoArmPegInHole** [150]: no grippers. The hole centre is ``hole_main`` + R_hole (0.1, 0, 0), its
  normal n = R_hole z faces robot0 (−y). Robot1 keeps R0 and brings the hole centre to
  (−0.15, 0.05, 1.0); robot0 turns to ``Rx(+90°) R0`` (the peg's axis, body z of ``peg_main``,
  points +y) and brings the peg's middle to (−0.15, −0.28, 1.0), the stand-off point of the hole's
  target (40), then to the live centre + 0.33 n (40, live) → slides it in with a linear
  ramp until the peg's middle is at the hole centre (36) → holds (34). Read success at the END only:
  robosuite's check (t ≤ 0.14 while the peg half-length is 0.13) can fire transiently on the approach.

Reseeding (``suites.robosuite_suites.reseed``) points every random draw of ``env.reset()`` at ``env.rng``: the placement
sampler(s), the objects they place (the hammer draws its head-flip from its own ``rng``, set at make
time) and the robots' initial joint noise (``robot.reset(rng=env.rng)``, already so in robosuite).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

TASKS = ("TwoArmLift", "TwoArmHandover", "TwoArmPegInHole")

POS_GAIN, ROT_GAIN = 10.0, 2.0
R0 = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # top-down grip site, default pose
NOMINAL_NORMAL = np.array([0.0, -1.0, 0.0])  # PegInHole: the hole's normal while robot1's site is at R0


# ---------------------------------------------------------------------------------------------- maths
def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _wrap_pi(a: float) -> float:
    """Angle in [−π, π)."""
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def _wrap_half_pi(a: float) -> float:
    """Angle modulo π in [−π/2, π/2) (a symmetric gripper's yaw)."""
    return float((a + np.pi / 2) % np.pi - np.pi / 2)


def _yaw(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def _axisangle(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis × angle, angle in [0, π]) of the rotation matrix R, via its quaternion."""
    tr = np.trace(R)
    # Shepperd: take the largest of 4w², 4x², 4y², 4z² for a well-conditioned square root
    cands = np.array([tr, R[0, 0], R[1, 1], R[2, 2]])
    i = int(np.argmax(cands))
    if i == 0:
        w = np.sqrt(max(1.0 + tr, 0.0)) / 2
        x, y, z = (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)
    elif i == 1:
        x = np.sqrt(max(1.0 + 2 * R[0, 0] - tr, 0.0)) / 2
        w, y, z = (R[2, 1] - R[1, 2]) / (4 * x), (R[0, 1] + R[1, 0]) / (4 * x), (R[0, 2] + R[2, 0]) / (4 * x)
    elif i == 2:
        y = np.sqrt(max(1.0 + 2 * R[1, 1] - tr, 0.0)) / 2
        w, x, z = (R[0, 2] - R[2, 0]) / (4 * y), (R[0, 1] + R[1, 0]) / (4 * y), (R[1, 2] + R[2, 1]) / (4 * y)
    else:
        z = np.sqrt(max(1.0 + 2 * R[2, 2] - tr, 0.0)) / 2
        w, x, y = (R[1, 0] - R[0, 1]) / (4 * z), (R[0, 2] + R[2, 0]) / (4 * z), (R[1, 2] + R[2, 1]) / (4 * z)
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    v = np.array([x, y, z])
    s = np.linalg.norm(v)
    if s < 1e-12:
        return np.zeros(3)
    return v / s * 2.0 * np.arctan2(s, min(w, 1.0))


# --------------------------------------------------------------------------------------- arm control
@dataclass
class Waypoint:
    """Target of one arm: the control point goes to ``pos``, the grip site's frame to ``R``.

    ``point`` returns the controlled point's live position (default: the grip site); ``ramp`` > 0
    moves the target linearly from where the point was at the phase start to ``pos`` over that many
    steps instead of jumping to it, and turns the target frame about world z by ``turn`` (rad) into
    ``R`` on the way (so a large turn goes the intended way round, not the shortest).
    """

    pos: np.ndarray
    R: np.ndarray
    grip: float = -1.0
    point: Callable[[], np.ndarray] | None = None
    ramp: int = 0
    turn: float = 0.0


class _Arm:
    """One robot's grip site, base frame and gripper, read from the live simulator state."""

    def __init__(self, env, idx: int):
        self.env, self.robot = env, env.robots[idx]
        self.site = self.robot.eef_site_id["right"]
        self.base = env.sim.model.body_name2id(self.robot.robot_model.root_body)
        self.has_gripper = self.robot.gripper["right"].dof > 0

    def pos(self) -> np.ndarray:
        return self.env.sim.data.site_xpos[self.site].copy()

    def rot(self) -> np.ndarray:
        return self.env.sim.data.site_xmat[self.site].reshape(3, 3).copy()

    def command(self, wp: Waypoint, start: np.ndarray | None, k: int) -> np.ndarray:
        """Action of this arm at step ``k`` of a phase (``start``: the control point at the phase start)."""
        cur = wp.point() if wp.point is not None else self.pos()
        goal, R = np.asarray(wp.pos, dtype=np.float64), wp.R
        if wp.ramp > 0 and start is not None:
            alpha = min(1.0, (k + 1) / wp.ramp)
            goal = start + alpha * (goal - start)
            R = _rz(-(1.0 - alpha) * wp.turn) @ R
        Rb = self.env.sim.data.body_xmat[self.base].reshape(3, 3)
        dpos = np.clip(POS_GAIN * (Rb.T @ (goal - cur)), -1.0, 1.0)
        drot = np.clip(ROT_GAIN * (Rb.T @ _axisangle(R @ self.rot().T)), -1.0, 1.0)
        a = [dpos, drot] + ([np.array([wp.grip])] if self.has_gripper else [])
        return np.concatenate(a)


@dataclass
class Phase:
    """``steps`` control steps; ``plan()`` returns one Waypoint per arm (robot0 first). It is called at
    the phase's first step, or at every step when ``live``."""

    name: str
    steps: int
    plan: Callable[[], list]
    live: bool = False


class Expert:
    """Runs a list of phases; subclasses build them. ``act()`` gives the next action (float64, in [−1, 1],
    robosuite's action length); ``finished`` is True once every phase has run."""

    def __init__(self, env):
        self.env = env
        self.arms = [_Arm(env, 0), _Arm(env, 1)]
        self.phases: list[Phase] = self.build()
        self.i, self.k = 0, 0  # phase index, step within it
        self.wps: list[Waypoint] | None = None
        self.starts: list[np.ndarray] = []
        self.finished = False
        self.steps = 0

    def build(self) -> list[Phase]:
        raise NotImplementedError

    @property
    def phase(self) -> str:
        return "done" if self.finished else self.phases[self.i].name

    def act(self) -> np.ndarray:
        if not self.finished:
            ph = self.phases[self.i]
            if self.k == 0 or ph.live:
                self.wps = ph.plan()
            if self.k == 0:
                self.starts = [wp.point() if wp.point is not None else arm.pos() for arm, wp in zip(self.arms, self.wps)]
        k = self.k if not self.finished else 10**9
        a = np.concatenate([arm.command(wp, s, k) for arm, wp, s in zip(self.arms, self.wps, self.starts)])
        if not self.finished:
            self.k += 1
            if self.k >= self.phases[self.i].steps:
                self.i, self.k = self.i + 1, 0
                self.finished = self.i >= len(self.phases)
        self.steps += 1
        return np.clip(a, -1.0, 1.0).astype(np.float64)

    # small helpers for the subclasses
    def hold(self, idx: int, grip: float) -> Waypoint:
        """Stay where the arm is now (position and orientation)."""
        arm = self.arms[idx]
        return Waypoint(arm.pos(), arm.rot(), grip)

    def body_pos(self, bid: int) -> np.ndarray:
        return self.env.sim.data.body_xpos[bid].copy()

    def body_rot(self, bid: int) -> np.ndarray:
        return self.env.sim.data.body_xmat[bid].reshape(3, 3).copy()


# -------------------------------------------------------------------------------------------- Lift
class LiftExpert(Expert):
    """TwoArmLift: both arms grasp their pot handle and lift it 25 cm. Success holds from the lift on."""

    ABOVE, DEPTH, LIFT = 0.10, 0.005, 0.25

    def build(self) -> list[Phase]:
        env = self.env
        self.pot = env.sim.model.body_name2id(env.pot.root_body)
        self.handle_sites = [env.handle0_site_id, env.handle1_site_id]
        self.grasp: list[Waypoint] = []

        def grasp_points() -> list[Waypoint]:
            hs = [env.sim.data.site_xpos[s].copy() for s in self.handle_sites]
            if hs[0][1] > hs[1][1]:  # robot0 (y < 0) takes the handle on its side
                hs = hs[::-1]
            R = _rz(_wrap_half_pi(_yaw(self.body_rot(self.pot)))) @ R0
            self.grasp = [Waypoint(h - [0.0, 0.0, self.DEPTH], R, -1.0) for h in hs]
            return self.grasp

        def offset(dz: float, grip: float) -> Callable[[], list]:
            return lambda: [Waypoint(g.pos + [0.0, 0.0, dz], g.R, grip) for g in self.grasp]

        def above() -> list[Waypoint]:
            grasp_points()
            return offset(self.ABOVE + self.DEPTH, -1.0)()

        return [
            Phase("above", 40, above),
            Phase("down", 30, offset(0.0, -1.0)),
            Phase("close", 15, offset(0.0, 1.0)),
            Phase("lift", 50, offset(self.LIFT, 1.0)),
            Phase("hold", 20, offset(self.LIFT, 1.0)),
        ]


# ---------------------------------------------------------------------------------------- Handover
class HandoverExpert(Expert):
    """TwoArmHandover: robot0 picks the hammer up and holds it out towards robot1, which takes the free
    end of the handle; robot0 lets go and backs off. Read success at the end."""

    ABOVE = 0.10
    GRASP0, GRASP1 = 0.045, -0.05  # m along the handle axis (towards the head) from the hammer origin
    CARRY = np.array([-0.25, 0.0, 1.05])
    UP0, RELEASE_UP, BACK_OFF = 0.18, 0.12, 0.15
    YAW_MIN = -np.pi / 4  # robot0's carry yaw (vs R0) no lower than this: joint-7 limit
    CARRY_RAMP = 50  # steps of the 70-step carry over which the target moves and turns

    def build(self) -> list[Phase]:
        env, m = self.env, self.env.sim.model
        self.hammer = m.body_name2id(env.hammer.root_body)
        self.handle_geom = env.hammer_handle_geom_id
        self.head_geom = m.geom_name2id(env.hammer.head_geoms[0])
        self.home1 = Waypoint(self.arms[1].pos(), R0.copy(), -1.0)
        w: dict[str, Waypoint] = {}

        def axis() -> np.ndarray:
            """Unit handle axis, pointing from the handle towards the head."""
            d = env.sim.data.geom_xpos[self.head_geom] - env.sim.data.geom_xpos[self.handle_geom]
            u = self.body_rot(self.hammer)[:, 2]
            return u if u @ d >= 0 else -u

        def grasp_wp(along: float) -> Waypoint:
            u = axis()
            p = env.sim.data.geom_xpos[self.handle_geom] + along * u
            return Waypoint(p, _rz(_wrap_half_pi(np.arctan2(u[1], u[0]))) @ R0, -1.0)

        def up(wp: Waypoint, dz: float, grip: float) -> Waypoint:
            return Waypoint(wp.pos + [0.0, 0.0, dz], wp.R, grip)

        def p_above0():
            w["g0"] = grasp_wp(self.GRASP0)
            return [up(w["g0"], self.ABOVE, -1.0), self.home1]

        def p_carry():
            u = axis()
            yaw = _yaw(w["g0"].R @ R0.T)  # the grasp yaw, in [−π/2, π/2)
            # turn so that u goes to −y (the free end to +y); the final yaw is ±π/2, but at −π/2 the
            # wrist (joint 7) runs into its limit once the arm reaches over to the carry point, so
            # stop that turn at YAW_MIN (the free end then points up to 45° off +y, towards −x)
            final = max(_wrap_pi(yaw - np.pi / 2 - np.arctan2(u[1], u[0])), self.YAW_MIN)
            w["carry"] = Waypoint(self.CARRY.copy(), _rz(final) @ R0, 1.0, ramp=self.CARRY_RAMP, turn=final - yaw)
            return [w["carry"], self.home1]

        def p_above1():
            w["g1"] = grasp_wp(self.GRASP1)
            return [up(w["carry"], 0.0, 1.0), up(w["g1"], self.ABOVE, -1.0)]

        g1_closed = lambda: up(w["g1"], 0.0, 1.0)  # noqa: E731
        return [
            Phase("0:above", 40, p_above0),
            Phase("0:down", 30, lambda: [w["g0"], self.home1]),
            Phase("0:close", 15, lambda: [up(w["g0"], 0.0, 1.0), self.home1]),
            Phase("0:up", 25, lambda: [up(w["g0"], self.UP0, 1.0), self.home1]),
            Phase("0:carry", 70, p_carry),
            Phase("1:above", 60, p_above1),
            Phase("1:down", 30, lambda: [up(w["carry"], 0.0, 1.0), w["g1"]]),
            Phase("1:close", 15, lambda: [up(w["carry"], 0.0, 1.0), g1_closed()]),
            Phase("0:open", 25, lambda: [up(w["carry"], 0.0, -1.0), g1_closed()]),
            Phase("0:up", 25, lambda: [up(w["carry"], self.RELEASE_UP, -1.0), g1_closed()]),
            Phase("0:back", 25, lambda: [Waypoint(w["carry"].pos + [0.0, -self.BACK_OFF, self.RELEASE_UP],
                                                  w["carry"].R, -1.0), g1_closed()]),
        ]


# -------------------------------------------------------------------------------------- PegInHole
class PegInHoleExpert(Expert):
    """TwoArmPegInHole: robot1 presents the hole, robot0 aligns the peg with its normal and slides it
    through. Read success at the END (robosuite's check can fire transiently on the approach)."""

    HOLE_AT = np.array([-0.15, 0.05, 1.0])  # where robot1 puts the hole centre
    STANDOFF = 0.33

    def build(self) -> list[Phase]:
        env = self.env
        self.R_peg = _rx(np.pi / 2) @ R0  # site z (and the peg) along +y

        def centre() -> np.ndarray:
            return hole_centre(env)

        def normal() -> np.ndarray:
            return self.body_rot(env.hole_body_id)[:, 2]

        def peg_mid() -> np.ndarray:
            return self.body_pos(env.peg_body_id)

        def hole_wp() -> Waypoint:
            return Waypoint(self.HOLE_AT.copy(), R0.copy(), point=centre)

        return [
            # first towards where the stand-off point will be once the hole is in place (chasing the live
            # hole while both arms swing round brings the peg tip within 3 cm of the moving hole), then
            # onto the live line through the hole centre along its normal
            Phase("approach", 40, lambda: [Waypoint(self.HOLE_AT + self.STANDOFF * NOMINAL_NORMAL, self.R_peg,
                                                    point=peg_mid), hole_wp()]),
            Phase("align", 40, lambda: [Waypoint(centre() + self.STANDOFF * normal(), self.R_peg, point=peg_mid),
                                        hole_wp()], live=True),
            Phase("insert", 36, lambda: [Waypoint(centre(), self.R_peg, point=peg_mid, ramp=36), hole_wp()],
                  live=True),
            Phase("hold", 34, lambda: [Waypoint(centre(), self.R_peg, point=peg_mid), hole_wp()], live=True),
        ]


# ------------------------------------------------------------------------------------------- API
_EXPERTS = {"TwoArmLift": LiftExpert, "TwoArmHandover": HandoverExpert, "TwoArmPegInHole": PegInHoleExpert}


def make_expert(task: str, env) -> Expert:
    """The scripted expert of ``task`` for one episode of ``env`` (the raw robosuite env, just reset)."""
    return _EXPERTS[task](env)


def hole_centre(env) -> np.ndarray:
    """PegInHole: the hole's centre, ``hole_main`` + R_hole (0.1, 0, 0) (as in robosuite's check)."""
    R = env.sim.data.body_xmat[env.hole_body_id].reshape(3, 3)
    return env.sim.data.body_xpos[env.hole_body_id] + R @ np.array([0.1, 0.0, 0.0])


def check_success(task: str, env) -> bool:
    """robosuite's own success check on the current state. Lift: any step; Handover and PegInHole: read it
    after the expert has ``finished``."""
    return bool(env._check_success())


def engaged_state(task: str, env) -> dict:
    """What ``engaged`` needs from the start of an episode (take it right after ``env.reset()``)."""
    if task == "TwoArmLift":
        return {"start": env.sim.data.body_xpos[env.pot_body_id].copy()}
    if task == "TwoArmHandover":
        return {"start": env.sim.data.body_xpos[env.hammer_body_id].copy()}
    return {}


def engaged(task: str, env, state: dict) -> bool:
    """Whether the task's object is engaged now. Lift: a gripper grasps its pot handle or the pot moved
    > 1 cm; Handover: either gripper grasps the hammer or it moved > 2 cm; PegInHole: the peg's tip (its
    +z end, the leading end once turned) is within 5 cm of the hole centre."""
    d = env.sim.data
    if task == "TwoArmLift":
        g0, g1 = env.robots[0].gripper["right"], env.robots[1].gripper["right"]
        return bool(env._check_grasp(g0, env.pot.handle0_geoms) or env._check_grasp(g1, env.pot.handle1_geoms)
                    or env._check_grasp(g0, env.pot.handle1_geoms) or env._check_grasp(g1, env.pot.handle0_geoms)
                    or np.linalg.norm(d.body_xpos[env.pot_body_id] - state["start"]) > 0.01)
    if task == "TwoArmHandover":
        return bool(any(env._check_grasp(r.gripper["right"], env.hammer) for r in env.robots)
                    or np.linalg.norm(d.body_xpos[env.hammer_body_id] - state["start"]) > 0.02)
    if task == "TwoArmPegInHole":
        R = d.body_xmat[env.peg_body_id].reshape(3, 3)
        tip = d.body_xpos[env.peg_body_id] + env.peg_length * R[:, 2]
        return bool(np.linalg.norm(tip - hole_centre(env)) < 0.05)
    raise KeyError(task)
