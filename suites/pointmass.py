"""pointmass-goal: a tiny numpy gymnasium env for fast tests and docs (not a stand-in for the real suites).

A point mass with inertia starts near the origin; four goals sit at the corners of a square. The
observation (position, velocity) does not show which goal is meant: only the instruction does, so
this is a language-needed suite in miniature, and reaching another corner is a ``wrong_task``.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

from suites.base import Episode, Suite, Task, dart_action, scripted_demos, stable_seed

GOALS = {
    "top-left": (-0.6, 0.6),
    "top-right": (0.6, 0.6),
    "bottom-left": (-0.6, -0.6),
    "bottom-right": (0.6, -0.6),
}
DT = 0.1  # s per control step
GAIN = 0.3  # velocity response to the action per step
RADIUS = 0.1  # success radius around a goal


class PointmassEnv(gym.Env):
    """2-D point mass: obs = (x, y, vx, vy); action = desired velocity in [-1, 1]^2 (first-order lag)."""

    metadata = {"render_modes": []}

    def __init__(self, task_id: str):
        self.task_id = task_id
        self.goal = np.array(GOALS[task_id], dtype=np.float64)
        self.observation_space = gym.spaces.Box(-2.0, 2.0, (4,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.pos = np.zeros(2)
        self.vel = np.zeros(2)

    def _obs(self):
        return np.concatenate([self.pos, self.vel]).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        init_index = (options or {}).get("init_index", 0)
        rng = np.random.default_rng([int(seed or 0), int(init_index)])
        self.pos = rng.uniform(-0.05, 0.05, size=2)
        self.vel = np.zeros(2)
        return self._obs(), {"success": False, "achieved": (), "ee_pos": (*self.pos, 0.0)}

    def render(self, size: int = 64, camera: str = "top") -> np.ndarray:
        """(size, size, 3) uint8 top-down image: the four goals (coloured squares, the instructed one
        outlined) and the point mass (black); image row 0 is the top (+y), column 0 the left (-x)."""
        img = np.full((size, size, 3), 255, dtype=np.uint8)

        def px(p):  # world [-1.5, 1.5]^2 -> pixel (row, col)
            return (int(round((1.5 - p[1]) / 3.0 * (size - 1))), int(round((p[0] + 1.5) / 3.0 * (size - 1))))

        colours = [(230, 80, 60), (60, 160, 70), (60, 90, 220), (220, 170, 40)]
        r = max(1, size // 24)
        for (name, g), c in zip(GOALS.items(), colours):
            y, x = px(g)
            img[max(0, y - r):y + r + 1, max(0, x - r):x + r + 1] = c
            if name == self.task_id:
                img[max(0, y - r - 1):y + r + 2, max(0, x - r - 1)] = 0
                img[max(0, y - r - 1):y + r + 2, min(size - 1, x + r + 1)] = 0
        y, x = px(self.pos)
        img[max(0, y - r):y + r + 1, max(0, x - r):x + r + 1] = 0
        return img

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self.vel = (1 - GAIN) * self.vel + GAIN * a
        self.pos = np.clip(self.pos + DT * self.vel, -1.5, 1.5)
        achieved = tuple(k for k, g in GOALS.items() if np.linalg.norm(self.pos - np.array(g)) < RADIUS)
        success = self.task_id in achieved
        info = {"success": success, "achieved": achieved, "engaged": False, "ee_pos": (*self.pos, 0.0)}
        return self._obs(), 0.0 + success, False, False, info


def expert_action(obs: np.ndarray, goal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Head for the goal at full speed with a little noise, slowing inside the last 0.15."""
    delta = goal - obs[:2]
    dist = np.linalg.norm(delta)
    speed = min(1.0, dist / 0.15)
    a = speed * delta / max(dist, 1e-8) + rng.normal(0, 0.05, size=2)
    return np.clip(a, -1, 1).astype(np.float32)


class PointmassDemonstrator:
    """``expert_action`` on the env's current observation, with the episode's noise stream (the one
    ``generate_demos`` draws from: ``default_rng(env_seed)``)."""

    def __init__(self, env, env_seed: int):
        self.env, self.rng = env, np.random.default_rng(env_seed)

    def act(self) -> np.ndarray:
        return expert_action(self.env._obs(), self.env.goal, self.rng)


class PointmassGoal(Suite):
    name = "pointmass-goal"
    version = "1"
    max_steps = 60
    obs_dim = 4
    action_dim = 2
    control_dt = DT
    cameras = ("top",)
    tasks = tuple(Task(k, f"move to the {k.replace('-', ' ')} corner", group="corners") for k in GOALS)

    def make_env(self, task_id: str):
        self.task(task_id)
        return PointmassEnv(task_id)

    def demonstrator(self, env, task_id: str, env_seed: int) -> PointmassDemonstrator:
        return PointmassDemonstrator(env, env_seed)

    demo_noise_dims = (0, 1)

    def generate_demos(self, n_per_task: int, seed: int, progress: bool = True, noise: float = 0.0,
                       resume=None, tasks=None) -> list[Episode]:
        """``n_per_task`` demos per task (``tasks``, default all; ``scripted_demos``; every attempt is kept, a miss as a failed
        demo); ``noise``: ``data.demo_noise`` (DART: ``dart_action``); ``resume``: go on from a smaller run."""

        def attempt(env, task_id, env_seed, init_index):
            obs, _ = env.reset(seed=env_seed, options={"init_index": init_index})
            rng = np.random.default_rng(env_seed)
            dart = np.random.default_rng(stable_seed("dart", env_seed, init_index)) if noise else None
            obs_l, act_l, extra = [], [], 0
            for _ in range(self.max_steps):
                a = expert_action(obs, env.goal, rng)
                obs_l.append(obs)
                act_l.append(a)
                obs, _, _, _, info = env.step(dart_action(a, noise, self.demo_noise_dims, dart) if noise else a)
                if info["success"]:
                    extra += 1
                    if extra > 5:  # a few steps past first success, so chunks near the end stay valid
                        break
            return Episode(task_id, np.stack(obs_l), np.stack(act_l), success=extra > 0, start=(env_seed, init_index))

        return scripted_demos(self, n_per_task, seed, attempt, progress=progress, tasks=tasks, resume=resume)
