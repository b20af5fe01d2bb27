"""Scripted demonstrators for LIBERO-Goal and LIBERO-90 (docs/suites-libero.md, "Demonstrations").

Waypoint scripts on LIBERO's OSC_POSE controller, reading object poses from the simulator (the
policy sees only the state vector). Position: ``a[:3] = clip(10 (target - eef), +-vmax)``;
orientation: ``a[3:6] = clip(3 rotvec(R_des R^T), +-wmax)`` toward the gripper pointing down with the
fingers opening along world y (the Panda's pose after LIBERO's reset) turned by a yaw, or toward an
explicit orientation (the drawers, the rack); gripper -1 open, +1 closed. Each phase ends when the
hand is within its tolerance, after its step budget, or when its ``until`` condition holds.

LIBERO-Goal: all ten tasks (``goal_script``): rim-grasped bowl to the stove / plate / cabinet top and
into the opened top drawer, the cream cheese into the bowl, the wine bottle onto the cabinet and into
the rack, the knob turned by a wrist twist, the middle drawer pulled with the hand pointing at the
cabinet, the plate slid with the fingers inside its rim.

LIBERO-90: ``generic_pick_place`` reads a single On/In goal off the BDDL file and picks the object (bowls
and mugs by the rim, other objects across their short side), reads how it hangs in the hand, carries it
above everything and sets it down on / into the target. ``COVERED["libero-90"]`` (``LIBERO90_COVERED``,
36 tasks, >= 4 of 5 starts on 2026-12-16): bowls onto the plate / cabinet top / another bowl in
KITCHEN_SCENE1, 2, 4, 5, 9; everything into the basket or tray in LIVING_ROOM_SCENE1-4 (not the two
stack-and-place tasks); mugs onto plates and the pudding left / right of the plate in LIVING_ROOM_SCENE5-6;
the mugs right of the caddy in STUDY_SCENE3. Left to user-supplied demos: drawers, the microwave and the
stove knob; two-step goals (open / close and put, turn on and put, stack and place); targets inside a
drawer or on / under a shelf; the wine rack; the frying pan, the moka pot and the books (too wide for the
generic grasp: no caddy task is covered); and the tasks measured below 4/5 (listed at ``LIBERO90_COVERED``).
``generate_demos`` raises ``NoDemonstrator`` for a task that is not covered; ``python -m
suites.libero_demos`` prints each task's measured success.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .base import Episode, dart_action, scripted_demos, stable_seed

DEMO_TAIL_STEPS = 10  # demos keep this many steps after the first success
R_HOME = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # grip site, pointing down
BOWL_RIM = np.array([0.0, 0.034, 0.02])  # one finger inside the bowl, one outside its wall (notes)
GAIN = 10.0  # the hand's position action: GAIN * error (m), clipped to the phase's vmax
# Scripts version 2 (issue 21): a phase that ends on a tolerance moves at least this fast (action units,
# x 0.05 m per step commanded) until it is met. Proportional control alone slowed the hand to ~1 mm per
# step over a phase's last steps, so several near-identical frames were labelled "keep moving" and the
# next "close" (0.9 % of libero-goal's samples had such a twin: docs/results.md); now the switch falls
# between frames that differ. Counted holds, tracked pushes and phases ending on a condition keep
# proportional control. 0 restores version 1's scripts.
MIN_SPEED = 0.15


class NoDemonstrator(NotImplementedError):
    """The task has no scripted demonstrator: supply recorded demonstrations for it."""


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rotvec(r: np.ndarray) -> np.ndarray:
    """Axis-angle vector of rotation matrix ``r``."""
    cos = np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)
    ang = math.acos(cos)
    if ang < 1e-6:
        return np.zeros(3)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    n = np.linalg.norm(v)
    if n < 1e-9:  # ang ~ pi: axis from the diagonal
        axis = np.sqrt(np.maximum((np.diag(r) + 1) / 2, 0))
        return axis * ang
    return v / n * ang


@dataclass
class Phase:
    """Move the hand to ``target()`` (evaluated once, when the phase starts) with the gripper at ``grip``."""

    name: str
    target: Callable[[], np.ndarray]
    grip: float
    tol: float = 0.01
    steps: int = 80  # budget
    vmax: float = 1.0
    hold: int = 0  # run exactly this many steps (gripper closing / opening) instead of a tolerance
    yaw: float | None = None  # None: the script's yaw
    rot: np.ndarray | None = None  # an explicit hand orientation (site frame in the world), overrides yaw
    track: bool = False  # re-evaluate ``target()`` every step (pushing), not once
    wmax: float = 1.0  # orientation action limit
    until: Callable[[], bool] | None = None  # ends the phase when true (checked before each step)


class Script:
    """A list of phases run on one env; ``action()`` is the next action (None when all phases ran)."""

    def __init__(self, env, phases: list[Phase], yaw: float = 0.0, min_speed: float | None = None):
        self.env, self.phases, self.yaw = env, phases, yaw
        self.min_speed = MIN_SPEED if min_speed is None else min_speed
        self.i, self.t, self.goal = 0, 0, None

    def eef(self) -> np.ndarray:
        d = self.env.raw.sim.data
        return np.array(d.site_xpos[self.env._arm.eef_site_id["right"]])

    def rot(self) -> np.ndarray:
        d = self.env.raw.sim.data
        return np.array(d.site_xmat[self.env._arm.eef_site_id["right"]]).reshape(3, 3)

    def action(self) -> np.ndarray | None:
        while self.i < len(self.phases):
            ph = self.phases[self.i]
            if self.goal is None:
                self.goal, self.t = np.asarray(ph.target(), dtype=np.float64), 0
            elif ph.track:
                self.goal = np.asarray(ph.target(), dtype=np.float64)
            err = self.goal - self.eef()
            if ph.until is not None:
                done = self.t >= ph.steps or ph.until()
            else:
                done = self.t >= ph.hold if ph.hold else (np.linalg.norm(err) <= ph.tol or self.t >= ph.steps)
            if done:
                self.i, self.goal = self.i + 1, None
                continue
            self.t += 1
            if ph.rot is not None:
                r_des = ph.rot
            else:
                r_des = _rz(self.yaw if ph.yaw is None else ph.yaw) @ R_HOME
            a = np.zeros(7)
            a[:3] = np.clip(self.position_action(ph, err), -ph.vmax, ph.vmax)
            a[3:6] = np.clip(3.0 * _rotvec(r_des @ self.rot().T), -ph.wmax, ph.wmax)
            a[6] = ph.grip
            return a
        return None

    def position_action(self, ph: Phase, err: np.ndarray) -> np.ndarray:
        """GAIN * err, raised to ``min_speed`` (in norm) where the phase ends on reaching its tolerance."""
        v = GAIN * err
        n = float(np.linalg.norm(v))
        if self.min_speed and not ph.hold and ph.until is None and not ph.track and 0.0 < n < self.min_speed:
            v = v * (self.min_speed / n)
        return v


# ---- scripts ---------------------------------------------------------------------------------------------
def _geom_corners(env, body: str, collision_only: bool = False) -> np.ndarray:
    """World corners (n, 3) of the bounding boxes of every geom under ``body`` (collision geoms only
    with ``collision_only``)."""
    m, d = env.raw.sim.model, env.raw.sim.data
    bid = env.raw.obj_body_id[body]
    pts = []
    for g in range(m.ngeom):
        if collision_only and not (m.geom_contype[g] or m.geom_conaffinity[g]):
            continue
        b = m.geom_bodyid[g]
        while b not in (0, bid):
            b = m.body_parentid[b]
        if b != bid:
            continue
        c, h = m.geom_aabb[g][:3], m.geom_aabb[g][3:]
        r = d.geom_xmat[g].reshape(3, 3)
        for sx in (-1, 1):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    pts.append(d.geom_xpos[g] + r @ (c + h * [sx, sy, sz]))
    return np.asarray(pts)


def _long_axis_yaw(env, body: str) -> float:
    """Yaw (rad) of an object's long horizontal axis, from its geoms' bounding boxes in the world."""
    p = _geom_corners(env, body)[:, :2]
    p = p - p.mean(0)
    w, v = np.linalg.eigh(p.T @ p)
    ax = v[:, np.argmax(w)]
    return math.atan2(ax[1], ax[0])


def _wrap_half_pi(a: float) -> float:
    """The equivalent gripper yaw (a gripper is symmetric under a half turn) nearest to 0."""
    return (a + math.pi / 2) % math.pi - math.pi / 2


def pick_place_phases(env, ref: list, obj: str, place: Callable[[], np.ndarray], offset=(0.0, 0.0, 0.0),
                      lift_z: float = 1.15, release_z: float = 0.95, yaw: float = 0.0,
                      place_offset=None, rot: np.ndarray | None = None, descend_steps: int = 60,
                      approach_z: float | None = None, release_obj_z: float | None = None) -> list[Phase]:
    """Grasp ``obj`` at its position + ``offset``, lift to ``lift_z``, carry over ``place()`` (+ the same
    xy offset, or ``place_offset``), lower the hand to ``release_z``, open, retreat (``ref[0]``: the script).
    The hand points down turned by ``yaw``, or holds ``rot``; ``approach_z``: come down from that height
    (straight down onto the grasp) instead of from 10 cm above it. ``release_obj_z``: the lowering ends
    once the object's origin is at or below that height (an observed quantity) instead of when the hand
    is within tolerance of ``release_z``: a heavy object held far out makes the hand sag short of its
    target (a steady-state error of the position controller), and the hand then hangs, unmoving, until
    the phase's step budget ends it, a counter the observation does not show."""
    offset = np.asarray(offset, dtype=np.float64)
    at = offset if place_offset is None else np.asarray(place_offset, dtype=np.float64)
    pos = lambda: env._place(obj)
    up = lambda p, z: np.array([p[0], p[1], z])
    eef = lambda: ref[0].eef()
    return [
        Phase("above", lambda: (pos() + offset + [0, 0, 0.10]) if approach_z is None else
              up(pos() + offset, approach_z), -1, tol=0.01, steps=100, yaw=yaw, rot=rot),
        Phase("descend", lambda: pos() + offset, -1, tol=0.006, steps=descend_steps, vmax=0.5, yaw=yaw, rot=rot),
        Phase("close", lambda: eef(), 1, hold=12, yaw=yaw, rot=rot),
        Phase("lift", lambda: up(eef(), lift_z), 1, tol=0.02, steps=80, yaw=yaw, rot=rot),
        Phase("carry", lambda: up(place() + at, lift_z), 1, tol=0.015, steps=120, yaw=yaw, rot=rot),
        Phase("lower", lambda: up(place() + at, release_z), 1, tol=0.01, steps=60, vmax=0.5, yaw=yaw, rot=rot,
              until=None if release_obj_z is None else (lambda: pos()[2] <= release_obj_z)),
        Phase("open", lambda: eef(), -1, hold=10, yaw=yaw, rot=rot),
        Phase("retreat", lambda: eef() + [0, 0, 0.10], -1, tol=0.02, steps=30, yaw=yaw, rot=rot),
    ]


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot(axis, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit vector ``axis`` (Rodrigues)."""
    u = np.asarray(axis, dtype=np.float64)
    u = u / np.linalg.norm(u)
    k = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def _script(env, phases_fn, **kw) -> Script:
    """A Script from ``phases_fn(ref)`` whose phases reach the script through ``ref[0]``."""
    ref: list = []
    s = Script(env, phases_fn(ref), **kw)
    ref.append(s)
    return s


def pick_place(env, obj: str, place: Callable[[], np.ndarray], offset=(0.0, 0.0, 0.0), lift_z: float = 1.15,
               release_z: float = 0.95, yaw: float = 0.0, place_offset=None,
               release_obj_z: float | None = None) -> Script:
    """``pick_place_phases`` as one script."""
    return _script(env, lambda ref: pick_place_phases(env, ref, obj, place, offset, lift_z, release_z, yaw,
                                                      place_offset, release_obj_z=release_obj_z), yaw=yaw)


def turn_on_stove(env, z: float = 0.94, yaw: float = 0.9, knob_body: str = "flat_stove_1_button") -> Script:
    """Grasp the knob's handle (a bar along x over the pivot, 2.5 cm thick in y, top at z ~0.955) with the
    fingers across it, centred on the pivot, then turn the wrist by ``yaw`` (+q turns the knob on, at
    q >= 0.5; the joint has damping but no spring, so it stays on), open and lift."""
    m, d = env.raw.sim.model, env.raw.sim.data
    p = np.array(d.xpos[m.body_name2id(knob_body)]) * [1, 1, 0] + [0, 0.0015, z]
    s: Script
    phases = [
        Phase("above", lambda: p + [0, 0, 0.08], -1, tol=0.01, steps=100),
        Phase("down", lambda: p, -1, tol=0.006, steps=40, vmax=0.5),
        Phase("close", lambda: p, 1, hold=12),
        Phase("turn", lambda: p, 1, hold=25, yaw=yaw),
        Phase("open", lambda: s.eef(), -1, hold=8, yaw=yaw),
        Phase("lift", lambda: s.eef() + [0, 0, 0.10], -1, tol=0.02, steps=30, yaw=yaw),
    ]
    s = Script(env, phases)
    return s


def r_forward(beta: float = 0.26) -> np.ndarray:
    """The hand pointing along world -y (toward the cabinet's drawer fronts), tipped down by ``beta`` rad,
    fingers opening in the vertical plane (site x = opening axis, site z = approach axis). Of the two
    equivalent hands (a half turn about the approach axis) this is the one 75 degrees from ``R_HOME``
    (a rotation about -x); the other is a half turn away, where the rotation vector flips between steps."""
    cb, sb = math.cos(beta), math.sin(beta)
    approach, opening = np.array([0.0, -cb, -sb]), np.array([0.0, sb, -cb])
    return np.stack([opening, np.cross(approach, opening), approach], axis=1)


DRAWER_HANDLES = {"top": "wooden_cabinet_1_g18", "middle": "wooden_cabinet_1_g29", "bottom": "wooden_cabinet_1_g40"}


def drawer_phases(env, level: str, ref: list, pull: float = 0.20, beta: float = 0.26, high: float = 1.18,
                  handles: dict | None = None, back: bool = True) -> list[Phase]:
    """Open a drawer of the cabinet (its front faces +y; a drawer opens along +y, open at q < -0.14): turn
    the hand to point at the cabinet (``r_forward``: from above, the drawer above blocks the middle and
    bottom handles) while moving high over the table objects, drop to the handle's height 12 cm in front of
    it, close the fingers on the bar from the front (one finger above it, one below), pull it ``pull`` m
    toward +y (0.20: past the joint's 0.16 m travel), open (and back off). ``beta`` tips the hand down so
    the palm clears the plate's rim below it and the top drawer's handle above it. ``ref[0]``: the script."""
    m, d = env.raw.sim.model, env.raw.sim.data
    gid = m.geom_name2id((handles or DRAWER_HANDLES)[level])
    hc = np.array(d.geom_xpos[gid])
    r = r_forward(beta)
    eef = lambda: ref[0].eef()
    out = [
        Phase("lift", lambda: eef() * [1, 1, 0] + [0, 0, high], -1, tol=0.03, steps=30),
        Phase("over", lambda: hc * [1, 1, 0] + [0, 0.12, high], -1, tol=0.02, steps=100, rot=r, wmax=0.5),
        Phase("front", lambda: hc + [0, 0.12, 0], -1, tol=0.01, steps=60, rot=r),
        Phase("approach", lambda: hc + [0, -0.002, 0], -1, tol=0.006, steps=60, vmax=0.6, rot=r),
        Phase("close", lambda: hc + [0, -0.002, 0], 1, hold=10, rot=r),
        Phase("pull", lambda: hc + [0, pull, 0], 1, tol=0.008, steps=50, rot=r),
        Phase("open", lambda: eef(), -1, hold=6, rot=r),
    ]
    if back:
        out.append(Phase("back", lambda: eef() + [0, 0.08, 0], -1, tol=0.02, steps=30, rot=r))
    return out


def open_drawer(env, level: str = "middle") -> Script:
    return _script(env, lambda ref: drawer_phases(env, level, ref))


BOWL_RADIUS = 0.054  # m: the akita bowl's outer radius (its bounding box is 0.108 m across)
BOWL_RIM_X = np.array([0.034, 0.0, 0.02])  # the rim grasp on the bowl's +x side, fingers along x (yaw 90 deg)


def top_drawer_and_bowl(env, obj: str = "akita_black_bowl_1", region: str = "wooden_cabinet_1_top_region",
                        pull: float = 0.15, tilt: float = 0.5, phi: float = 0.0,
                        slide_margin: float | None = None) -> Script:
    """Open the top drawer to q ~ -0.145 (not all the way: fully open, its front stands over the bowl's
    usual place), raise the hand turning it back to pointing down (fingers along x),
    rim-grasp the bowl at ``phi`` rad round its rim from +x toward +y with the hand tilted ``tilt`` rad
    about the fingers' axis (the bowl sits just in front of the drawer: an upright palm hits the
    drawer's front), lower it into the drawer, centred in y between the cabinet's front edge and the
    drawer's front (read after the drawer opened), at the region site's x. Fails where the bowl stands
    so close to the cabinet (its centre under 0.245 m in front of the cabinet's origin) that the open
    drawer overhangs its back: the outer finger lands on the drawer's handle.

    ``phi = 0.35, slide_margin = 0.015`` (tried as libero-goal version 6 on 2026-12-24, not kept): the grasp
    clear of the handle, then a slide of the grasped bowl toward +y until its back edge is ``slide_margin`` in
    front of the drawer's front (both read when the slide starts), before the lift (without it the lifted bowl
    catches under the drawer and slips out). The demonstrator then succeeds from 16 of 16 training starts
    (7 of 16 without) and 20 of 20 of LIBERO's states (experiments/top_drawer_phases.py --slide), but MT-ACT
    trained on its demos scored 0 of 20 on the task against 8 (docs/results.md, "The slide variant")."""
    m, d = env.raw.sim.model, env.raw.sim.data
    base = m.body_name2id("wooden_cabinet_1_base")
    drawer = m.body_name2id("wooden_cabinet_1_cabinet_top")
    front0 = float(d.xpos[drawer][1])  # the drawer body at q = 0 sits at the cabinet's origin
    cab_front = float(d.xpos[base][1]) + 0.078  # the cabinet's front edge (top board ends at y = -0.17)
    u = np.array([math.cos(phi), math.sin(phi), 0.0])  # the fingers' axis: radial at the grasp point
    grasp = np.array([0.034 * u[0], 0.034 * u[1], 0.02])  # a rim grasp at angle phi round the bowl
    yaw = phi + math.pi / 2
    rot = _rot(u, -tilt) @ _rz(yaw) @ R_HOME  # tilted about the fingers' axis: the palm leans to +y

    drawer_front = lambda: float(d.xpos[drawer][1]) - front0 + cab_front  # the open drawer's front (world y)

    def place():
        front = drawer_front() - 0.005
        y = 0.5 * (cab_front + front)
        return np.array([env._place(region)[0], y, 0.0])

    def phases(ref):
        eef = lambda: ref[0].eef()
        out = lambda: max(0.0, drawer_front() + slide_margin - (env._place(obj)[1] - BOWL_RADIUS))
        pp = pick_place_phases(env, ref, obj, place, grasp, 1.20, 1.105, yaw, rot=rot, descend_steps=30)
        slide = [] if slide_margin is None else [
            Phase("slide", lambda: eef() + [0, out(), 0.01], 1, tol=0.01, steps=40, yaw=yaw, rot=rot)]
        return [*drawer_phases(env, "top", ref, pull=pull, back=False),
                Phase("rise", lambda: eef() + [0, 0.04, 0.12], -1, tol=0.02, steps=40, rot=rot, wmax=0.6),
                *pp[:3], *slide, *pp[3:]]  # above, descend, close, (slide), lift, carry, lower, open, retreat
    return _script(env, phases, yaw=yaw)


def drag_phases(env, ref: list, obj: str, goals: list[Callable[[], np.ndarray]], z: float = 0.912,
                lead: float = 0.045, reach: float = 0.01, via_reach: float = 0.02, yaw: float = 0.0,
                steps: int = 120, yaws: list[float] | None = None) -> list[Phase]:
    """Slide a dish (the plate) over the table through the points ``goals`` (callables, read every step):
    the closed fingers go down inside its rim, pressing on its floor, and the hand moves ``lead`` m ahead
    of the dish's centre toward the current point, so the fingers push the rim's inner face and friction
    keeps the dish flat (pushing its outer rim from behind is blocked near the cabinet, and a finger on
    the sloped rim tips the plate up). A point is passed within ``via_reach`` (the last: ``reach``);
    then the hand lifts. Objects in the way are shoved. ``yaws``: the hand's yaw on each leg (the
    fingers' closing axis along the push works; pushing with the fingers' narrow side tips the dish)."""
    pos = lambda: env._place(obj)
    eef = lambda: ref[0].eef()

    def ahead(goal):
        p = pos()
        dv = (goal() - p)[:2]
        n = float(np.linalg.norm(dv))
        q = p[:2] + dv / max(n, 1e-6) * min(lead + n, lead + 0.03)
        return np.array([q[0], q[1], z])

    out = [Phase("above", lambda: pos() * [1, 1, 0] + [0, 0, 1.0], 1, tol=0.01, steps=80, yaw=yaw),
           Phase("down", lambda: pos() * [1, 1, 0] + [0, 0, z], 1, tol=0.006, steps=40, vmax=0.5, yaw=yaw)]
    for k, g in enumerate(goals):
        r = reach if k == len(goals) - 1 else via_reach
        w = yaws[k] if yaws else yaw
        if k:  # back to the dish's centre first (and turn): on the rim, the fingers ride up it
            out.append(Phase(f"centre{k}", lambda: pos() * [1, 1, 0] + [0, 0, z], 1, tol=0.008, steps=20,
                             vmax=0.3, yaw=w, track=True))
        out.append(Phase(f"drag{k}", lambda g=g: ahead(g), 1, steps=steps, vmax=0.4, yaw=w, track=True,
                         until=lambda g=g, r=r: float(np.linalg.norm((pos() - g())[:2])) < r))
    out.append(Phase("lift", lambda: eef() + [0, 0, 0.08], 1, tol=0.02, steps=20, yaw=w))
    return out


def push_plate(env, plate: str = "plate_1", region: str = "main_table_stove_front_region", aim=(0.025, 0.025)
               ) -> Script:
    """Slide the plate (``drag_phases``) toward the region's centre + ``aim`` (still inside its 4 cm half
    size): the cream cheese sits on the way and is shoved ahead; aimed at the centre, the cheese ends up
    at the plate's -x rim and the plate climbs onto it (4 of 10 starts failed so). Pushing in two legs
    (+y past the cheese, then -x) tipped the plate on the -x leg."""
    return _script(env, lambda ref: drag_phases(env, ref, plate, [lambda: env._place(region) + [aim[0], aim[1], 0.0]],
                                                lead=0.035))


def bottle_to_rack(env, bottle: str = "wine_bottle_1", rack: str = "wine_rack_1", theta: float = 1.03,
                   slot: float = 0.07, base_at=(0.065, 0.24), grasp_h: float = 0.12) -> Script:
    """Lay the bottle in the wine rack. The rack is a board sloping up toward -y (about 31 degrees) with a
    lip at its front edge and a post in the middle that splits it into two 12.5 cm slots: the bottle (16
    cm) lies along the slope, base down against the lip, neck up the board; LIBERO's region check wants
    the base within a 2.2 cm thick slab along the board. Neck grasp from above (fingers along x, 12 cm up
    the bottle), lift, tilt the hand ``theta`` about x (the bottle now points down the slope), come down
    onto the slot at ``slot`` m from the post along x, with the base at ``base_at`` (y, z) from the rack's
    origin, 8 cm off the board, then 1.5 cm off it, open, back off."""
    d = env.raw.sim.data
    rk = np.array(d.xpos[env.raw.obj_body_id[rack]])
    a = np.array([0.0, math.sin(theta), -math.cos(theta)])  # the bottle's axis, neck -> base
    n = np.array([0.0, math.cos(theta), math.sin(theta)])  # the board's normal
    grip = rk + [slot, base_at[0], base_at[1]] - grasp_h * a
    yaw = math.pi / 2
    r = _rx(theta) @ _rz(yaw) @ R_HOME
    pos = lambda: env._place(bottle)
    off = np.array([0.0, 0.0, grasp_h])

    def phases(ref):
        eef = lambda: ref[0].eef()
        return [
            Phase("above", lambda: pos() + off + [0, 0, 0.08], -1, tol=0.01, steps=100, yaw=yaw),
            Phase("descend", lambda: pos() + off, -1, tol=0.006, steps=40, vmax=0.5, yaw=yaw),
            Phase("close", lambda: eef(), 1, hold=12, yaw=yaw),
            Phase("lift", lambda: eef() * [1, 1, 0] + [0, 0, 1.35], 1, tol=0.02, steps=60, yaw=yaw),
            Phase("tilt", lambda: eef(), 1, hold=30, rot=r, wmax=0.5),
            Phase("pre", lambda: grip + 0.08 * n, 1, tol=0.01, steps=80, rot=r),
            Phase("lower", lambda: grip + 0.015 * n, 1, tol=0.008, steps=40, vmax=0.4, rot=r),
            Phase("open", lambda: eef(), -1, hold=10, rot=r),
            Phase("back", lambda: eef() + 0.08 * n - 0.05 * a, -1, tol=0.02, steps=30, rot=r),
        ]
    return _script(env, phases)


def _site(env, name: str) -> Callable[[], np.ndarray]:
    return lambda: env._place(name)


CHEESE_GRASP = np.array([0.0, 0.0, 0.0])  # grip site at the box's origin height: fingers reach the table
# (the earlier +1 cm put the finger pads above the 1.8 cm tall box, and they closed on nothing)


def goal_script(env, task_id: str) -> Script:
    """The scripted demonstrator of one LIBERO-Goal task (NoDemonstrator where there is none)."""
    bowl = "akita_black_bowl_1"
    if task_id == "put_the_bowl_on_the_stove":
        return pick_place(env, bowl, _site(env, "flat_stove_1_cook_region"), BOWL_RIM, 1.15, 0.96)
    if task_id == "put_the_bowl_on_the_plate":
        return pick_place(env, bowl, _site(env, "plate_1"), BOWL_RIM, 1.15, 0.95)
    if task_id == "put_the_bowl_on_top_of_the_cabinet":
        return pick_place(env, bowl, _site(env, "wooden_cabinet_1_top_side"), BOWL_RIM, 1.27, 1.157)
    if task_id == "put_the_cream_cheese_in_the_bowl":
        # fingers (site x = world y at yaw 0) across the box's short side: yaw = the long axis's yaw
        yaw = _wrap_half_pi(_long_axis_yaw(env, "cream_cheese_1"))
        return pick_place(env, "cream_cheese_1", _site(env, bowl), CHEESE_GRASP, 1.10, 0.98, yaw=yaw)
    if task_id == "put_the_wine_bottle_on_top_of_the_cabinet":
        # version 3: released once the bottle's base is 4.5 cm over the cabinet's top (z 1.127). Version 2
        # lowered the hand to 1.127 + 0.12 + 0.02, which it often could not reach: holding the bottle it
        # sagged 2 cm short (the base 3.7 cm up) and hung there, unmoving, until the 60 steps ran out
        return pick_place(env, "wine_bottle_1", _site(env, "wooden_cabinet_1_top_side"), np.array([0, 0, 0.12]),
                          1.30, 1.127 + 0.12 + 0.02, release_obj_z=1.127 + 0.045)
    if task_id == "turn_on_the_stove":
        return turn_on_stove(env)
    if task_id == "open_the_middle_drawer_of_the_cabinet":
        return open_drawer(env, "middle")
    if task_id == "put_the_wine_bottle_on_the_rack":
        return bottle_to_rack(env)
    if task_id == "push_the_plate_to_the_front_of_the_stove":
        return push_plate(env)
    if task_id == "open_the_top_drawer_and_put_the_bowl_inside":
        return top_drawer_and_bowl(env)
    raise NoDemonstrator(f"libero-goal task {task_id!r} has no scripted demonstrator yet; supply recorded demos")


# ---- LIBERO-90: one generic pick-and-place from the BDDL goal --------------------------------------------
def _aabb(env, body: str, collision_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """World bounding box (lo, hi) of an object's or fixture's geoms (collision geoms by default)."""
    p = _geom_corners(env, body, collision_only)
    return p.min(0), p.max(0)


PICK_PLACE_PREDICATES = ("on", "in")
MAX_GRASP_WIDTH = 0.075  # m: the Panda's fingers open 8 cm
FINGER_REACH = 0.025  # m: the grip site at most this far below an object's top (with it 3.1 cm below the
# milk carton's top the palm sat on the carton and slid off it; measured 2026-12-17)
GRASP_H = (0.008, 0.05)  # m: the grasp height range above an object's bottom (half its height inside it)
LIFT_CLEARANCE = 0.04  # m: the carried object's bottom this far above every object's and the target's top
RELEASE_GAP = 0.025  # m: the object's bottom this far above the target's top when the fingers open
MAX_LIFT_Z = 1.40


def _target_top(env, task_id: str, target: str) -> Callable[[], float]:
    """The height the carried object's bottom must clear at the target: a bounding-box top for objects and
    containers (a region site's parent), the site's height for regions on the table. NoDemonstrator for
    a region inside a drawer or a shelf."""
    raw = env.raw
    if target in raw.object_sites_dict:
        parent = getattr(raw.object_sites_dict[target], "parent_name", None)
        if any(k in target for k in ("drawer", "_top_region", "_middle_region", "_bottom_region")) and \
                "contain" not in target:
            raise NoDemonstrator(f"{task_id}: {target!r} is inside a fixture (a drawer or a shelf)")
        if parent in raw.objects_dict or (parent in raw.fixtures_dict and "table" not in parent):
            return lambda: max(float(env._place(target)[2]), float(_aabb(env, parent)[1][2]))
        return lambda: float(env._place(target)[2])
    if target in raw.objects_dict or target in raw.fixtures_dict:
        return lambda: float(_aabb(env, target)[1][2])
    raise NoDemonstrator(f"{task_id}: unknown target {target!r}")


def _holder(env, target: str, top: Callable[[], float]) -> tuple[str | None, Callable[[], float]]:
    """The object that will hold the placed one (the target object, or a region's parent object: a basket,
    a tray, a caddy; None for regions on the table or on a fixture) and the height to lower the object's
    bottom toward: a region's bottom, or 2 cm below an object's top (the phase stops on contact)."""
    raw = env.raw
    if target in raw.objects_dict:
        return target, lambda: top() - 0.02
    parent = getattr(raw.object_sites_dict.get(target), "parent_name", None)
    if parent not in raw.objects_dict:
        return None, top
    d = raw.sim.data
    return parent, lambda: float(d.get_site_xpos(target)[2] - np.abs(d.get_site_xmat(target) @
                                                                     raw.object_sites_dict[target].size)[2])


BOWL_SIDES = tuple(math.pi / 2 + k * math.pi / 4 for k in (0, 6, 4, 2, 7, 1, 5, 3))  # +y first, then +x, -y, -x, ...
MUG_RIM_IN = 0.005  # m: the grasp point this far inside the mug's outer radius, about the wall's middle (the
# fingers close symmetrically: centred on the wall, closing them does not drag the mug sideways)


HAND_HALF = (0.10, 0.03)  # m: the hand's footprint round the grip site, half along / across the fingers' axis
SIDE_CLEARANCE = 0.02  # m: keep the preferred rim side while the hand's footprint clears others by this


def _clearance(env, obj: str, xy: np.ndarray, yaw: float, z: float) -> float:
    """Horizontal distance from the hand's footprint (grip site at ``xy``, turned by ``yaw``) to the nearest
    bounding box of another object or a fixture (not the table) whose top is above ``z`` - 1 cm."""
    a = np.array([-math.sin(yaw), math.cos(yaw)])  # the fingers' axis (world y at yaw 0)
    b = np.array([a[1], -a[0]])
    pts = [xy + s * HAND_HALF[0] * a + t * HAND_HALF[1] * b for s in np.linspace(-1, 1, 9) for t in (-1, 0, 1)]
    best = math.inf
    for n in [*env.raw.objects_dict, *env.raw.fixtures_dict]:
        if n == obj or "table" in n or "floor" in n:
            continue
        lo, hi = _aabb(env, n)
        if hi[2] < z - 0.01:
            continue
        for p in pts:
            best = min(best, float(np.linalg.norm(np.maximum(np.maximum(lo[:2] - p, p - hi[:2]), 0.0))))
    return best


def _pick_side(env, obj: str, centre: np.ndarray, radius: float, angles, z: float) -> tuple[np.ndarray, float]:
    """(grasp xy, yaw) of a rim grasp at ``radius`` from ``centre``, fingers radial: the first of ``angles``
    (rad, round the rim from +x) whose hand footprint clears everything by ``SIDE_CLEARANCE``, else the
    one that clears most (the rim grasp on a bowl's +y side hit the cabinet behind it in KITCHEN_SCENE5)."""
    cands = []
    for phi in angles:
        xy = centre + radius * np.array([math.cos(phi), math.sin(phi)])
        yaw = _wrap_half_pi(phi - math.pi / 2)
        c = _clearance(env, obj, xy, yaw, z)
        if c >= SIDE_CLEARANCE:
            return xy, yaw
        cands.append((c, xy, yaw))
    _, xy, yaw = max(cands, key=lambda t: t[0])
    return xy, yaw


def _mug_rim(env, obj: str) -> tuple[np.ndarray, float]:
    """(world grasp point xy, yaw) of a rim grasp on a mug: on the side of its body square to the handle (the
    handle sticks out along the bounding box's long axis, on the side away from most of the geoms), the
    side nearer the robot (-x), fingers radial, across the wall."""
    p = _geom_corners(env, obj, collision_only=True)[:, :2]
    a = _long_axis_yaw(env, obj)
    u, v = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    pu, pv = p @ u, p @ v
    r = 0.5 * float(pv.max() - pv.min())  # the body's radius: its width square to the handle
    cu = float(pu.min()) + r if pu.max() - pu.mean() > pu.mean() - pu.min() else float(pu.max()) - r
    body = cu * u + 0.5 * float(pv.max() + pv.min()) * v
    side = -v if v[0] > 0 else v
    phi = math.atan2(side[1], side[0])
    return _pick_side(env, obj, body, r - MUG_RIM_IN, (phi, phi + math.pi), float(_aabb(env, obj)[1][2]) - FINGER_REACH)


def _grasp(env, task_id: str, obj: str) -> tuple[np.ndarray, float]:
    """(grasp point relative to the object's origin, hand yaw) for ``generic_pick_place``."""
    lo, hi = _aabb(env, obj)
    size, centre = hi - lo, 0.5 * (lo + hi) - env._place(obj)
    if "mug" in obj:  # rim grasp, the palm just above the rim
        xy, yaw = _mug_rim(env, obj)
        return np.array([*(xy - env._place(obj)[:2]), hi[2] - env._place(obj)[2] - FINGER_REACH]), yaw
    if "bowl" in obj:  # rim grasp: BOWL_RIM for the akita bowl (radius 5.35 cm -> 3.35 cm out, 2 cm up), on
        # the +y side (as LIBERO-Goal's) unless the hand would hit something there
        r = 0.5 * float(max(size[0], size[1]))
        xy, yaw = _pick_side(env, obj, env._place(obj)[:2] + centre[:2], r - 0.02, BOWL_SIDES, float(lo[2]) + 0.02)
        return np.array([*(xy - env._place(obj)[:2]), lo[2] - env._place(obj)[2] + 0.02]), yaw
    w = sorted(size[:2])
    if w[0] > MAX_GRASP_WIDTH:
        raise NoDemonstrator(f"{task_id}: {obj!r} is {w[0]:.3f} m wide at its narrowest")
    yaw = _wrap_half_pi(_long_axis_yaw(env, obj)) if w[1] > 1.25 * w[0] else 0.0
    grasp_h = max(float(np.clip(0.5 * size[2], *GRASP_H)), float(size[2]) - FINGER_REACH)
    return np.array([centre[0], centre[1], lo[2] - env._place(obj)[2] + grasp_h]), yaw


def generic_pick_place(env, task_id: str) -> Script:
    """A pick-and-place read off the task's BDDL goal: one ``(On|In object target)`` whose object is a
    movable object and whose target is an object (a plate, a bowl) or a region on the table or on a
    fixture's top (a basket's or tray's inside, a cabinet's top) -- not inside a drawer or a shelf.
    Grasp (``_grasp``): bowls by the rim (fingers across the wall, radius from the bounding box) on the
    first side round the rim where the hand clears the other objects and fixtures (``_pick_side``); mugs
    by the rim square to the handle, just under the rim (``_mug_rim``); other objects with the fingers
    across the short horizontal side (yaw from the long axis), at half height (0.8-5 cm up) but at most
    ``FINGER_REACH`` below the top; other objects wider than 7.5 cm both ways are not handled. When the lift starts the script reads where the object hangs in the hand (the grip site's
    height above its bottom and xy offset from its origin), carries it with its bottom ``LIFT_CLEARANCE``
    above every object's top, lowers it until its bottom is ``RELEASE_GAP`` above the target's top
    (``_target_top``) with its origin over the target's, and opens. NoDemonstrator for any other goal."""
    goals = env._goals[task_id]
    if len(goals) != 1 or len(goals[0]) != 3 or str(goals[0][0]).lower() not in PICK_PLACE_PREDICATES:
        raise NoDemonstrator(f"{task_id}: goal {goals} is not one On/In of an object")
    _, obj, target = goals[0]
    if obj not in env.raw.objects_dict:
        raise NoDemonstrator(f"{task_id}: {obj!r} is not a movable object")
    top = _target_top(env, task_id, target)
    offset, yaw = _grasp(env, task_id, obj)
    clear = max([float(_aabb(env, n)[1][2]) for n in env.raw.objects_dict] + [top()])
    place = lambda: env._place(target)
    holder, floor = _holder(env, target, top)
    held: dict = {}  # read when the lift starts: "hang" (grip site above the object's bottom), "xy", "z"

    def phases(ref):
        eef = lambda: ref[0].eef()

        def lift():
            e = eef()
            held["hang"] = float(e[2] - _aabb(env, obj)[0][2])
            held["xy"] = (e - env._place(obj))[:2]
            held["z"] = max(min(clear + LIFT_CLEARANCE + held["hang"], MAX_LIFT_Z), float(e[2]) + 0.10)
            return np.array([e[0], e[1], held["z"]])

        over = lambda z: np.array([*(place()[:2] + held["xy"]), z])
        ph = pick_place_phases(env, ref, obj, place, offset, 0.0, 0.0, yaw)
        ph[3] = Phase("lift", lift, 1, tol=0.02, steps=80, yaw=yaw)
        ph[4] = Phase("carry", lambda: over(held["z"]), 1, tol=0.015, steps=120, yaw=yaw)
        if holder is None:  # a region on the table or a fixture's top: open RELEASE_GAP above it
            ph[5] = Phase("lower", lambda: over(top() + RELEASE_GAP + held["hang"]), 1, tol=0.01, steps=60,
                          vmax=0.5, yaw=yaw)
        else:  # into / onto an object: down until the carried object touches it (a light carton let go
            # above the basket stuck to a finger pad and rose with the hand)
            ph[5] = Phase("lower", lambda: over(floor() + held["hang"]), 1, steps=60, vmax=0.5, yaw=yaw,
                          until=lambda: env.raw.check_contact(env.raw.get_object(obj), env.raw.get_object(holder)))
        return ph
    return _script(env, phases, yaw=yaw)


def libero90_script(env, task_id: str) -> Script:
    return generic_pick_place(env, task_id)


SCRIPTS = {"libero-goal": goal_script, "libero-90": libero90_script}


def has_demonstrator(suite, task_id: str) -> bool:
    return task_id in COVERED.get(suite.seed_name, ())


# LIBERO-90: the tasks where generic_pick_place reached >= 4 of 5 starts (3 LIBERO-sampler demo starts + eval
# init states 0, 1), measured 2026-12-16, one task at a time, with
#   python -m suites.libero --suite libero-90 --tasks <task> --demo 3 --eval 2
# (or measure(suite, tasks=[...], n_demo=3, n_eval=2)); each entry's x/5 is in its comment. Tried, below 4/5:
# KITCHEN_SCENE2 front bowl on the plate 3/5 and stacked on the middle bowl 2/5, KITCHEN_SCENE5 bowl on
# the cabinet 2/5, KITCHEN_SCENE6 mug 3/5, KITCHEN_SCENE7 white bowl on / right of the plate 3/5, 2/5,
# STUDY_SCENE1 mug right of the caddy 2/5.
LIBERO90_COVERED = (
    "KITCHEN_SCENE1_put_the_black_bowl_on_the_plate",  # 5/5
    "KITCHEN_SCENE1_put_the_black_bowl_on_top_of_the_cabinet",  # 5/5
    "KITCHEN_SCENE2_put_the_black_bowl_at_the_back_on_the_plate",  # 5/5
    "KITCHEN_SCENE2_put_the_middle_black_bowl_on_the_plate",  # 5/5
    "KITCHEN_SCENE2_put_the_middle_black_bowl_on_top_of_the_cabinet",  # 5/5
    "KITCHEN_SCENE2_stack_the_middle_black_bowl_on_the_back_black_bowl",  # 5/5
    "KITCHEN_SCENE4_put_the_black_bowl_on_top_of_the_cabinet",  # 5/5
    "KITCHEN_SCENE5_put_the_black_bowl_on_the_plate",  # 4/5
    "KITCHEN_SCENE9_put_the_white_bowl_on_top_of_the_cabinet",  # 5/5
    "LIVING_ROOM_SCENE1_pick_up_the_alphabet_soup_and_put_it_in_the_basket",  # 5/5
    "LIVING_ROOM_SCENE1_pick_up_the_cream_cheese_box_and_put_it_in_the_basket",  # 5/5
    "LIVING_ROOM_SCENE1_pick_up_the_ketchup_and_put_it_in_the_basket",  # 5/5
    "LIVING_ROOM_SCENE1_pick_up_the_tomato_sauce_and_put_it_in_the_basket",  # 5/5
    "LIVING_ROOM_SCENE2_pick_up_the_alphabet_soup_and_put_it_in_the_basket",  # 5/5
    "LIVING_ROOM_SCENE2_pick_up_the_butter_and_put_it_in_the_basket",  # 5/5
    "LIVING_ROOM_SCENE2_pick_up_the_milk_and_put_it_in_the_basket",  # 5/5
    "LIVING_ROOM_SCENE2_pick_up_the_orange_juice_and_put_it_in_the_basket",  # 5/5
    "LIVING_ROOM_SCENE2_pick_up_the_tomato_sauce_and_put_it_in_the_basket",  # 5/5
    "LIVING_ROOM_SCENE3_pick_up_the_alphabet_soup_and_put_it_in_the_tray",  # 5/5
    "LIVING_ROOM_SCENE3_pick_up_the_butter_and_put_it_in_the_tray",  # 5/5
    "LIVING_ROOM_SCENE3_pick_up_the_cream_cheese_and_put_it_in_the_tray",  # 5/5
    "LIVING_ROOM_SCENE3_pick_up_the_ketchup_and_put_it_in_the_tray",  # 5/5
    "LIVING_ROOM_SCENE3_pick_up_the_tomato_sauce_and_put_it_in_the_tray",  # 5/5
    "LIVING_ROOM_SCENE4_pick_up_the_black_bowl_on_the_left_and_put_it_in_the_tray",  # 5/5
    "LIVING_ROOM_SCENE4_pick_up_the_chocolate_pudding_and_put_it_in_the_tray",  # 5/5
    "LIVING_ROOM_SCENE4_pick_up_the_salad_dressing_and_put_it_in_the_tray",  # 4/5
    "LIVING_ROOM_SCENE5_put_the_red_mug_on_the_left_plate",  # 4/5
    "LIVING_ROOM_SCENE5_put_the_red_mug_on_the_right_plate",  # 5/5
    "LIVING_ROOM_SCENE5_put_the_white_mug_on_the_left_plate",  # 5/5
    "LIVING_ROOM_SCENE5_put_the_yellow_and_white_mug_on_the_right_plate",  # 5/5
    "LIVING_ROOM_SCENE6_put_the_chocolate_pudding_to_the_left_of_the_plate",  # 5/5
    "LIVING_ROOM_SCENE6_put_the_chocolate_pudding_to_the_right_of_the_plate",  # 5/5
    "LIVING_ROOM_SCENE6_put_the_red_mug_on_the_plate",  # 5/5
    "LIVING_ROOM_SCENE6_put_the_white_mug_on_the_plate",  # 5/5
    "STUDY_SCENE3_pick_up_the_red_mug_and_place_it_to_the_right_of_the_caddy",  # 5/5
    "STUDY_SCENE3_pick_up_the_white_mug_and_place_it_to_the_right_of_the_caddy",  # 5/5
)

COVERED = {"libero-goal": ("put_the_bowl_on_the_stove", "put_the_bowl_on_the_plate",
                           "put_the_bowl_on_top_of_the_cabinet", "put_the_wine_bottle_on_top_of_the_cabinet",
                           "put_the_cream_cheese_in_the_bowl", "turn_on_the_stove",
                           "open_the_middle_drawer_of_the_cabinet", "open_the_top_drawer_and_put_the_bowl_inside",
                           "push_the_plate_to_the_front_of_the_stove", "put_the_wine_bottle_on_the_rack"),
           "libero-90": LIBERO90_COVERED}


def rollout(env, task_id: str, seed: int, init_index: int, max_steps: int, tail: int | None = DEMO_TAIL_STEPS,
            suite_name: str = "libero-goal", noise: float = 0.0, noise_dims: tuple[int, ...] = (),
            noise_until: str = "end") -> dict:
    """Run the task's script from (seed, init_index); stop ``tail`` steps after the first success (or
    when the script ends / at ``max_steps``). Returns obs, actions, first-success step, outcome parts.
    With ``noise`` > 0 (DART, ``data.demo_noise``) the env executes ``dart_action`` of the script's action
    on ``noise_dims`` (seeded by the start, as every suite's DART stream) and the script's own action is
    recorded: the scripts read the hand's pose every step, so within a phase they correct the error.
    ``noise_until = "engaged"`` (``data.demo_noise_until``): the noise stops, for good, after the first step
    at which the task's target is engaged (``info["engaged"]``): the approach is perturbed, the contact not."""
    rng = np.random.default_rng(stable_seed("dart", seed, init_index)) if noise else None
    obs, info = env.reset(seed=seed, options={"init_index": init_index})
    script = SCRIPTS[suite_name](env, task_id)
    obs_l, act_l = [], []
    success_step, achieved, engaged = None, set(info["achieved"]), False
    for t in range(max_steps):
        a = script.action()
        if a is None:
            break
        obs_l.append(obs["state"] if isinstance(obs, dict) else obs)
        act_l.append(a.astype(np.float32))
        noisy = noise and not (noise_until == "engaged" and engaged)
        obs, _, _, truncated, info = env.step(dart_action(a, noise, noise_dims, rng) if noisy else a)
        achieved.update(info["achieved"])
        engaged |= info["engaged"]
        if info["success"] and success_step is None:
            success_step = t + 1
        if tail is not None and success_step is not None and t + 1 >= success_step + tail:
            break
        if truncated:
            break
    return {"obs": np.asarray(obs_l, np.float32), "actions": np.asarray(act_l, np.float32),
            "success_step": success_step, "achieved": achieved, "engaged": engaged, "steps": len(act_l),
            "end_success": bool(info["success"]), "phase": script.i}


def generate_demos(suite, n_per_task: int, seed: int, progress: bool = True, tasks=None,
                   noise: float = 0.0, resume=None, noise_until: str = "end") -> list[Episode]:
    """``n_per_task`` successful scripted demos per task from ``suite.demo_init`` starts (LIBERO's sampler,
    never an evaluation state; ``scripted_demos``, which caps the attempts per task at
    ``suites.base.max_demo_attempts(n)``). ``noise``, ``noise_until``: ``data.demo_noise`` (DART, ``rollout``)
    and ``data.demo_noise_until``."""
    tasks = tuple(tasks or suite.task_ids)
    missing = [t for t in tasks if t not in COVERED.get(suite.seed_name, ())]
    if missing:
        raise NoDemonstrator(f"{suite.name}: no scripted demonstrator for {len(missing)} of {len(tasks)} tasks "
                             f"({', '.join(missing[:4])}{', ...' if len(missing) > 4 else ''}); pass tasks= or "
                             f"supply recorded demonstrations (or train on {suite.seed_name}@covered)")

    def attempt(env, tid, s, k):
        ep = rollout(env, tid, s, k, suite.max_steps, suite_name=suite.seed_name, noise=noise,
                     noise_dims=suite.demo_noise_dims, noise_until=noise_until)
        return Episode(tid, ep["obs"], ep["actions"], True, start=(s, k)) if ep["success_step"] is not None else None

    return scripted_demos(suite, n_per_task, seed, attempt, progress=progress, tasks=tasks, resume=resume)


def measure(suite, tasks=None, n_demo: int = 5, n_eval: int = 5, seed: int = 0, log=print) -> dict:
    """Each task's script from ``n_demo`` training starts (``suite.demo_init``, LIBERO's sampler) and the
    first ``n_eval`` evaluation init states: {task: {"rate", "rows"}} (a row per start: kind, index,
    first-success step or None, steps, whether it still held at the end, tasks achieved, seconds)."""
    import time

    out = {}
    for tid in tuple(tasks or suite.task_ids):
        t0 = time.perf_counter()
        env = suite.make_env(tid)
        build = time.perf_counter() - t0
        rows = []
        starts = [("demo", i, *suite.demo_init(tid, i, seed)) for i in range(n_demo)] + \
                 [("eval", i, *suite.eval_init(tid, i)) for i in range(n_eval)]
        for kind, i, s, k in starts:
            t = time.perf_counter()
            ep = rollout(env, tid, s, k, suite.max_steps, tail=None, suite_name=suite.seed_name)
            rows.append({"kind": kind, "i": i, "init_index": k, "first": ep["success_step"], "steps": ep["steps"],
                         "end": ep["end_success"], "achieved": sorted(ep["achieved"]),
                         "s": round(time.perf_counter() - t, 1)})
            log(f"{tid} {rows[-1]}")
        ok = sum(r["first"] is not None for r in rows)
        out[tid] = {"rate": ok / max(len(rows), 1), "ok": ok, "n": len(rows), "build_s": round(build, 1), "rows": rows}
        log(f"RATE {tid}: {ok}/{len(rows)}")
    return out
