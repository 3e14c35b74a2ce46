"""Scripted solvers: one policy per task that solves it through the environment's actions.

>>> policy = scripted_policy("fk", "microwave")
>>> action = policy.get_action(obs)

A domain is proven by solving it (docs/domains.md, "How the kitchen is proven"): for Meta-World
the policies are Meta-World's own (`metaworld.policies`); for the ten Franka Kitchen tasks they
are the controllers below. A kitchen controller works from the observation alone. It keeps its
own copy of the kitchen model, sets that copy's joints from the observed joint positions, and
reads kinematics (end-effector pose, Jacobian, gravity load) from it; it never reads or writes
the environment's simulator.

How a kitchen controller acts. The kitchen's action is a joint velocity in [-2, 2] rad/s that
the environment turns into a position-servo target (observed position + velocity x 0.08 s), so
an action is a joint displacement for the next control step. Each step the controller picks a
target pose for the end effector, solves for the joint displacement with damped least squares
on the arm's Jacobian (with a pull towards the reset posture in the Jacobian's null space), and
adds the displacement that holds the arm against gravity (the servos have no gravity
compensation: under zero actions the arm sinks about 30 cm in 50 steps). What it targets
follows from the observation alone, like Meta-World's scripted policies:

1. hand away from the handle: move, fingers open, to the arm posture planned for a point
   10 cm in front of it (in joint space), line up there, then move in;
2. hand at the handle, fingers open: close them;
3. hand at the handle, fingers closed on it: move the hand as the handle moves when the task's
   joint turns a little further towards its goal (the grasp pose is fixed in the frame of the
   body that carries the handle, so following it drags the door, knob, switch or cabinet);
   the kettle is lifted, carried upright above its goal and set down.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from salctl.envs.registry import check_task
from salctl.errors import SalctlError


class ScriptedPolicy(Protocol):
    """What `scripted_policy` returns."""

    def get_action(self, obs: np.ndarray) -> np.ndarray:
        """The action for observation ``obs`` (float32, in the action space)."""
        ...


def scripted_policy(domain: str, task: str,
                    reward_version: str | None = None) -> ScriptedPolicy:
    """The scripted solver of ``domain``/``task`` (for a versioned domain, the solver of its
    ``reward_version``, None: the current one).

    ``mw``: Meta-World's own scripted policy for the task. ``fk``: `KitchenSolver`. Any other
    domain (a plugin): the ``scripted_policy(task)`` function of its module
    (`salctl.envs.registry.Domain.module`), when it has one. An unknown domain or task, or a
    domain without solvers, is one `SalctlError` line naming the valid ones.
    """
    from salctl.envs.registry import DOMAINS

    check_task(domain, task)  # one line naming the valid domains or tasks
    factory = _SOLVERS.get(domain) or getattr(DOMAINS[domain].load(), "scripted_policy", None)
    if factory is None:
        having = [d for d in DOMAINS
                  if d in _SOLVERS or hasattr(DOMAINS[d].load(), "scripted_policy")]
        raise SalctlError(
            f"no scripted solvers for domain {domain!r} (its module {DOMAINS[domain].module} "
            f"has no scripted_policy(task)); domains with solvers: {', '.join(having)}"
        )
    if domain == "fk":
        return factory(task, reward_version)
    return factory(task)


@dataclass(frozen=True)
class Episode:
    """One episode's outcome."""

    first_success: int | None
    """Env steps until ``info["success"]`` was first 1 (None: never)."""
    final_success: bool
    """Success at the last step."""
    episode_return: float
    """Sum of the rewards."""
    steps: int


def run_episode(env, act, seed: int) -> Episode:
    """Run one whole episode of ``env`` from ``reset(seed=seed)``, acting with ``act(obs)``.

    The episode runs to truncation (it does not stop at the first success), so returns of
    different policies compare over the same number of steps.
    """
    obs, info = env.reset(seed=seed)
    first, total, steps = None, 0.0, 0
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(act(obs))
        steps += 1
        total += float(reward)
        if first is None and info["success"] >= 1.0:
            first = steps
        done = terminated or truncated
    return Episode(first, bool(info["success"] >= 1.0), total, steps)


# ---- Meta-World ---------------------------------------------------------------------------
class _MetaWorldPolicy:
    """Meta-World's scripted policy for one task, with float32 actions clipped to [-1, 1]."""

    def __init__(self, task: str):
        from metaworld.policies import ENV_POLICY_MAP

        self.task = task
        self._policy = ENV_POLICY_MAP[task]()

    def get_action(self, obs: np.ndarray) -> np.ndarray:
        a = self._policy.get_action(np.asarray(obs, dtype=np.float64))
        return np.clip(a, -1.0, 1.0).astype(np.float32)


# ---- Franka Kitchen -----------------------------------------------------------------------
# Observation layout of the kitchen tasks (salctl/envs/fk.py): robot qpos 0..8, robot qvel
# 9..17, object qpos 18..38 (the model's qpos 9..29), object qvel 39..58, goal 59..61.
_ROBOT_QPOS = slice(0, 9)
_OBJECT_QPOS = slice(18, 39)
_N_ARM = 7
_CONTROL_DT = 0.08
"""The kitchen's control step: 40 MuJoCo steps of 2 ms."""
_VEL_SCALE = 2.0
"""Action 1 is 2 rad/s (gymnasium-robotics' FrankaRobot ``act_rng``)."""

# The grasp orientation of the hand (columns: the end-effector site's x, y, z axes in the world):
# approach along world +y (into the kitchen), fingers closing along world x, site x up. It is
# the hand's orientation at reset, squared up; it grips the vertical handles and knob bars.
_R_FRONT = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
# For the kettle's handle, a bar along world x: the same approach turned 90 degrees about it,
# so that the fingers close along world z, above and below the bar.
_R_FRONT_TURNED = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class _Plan:
    """How one kitchen task is solved (distances in m, angles in rad)."""

    grasp_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Grasp point relative to the task's reach site, in world axes at reset."""
    rotation: np.ndarray | None = None
    """Hand orientation at the grasp (default `_R_FRONT`)."""
    overshoot: float = 0.03
    """Fraction of the travel past the goal that the hand aims for (success is judged at the
    goal or beyond, so aiming a little past it absorbs the grasp's slack)."""
    standoff: float = 0.10
    """Distance in front of the grasp point from which the hand moves in."""
    yaws: tuple[float, ...] = (0.0, 20.0, -20.0, 40.0, -40.0)
    """Turns of the hand about world z (degrees) tried in this order when planning: the first
    whose path the arm can follow without touching the kitchen is kept."""
    spin_free: bool = False
    """While holding, leave the hand free to turn about the handle's axis (the site's x axis):
    a round bar turns in the closed fingers, so a swinging door needs no wrist turn."""


_KNOB_GRASP = (0.0, -0.035, 0.0)

_PLANS: dict[str, _Plan] = {
    "microwave": _Plan(spin_free=True),
    "right-hinge-cabinet": _Plan(),
    "left-hinge-cabinet": _Plan(spin_free=True),
    "light-switch": _Plan(spin_free=True),
    # The knob bars stand 3.6 cm proud of the oven's panel and the finger pads reach 5 cm past
    # the end-effector site: the site stops 3.5 cm short of the knob's centre.
    "top-right-burner": _Plan(grasp_offset=_KNOB_GRASP),
    "top-left-burner": _Plan(grasp_offset=_KNOB_GRASP),
    "bottom-right-burner": _Plan(grasp_offset=_KNOB_GRASP),
    "bottom-left-burner": _Plan(grasp_offset=_KNOB_GRASP),
    "slide-cabinet": _Plan(),
    "kettle": _Plan(rotation=_R_FRONT_TURNED),
}


@functools.lru_cache(maxsize=1)
def _kitchen_model_path() -> str:
    """The kitchen model file that gymnasium-robotics' `KitchenEnv` loads."""
    import importlib.util

    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise SalctlError("gymnasium-robotics is not installed; it provides the kitchen model")
    root = os.path.dirname(spec.origin)
    return os.path.join(root, "envs", "assets", "kitchen_franka", "kitchen_assets",
                        "kitchen_env_model.xml")


@functools.lru_cache(maxsize=1)
def _config_bounds() -> np.ndarray:
    """The arm's position bounds that the kitchen clips its servo targets to (rad, 7 x 2).

    gymnasium-robotics reads them from ``franka_config.xml`` beside the model; some are
    tighter than the model's joint ranges (joint 6 stays at or above 0).
    """
    import xml.etree.ElementTree as ET

    path = os.path.join(os.path.dirname(os.path.dirname(_kitchen_model_path())),
                        "franka_assets", "franka_config.xml")
    root = ET.parse(path).getroot()
    return np.array([[float(v) for v in root.find(f"qpos{i}").get("pos_bound").split()]
                     for i in range(_N_ARM)])


def _arm_bounds(model) -> np.ndarray:
    """Where the arm's joints can go: the model's joint ranges within the servo bounds."""
    rng = np.array(model.jnt_range[:_N_ARM])
    cfg = _config_bounds()
    return np.stack((np.maximum(rng[:, 0], cfg[:, 0]), np.minimum(rng[:, 1], cfg[:, 1])), axis=1)


def _rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vector (axis x angle) of the rotation matrix ``r``."""
    c = max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0))
    angle = math.acos(c)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    s = math.sin(angle)
    if s < 1e-6:
        if c > 0:
            return 0.5 * w
        # angle near pi: axis from the symmetric part
        axis = np.sqrt(np.maximum((np.diag(r) + 1.0) / 2.0, 0.0))
        axis = axis * np.sign(np.where(w == 0, 1.0, w))
        return angle * axis / max(np.linalg.norm(axis), 1e-9)
    return angle * w / (2.0 * s)


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= limit else v * (limit / n)


class KitchenSolver:
    """Scripted solver of one Franka Kitchen task (see the module docstring).

    Stateless between steps, like Meta-World's scripted policies: each action follows from the
    observation it is given. At construction it plans, in its own model, the arm postures
    along the task's path (`_Path`); acting, it tracks the hand pose with those postures as the
    Jacobian's null-space target, so the arm stays on a branch that reaches the goal.
    """

    max_speed = 0.02
    """Largest end-effector move asked for in one step (m)."""
    max_turn = 0.12
    """Largest end-effector turn asked for in one step (rad)."""
    max_joint_step = 0.08
    """Largest joint move asked for in one step on the way to the pre-grasp posture (rad)."""
    damping = 0.05
    """Damped-least-squares damping of the Jacobian inverse."""
    posture_gain = 0.3
    """Pull towards the planned posture, in the Jacobian's null space."""
    at_tol = 0.012
    """The hand is "at" a target pose within this distance (m)."""
    hold_tol = 0.04
    """Closed fingers this close to the grasp point hold the handle (m)."""
    lead = 0.15
    """How far along the path (fraction of it) the held hand is led ahead of the object."""

    def __init__(self, task: str, reward_version: str | None = None):
        from salctl.envs.fk import REWARD_VERSION, TASKS, check_reward_version

        if task not in TASKS:
            raise SalctlError(
                f"unknown Franka Kitchen task {task!r}; valid tasks: {', '.join(TASKS)}"
            )
        # From version 6 the kitchen holds the arm against gravity itself (`FrankaKitchenTask.
        # _hold`); before it the solver's actions carry that hold.
        version = int(check_reward_version(reward_version or REWARD_VERSION))
        self._holds_arm = version < 6
        # From version 7 an arm action is a target pose, each joint's range mapped to [-1, 1].
        self._targets = version >= 7
        self._setup(task)
        self._plan_path()

    def _setup(self, task: str) -> None:
        """The private model, its ids and bounds, and the kitchen at rest."""
        import mujoco

        from salctl.envs.fk import TASKS

        self.task = task
        self.definition = TASKS[task]
        self.plan = _PLANS[task]
        self._mj = mujoco
        self.model = m = mujoco.MjModel.from_xml_path(_kitchen_model_path())
        self.data = mujoco.MjData(m)
        obj = mujoco.mjtObj
        self._ee = mujoco.mj_name2id(m, obj.mjOBJ_SITE, "end_effector")
        self._reach = mujoco.mj_name2id(m, obj.mjOBJ_SITE, self.definition.reach_site)
        self._body = int(m.site_bodyid[self._reach])
        jid = mujoco.mj_name2id(m, obj.mjOBJ_JOINT, self.definition.joint)
        self._qadr = int(m.jnt_qposadr[jid])
        self._free = m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_FREE
        self._nq = 7 if self._free else 1
        self._kp = np.array(m.actuator_gainprm[:_N_ARM, 0])
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._bias = np.zeros(m.nv)
        rng = _arm_bounds(m)
        self._limits = (rng[:, 0] + 0.02, rng[:, 1] - 0.02)
        # The model's keyframe is the kitchen at rest with the arm near its reset posture.
        self.data.qpos[:] = m.key_qpos[0]
        self._set_from(None)
        self._rest = self.data.qpos.copy()

    def _plan_path(self) -> None:
        """The grasp pose in the handle body's frame and the planned postures (`_Path`)."""
        task = self.task
        grasp_p = self.data.site_xpos[self._reach] + np.asarray(self.plan.grasp_offset)
        base_r = _R_FRONT if self.plan.rotation is None else self.plan.rotation
        bp, br = self._body_pose()
        for yaw in self.plan.yaws:
            c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
            grasp_r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ base_r
            self._grasp_in_body = (br.T @ (grasp_p - bp), br.T @ grasp_r)
            try:
                self._path = _Path(self)
                break
            except _NoPath:
                continue
        else:
            raise SalctlError(
                f"no scripted solver for fk/{task}: no posture of the arm puts the hand on "
                f"{self.definition.reach_site} along the task's path (beyond the arm's reach; "
                "see docs/domains.md)"
            )

    # ---- the private model ----------------------------------------------------------------
    def _set_from(self, obs: np.ndarray | None) -> None:
        d = self.data
        if obs is not None:
            d.qpos[0:9] = obs[_ROBOT_QPOS]
            d.qpos[9:30] = obs[_OBJECT_QPOS]
        d.qvel[:] = 0.0
        self._mj.mj_kinematics(self.model, d)
        self._mj.mj_comPos(self.model, d)

    def _object_q(self) -> np.ndarray:
        return self.data.qpos[self._qadr:self._qadr + self._nq].copy()

    def _body_pose(self, qpos: np.ndarray | None = None):
        """Position and rotation of the handle's body, optionally with the task joint at
        ``qpos`` (restored afterwards)."""
        d, a = self.data, self._qadr
        if qpos is None:
            return d.xpos[self._body].copy(), d.xmat[self._body].reshape(3, 3).copy()
        keep = d.qpos[a:a + self._nq].copy()
        d.qpos[a:a + self._nq] = qpos
        self._mj.mj_kinematics(self.model, d)
        out = d.xpos[self._body].copy(), d.xmat[self._body].reshape(3, 3).copy()
        d.qpos[a:a + self._nq] = keep
        self._mj.mj_kinematics(self.model, d)
        self._mj.mj_comPos(self.model, d)
        return out

    def _grasp_pose(self, body_pose):
        bp, br = body_pose
        gp, gr = self._grasp_in_body
        return bp + br @ gp, br @ gr

    def _hand(self):
        d = self.data
        return d.site_xpos[self._ee].copy(), d.site_xmat[self._ee].reshape(3, 3).copy()

    # ---- acting ---------------------------------------------------------------------------
    def _pose_step(self, target_p, target_r, speed, spin_free, posture) -> np.ndarray:
        """Joint displacement that moves the hand towards the target pose (damped least
        squares, stopped at the joint bounds) while pulling towards ``posture``.

        ``spin_free``: only the site's x axis is turned onto the target's; the turn about it
        is left to the posture. ``target_r`` None: position only.
        """
        m, d, mj = self.model, self.data, self._mj
        p, r = self._hand()
        dp = _clip_norm(target_p - p, speed)
        mj.mj_jacSite(m, d, self._jacp, self._jacr, self._ee)
        jac = np.vstack((self._jacp[:, :_N_ARM], self._jacr[:, :_N_ARM]))
        if target_r is None:
            dr = np.zeros(3)
            jac[3:] = 0.0
        else:
            dr = np.cross(r[:, 0], target_r[:, 0]) if spin_free else _rotvec(target_r @ r.T)
        err = np.concatenate((dp, _clip_norm(dr, self.max_turn)))
        if spin_free and target_r is not None:
            # drop the turn about the target x axis from the task
            x = target_r[:, 0]
            jac[3:] -= np.outer(x, x @ jac[3:])
        q = d.qpos[:_N_ARM]
        lo, hi = self._limits
        free = np.ones(_N_ARM, dtype=bool)
        dq = np.zeros(_N_ARM)
        pull = self.posture_gain * (posture - q)
        for _ in range(3):
            # A joint that would pass its bound is stopped at it; the rest solve for what
            # remains of the task.
            jf = jac[:, free]
            jjt = jf @ jf.T + (self.damping ** 2) * np.eye(6)
            pinv = jf.T @ np.linalg.inv(jjt)
            step = np.zeros(_N_ARM)
            step[free] = pinv @ (err - jac @ dq)
            step[free] += (np.eye(int(free.sum())) - pinv @ jf) @ pull[free]
            new = np.clip(q + dq + step, lo, hi) - q
            stopped = free & (np.abs(new - dq - step) > 1e-9)
            dq = new
            if not stopped.any():
                break
            free &= ~stopped
        return dq

    def _to_action(self, dq: np.ndarray) -> np.ndarray:
        """Joint displacement -> arm action, holding the arm against gravity (the servo
        pushes kp x (target - position) and has no gravity compensation)."""
        if self._targets:
            rng = np.array(self.model.jnt_range[:_N_ARM])
            mid, half = rng.mean(axis=1), (rng[:, 1] - rng[:, 0]) / 2.0
            return (self.data.qpos[:_N_ARM] + dq - mid) / half
        if not self._holds_arm:
            return dq / (_VEL_SCALE * _CONTROL_DT)
        self._mj.mj_rne(self.model, self.data, 0, self._bias)
        return (dq + self._bias[:_N_ARM] / self._kp) / (_VEL_SCALE * _CONTROL_DT)

    def get_action(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        self._set_from(obs)
        q = self.data.qpos[:_N_ARM].copy()
        hand_p, _ = self._hand()
        s = self._path.progress(self._object_q())
        grasp_p, grasp_r = self._grasp_pose(self._body_pose())
        approach = grasp_r[:, 2]  # the site's z axis: the direction the hand moves in
        fingers = float(obs[7] + obs[8])
        to_grasp = hand_p - grasp_p
        dist = float(np.linalg.norm(to_grasp))
        along = float(to_grasp @ approach)
        across = float(np.linalg.norm(to_grasp - along * approach))
        close = -1.0
        if dist <= self.hold_tol and fingers < 0.07:
            # 3. holding: lead the hand along the object's path
            target_p, target_r = self._path.grasp_at(min(s + self.lead, 1.0))
            dq = self._pose_step(target_p, target_r, self.max_speed, self.plan.spin_free,
                                 self._path.posture(s))
        elif dist <= self.at_tol:
            # 2. at the handle: close the fingers
            dq = self._pose_step(grasp_p, grasp_r, self.max_speed, False, self._path.posture(s))
        else:
            close = 1.0
            in_line = across <= self.at_tol * 1.5 and -self.plan.standoff - 0.02 <= along <= 0.0
            if in_line:
                # 1b. in front of the handle: move in
                dq = self._pose_step(grasp_p, grasp_r, self.max_speed, False,
                                     self._path.posture(s))
            elif float(np.linalg.norm(hand_p - (grasp_p - self.plan.standoff * approach))) < 0.05:
                # 1a'. near the pre-grasp point: line up in Cartesian space
                dq = self._pose_step(grasp_p - self.plan.standoff * approach, grasp_r,
                                     self.max_speed, False, self._path.pre_grasp)
            else:
                # 1a. anywhere else: go to the planned pre-grasp posture in joint space
                dq = _clip_norm(self._path.pre_grasp - q, self.max_joint_step)
        a = np.empty(9)
        a[:_N_ARM] = self._to_action(dq)
        a[7:9] = close
        return np.clip(a, -1.0, 1.0).astype(np.float32)


class _Path:
    """A task's path, planned once in the solver's model.

    ``s`` in [0, 1] runs along it: for a joint, from its rest value to ``overshoot`` past its
    goal; for the kettle, up by ``lift``, across to above its goal, and down onto it, upright.
    At each of ``n`` points the arm posture that puts the hand at the grasp pose is solved by
    inverse kinematics, each from the previous one, starting from the best of several seeded
    postures; the pre-grasp posture (``standoff`` in front of the handle at rest) likewise.
    """

    n = 16
    lift = 0.08

    def __init__(self, solver: KitchenSolver):
        self.solver = sv = solver
        plan = sv.plan
        rest = sv._rest[sv._qadr:sv._qadr + sv._nq].copy()
        if sv._free:
            goal = np.asarray(sv.definition.goal, dtype=np.float64)
            p0 = rest[:3]
            up = p0 + np.array([0.0, 0.0, self.lift])
            over = np.array([goal[0], goal[1], goal[2] + self.lift])
            self._points = np.stack((p0, up, over, goal))
            seg = np.linalg.norm(np.diff(self._points, axis=0), axis=1)
            self._cum = np.concatenate(([0.0], np.cumsum(seg))) / seg.sum()
            self._quat = rest[3:7]
        else:
            self._q0 = float(rest[0])
            qg = float(sv.definition.goal)
            self._q1 = qg + plan.overshoot * (qg - self._q0)
        grid = np.linspace(0.0, 1.0, self.n)
        self._grid = grid
        self._postures = _plan_postures(sv, [self.grasp_at(x) for x in grid],
                                        plan.spin_free)
        gp, gr = self.grasp_at(0.0)
        self.pre_grasp = _solve_from(sv, self._postures[0], gp - plan.standoff * gr[:, 2], gr,
                                     False)[0]

    def object_q(self, s: float) -> np.ndarray:
        s = min(max(s, 0.0), 1.0)
        if self.solver._free:
            pos = np.array([np.interp(s, self._cum, self._points[:, k]) for k in range(3)])
            return np.concatenate((pos, self._quat))
        return np.array([self._q0 + s * (self._q1 - self._q0)])

    def grasp_at(self, s: float):
        sv = self.solver
        return sv._grasp_pose(sv._body_pose(self.object_q(s)))

    def progress(self, q: np.ndarray) -> float:
        if not self.solver._free:
            return min(max((float(q[0]) - self._q0) / (self._q1 - self._q0), 0.0), 1.0)
        # the nearest point of the kettle's polyline
        best, best_s = math.inf, 0.0
        for k in range(len(self._points) - 1):
            a, b = self._points[k], self._points[k + 1]
            ab = b - a
            t = min(max(float((q[:3] - a) @ ab) / float(ab @ ab), 0.0), 1.0)
            dist = float(np.linalg.norm(a + t * ab - q[:3]))
            if dist < best:
                best, best_s = dist, self._cum[k] + t * (self._cum[k + 1] - self._cum[k])
        return best_s

    def posture(self, s: float) -> np.ndarray:
        return np.array([np.interp(s, self._grid, self._postures[:, j]) for j in range(_N_ARM)])


def _solve_from(sv: KitchenSolver, q: np.ndarray, target_p, target_r, spin_free,
                iters: int = 200):
    """Inverse kinematics in the solver's model from posture ``q``: (posture, pose error).

    ``target_r`` None: position only."""
    m, d, mj = sv.model, sv.data, sv._mj
    lo, hi = sv._limits
    q = np.clip(q, lo, hi)
    err = math.inf
    for _ in range(iters):
        d.qpos[:_N_ARM] = q
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        dq = sv._pose_step(target_p, target_r, 0.05, spin_free, q)
        p, r = sv._hand()
        if target_r is None:
            dr = np.zeros(3)
        else:
            dr = np.cross(r[:, 0], target_r[:, 0]) if spin_free else _rotvec(target_r @ r.T)
        err = float(np.linalg.norm(target_p - p) + 0.1 * np.linalg.norm(dr))
        if err < 1e-4:
            break
        q = q + dq
    return q, err


def _collides(sv: KitchenSolver, q: np.ndarray) -> bool:
    """Whether the arm at posture ``q`` (kitchen at rest) penetrates anything but the handle's
    body."""
    m, d, mj = sv.model, sv.data, sv._mj
    d.qpos[:] = sv._rest
    d.qpos[:_N_ARM] = q
    mj.mj_fwdPosition(m, d)
    for c in d.contact[:d.ncon]:
        b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        robot1, robot2 = b1 in sv._robot_bodies, b2 in sv._robot_bodies
        if robot1 != robot2 and c.dist < -0.002 and sv._body not in (b1, b2):
            return True
    return False


def _plan_postures(sv: KitchenSolver, poses, spin_free) -> np.ndarray:
    """Arm postures along ``poses``, each solved from the previous; the chain kept is the
    first, of a fixed sequence of seed postures, that reaches every pose without collision."""
    m = sv.model
    sv._robot_bodies = {b for b in range(m.nbody)
                        if (m.body(b).name or "").startswith("panda0_")}
    lo, hi = sv._limits
    seeds = [sv._rest[:_N_ARM]] + list(np.random.default_rng(0).uniform(lo, hi, (24, _N_ARM)))
    best, best_err = None, math.inf
    for seed in seeds:
        chain, worst, q = [], 0.0, seed
        for p, r in poses:
            q, err = _solve_from(sv, q, p, r, spin_free)
            worst = max(worst, err)
            if err > 2e-3 or _collides(sv, q):
                worst = math.inf
                break
            chain.append(q)
        if worst < best_err:
            best, best_err = chain, worst
        if worst <= 2e-3:
            break
    sv.data.qpos[:] = sv._rest
    sv._set_from(None)
    if best is None or len(best) < len(poses):
        raise _NoPath(sv.task)
    return np.array(best)


def reach_gap(task: str, progress: float, seeds: int = 40) -> float:
    """How close (m) the end-effector site can get to kitchen task ``task``'s reach site with
    the task's joint at ``progress`` (0 rest, 1 goal), ignoring orientation and contacts: the
    best of position-only inverse kinematics from the rest posture and ``seeds`` seeded ones.
    0 means reachable; the finger pads reach about 5 cm past the site."""
    from salctl.envs.fk import TASKS

    if task not in TASKS:
        raise SalctlError(f"unknown Franka Kitchen task {task!r}; valid tasks: {', '.join(TASKS)}")
    sv = KitchenSolver.__new__(KitchenSolver)  # the model only, no planned path
    sv._setup(task)
    d, a = sv.data, sv._qadr
    t = TASKS[task]
    q0, qg = float(sv._rest[a]), float(np.atleast_1d(t.goal)[0])
    d.qpos[:] = sv._rest
    d.qpos[a] = q0 + progress * (qg - q0)
    sv._mj.mj_kinematics(sv.model, d)
    target = d.site_xpos[sv._reach].copy()
    lo, hi = sv._limits
    starts = [sv._rest[:_N_ARM]] + list(np.random.default_rng(0).uniform(lo, hi, (seeds, _N_ARM)))
    best = math.inf
    for q in starts:
        q, _ = _solve_from(sv, q, target, None, False)
        d.qpos[:_N_ARM] = q
        sv._mj.mj_kinematics(sv.model, d)
        best = min(best, float(np.linalg.norm(target - d.site_xpos[sv._ee])))
    return best


class _NoPath(RuntimeError):
    """No seed posture reaches the whole path."""


_SOLVERS: dict[str, Any] = {"mw": _MetaWorldPolicy, "fk": KitchenSolver}
