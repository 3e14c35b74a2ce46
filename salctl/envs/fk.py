"""The paper's ten Franka Kitchen tasks as single-task gymnasium environments.

Every task runs on gymnasium-robotics' ``FrankaKitchen-v1`` model (its `KitchenEnv`, built
directly). The kitchen's own sparse reward and ``tasks_to_complete`` are not used: each task has
a dense reward ported from the Meta-World reward function that the paper's Table 2 names for it,
computed on the kitchen's MuJoCo sites and joints, and its own success rule (`TASK_TABLE`).

Observation: Box(-inf, inf, (62,), float64) = the kitchen's 59-d array (9 robot qpos, 9 robot
qvel, 21 object qpos, 20 object qvel, with the kitchen's observation noise), then the 3-d goal
position of the task's judged point. No task ID. Every observation is a fresh array.
Action: Box(-1, 1, (9,), float32), joint velocities of the 7 arm joints and the 2 fingers (from
reward version 7: their target positions, each joint's range mapped to [-1, 1]).
``info["success"]`` (0.0 or 1.0) on every step and at reset, with ``kitchen_completed`` (the
kitchen's own, laxer rule, `KITCHEN_THRESHOLD`: a diagnostic), ``progress`` (the task joint's
fraction of the way from its initial to its goal value), ``obj_to_target`` (judged point to its
goal position, m), ``grasp_reward`` and ``in_place_reward`` (the reward's two terms) and, for the
kettle, ``tilt_deg``; ``terminated`` is always False and ``truncated`` becomes True at
``max_episode_steps``. The reward is 10 on success and below 10 everywhere else. The rules, their
measured thresholds and the reward's properties are in docs/domains.md.

Upstream behaviours fixed here: ``FrankaKitchen-v1``'s observations share objects between
``reset`` and ``step`` (its goal dict), which corrupts buffers that keep references, and it
declares a float64 action space; importing gymnasium-robotics prints a notice about Adroit
environments to stderr (silenced, that message only, in `_kitchen_class`).

Importing this module loads only gymnasium and numpy: MuJoCo, gymnasium-robotics and metaworld
are imported when the first environment is built.
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from salctl.errors import SalctlError

SUCCESS_RADIUS = 0.05
"""The paper's rule (appendix E): the judged point within 5 cm of its goal position."""
SUCCESS_PROGRESS = 0.9
"""Joint-progress rule: at least 90% of the way from the initial to the goal joint value."""
MAX_TILT_DEG = 20.0
"""The kettle counts as upright while its z axis is less than this far from world z."""
REWARD_VERSIONS: dict[str, str] = {
    "1": "the first port: Meta-World's formulas term by term, each pad term's margin from the "
         "current pad (the slide cabinet's reward stays flat until a pad is within 5 cm of its "
         "handle along the grasp axis)",
    "2": "push (slide cabinet): each pad term's margin from the pads at reset, so the caging "
         "term rises along the approach as Meta-World's push does (docs/domains.md, \"Reward "
         "versions\")",
    "3": "push and sweep (slide cabinet, light switch): the grasp axis of the caging terms "
         "fixed at its reset direction, as Meta-World's world y is, so turning the hand no longer "
         "pays for an approach it does not make",
    "4": "push and sweep (slide cabinet, light switch): the grasp term averaged with "
         "Meta-World's reach-v3 term (the hand's distance to the object, margin from reset), "
         "since caging terms alone left a learner 44-47 cm from its object after 30k steps",
    "5": "every task: the reward of version 4; each episode starts with the 7 arm joints "
         "perturbed uniformly by up to ARM_RESET_NOISE rad (inside their ranges), since the "
         "arm starts with its shoulder at its lower limit and learners parked it there, "
         "35 cm from the slide cabinet's handle (docs/domains.md, \"Reward versions\")",
    "6": "every task: version 5 with the arm's servos holding it against gravity, as the "
         "real Franka's controller does; the kitchen's position servos have no gravity "
         "compensation, so a zero action lets the arm sag and holding a pose takes a "
         "state-dependent action",
    "7": "every task: version 6 with the action a target pose instead of a velocity: each "
         "joint's range (fingers included) mapped to [-1, 1], the arm moving toward the "
         "target at up to the kitchen's speed; a velocity pushed into a joint limit does "
         "nothing, so a learner's critic is flat there and versions 4-6 parked the arm at "
         "four limits, 35-39 cm from the slide cabinet's handle",
}
"""The kitchen's reward versions, oldest first; a run records the one it trained on
(`salctl.config.RunConfig.reward_versions`). Runs stored before versions existed trained on "1"."""
REWARD_VERSION = "7"
"""The version a new run trains on."""
CHANGED_IN: dict[str, tuple[str, ...]] = {
    "2": ("push",), "3": ("push", "sweep"), "4": ("push", "sweep"),
}
"""Version -> the ported reward functions (`FKTask.reward`) it changed from the one before."""
ARM_RESET_NOISE = 0.1
"""From version 5: the largest perturbation (rad) of each arm joint at reset, drawn uniformly
from the episode's seeded generator and clipped to the joint's range."""
CONTROL_DT = 0.08
"""The kitchen's control period (s): 40 substeps of 2 ms; an arm action of 1 is 2 rad/s."""
KITCHEN_THRESHOLD = 0.3
"""The kitchen's own completion rule (gymnasium-robotics' ``BONUS_THRESH``): the task's joint
within 0.3 of its goal value in joint space (the kettle: its 7-d free joint within 0.3 of the
kitchen's kettle goal). Far laxer than ours (the slide cabinet completes at 19% of its travel):
``info["kitchen_completed"]`` reports it as a diagnostic of how close a learner came, never as
the record."""
KETTLE_KITCHEN_GOAL = (-0.23, 0.75, 1.62, 0.99, 0.0, 0.0, -0.06)
"""gymnasium-robotics' ``OBS_ELEMENT_GOALS["kettle"]``: position, then orientation quaternion."""
KNOB_POINTER = (0.0, 0.048, 0.038)
"""The red tip of a burner knob's handle in the knob's body frame (oven_chain.xml), 4.8 cm off
the knob axis: the knob sites themselves lie on the axis and do not move when a knob turns."""


@dataclass(frozen=True)
class FKTask:
    """One Franka Kitchen task: the one place its joint, goal, judged point and rule are set."""

    reward: str
    """Meta-World reward function ported for it (the paper's Table 2)."""
    success: str
    """The success rule in words (what ``salctl envs`` prints)."""
    joint: str
    """The MuJoCo joint the task moves."""
    qpos: int
    """Its first qpos index."""
    goal: float | tuple[float, float, float]
    """Goal value of the joint (kettle: goal position of its free joint)."""
    point: str
    """The judged point, in words; its goal position is the observation's last 3 entries."""
    point_site: str | None
    """The judged point is this site ..."""
    point_body: str | None
    """... or this body's origin plus ``point_offset`` (in the body's frame)."""
    point_offset: tuple[float, float, float]
    reach_site: str
    """Where the gripper must go to act: the handle, switch, knob or kettle handle."""
    rule: str
    """``passed``: the joint at least as far as the progress at which the judged point first
    comes within ``threshold`` m of its goal position, or anywhere beyond it (a door or drawer
    opened past its goal is still open);
    ``distance``: judged point within ``threshold`` m of its goal position (the kettle, which
    must also be upright, see ``max_tilt_deg``);
    ``progress``: joint at least ``threshold`` of the way from its initial to its goal value."""
    threshold: float
    success_progress: float | None
    """Joint progress (0 at reset, 1 at the goal) from which the task counts as solved: the
    ``passed`` rule's measured value (rounded to 0.1%; the environment computes it exactly at
    construction, `FrankaKitchenTask.success_progress`), the ``progress`` rule's threshold,
    None for the kettle (judged on position and tilt)."""
    max_tilt_deg: float | None
    """Kettle only: the largest tilt (kettle z axis to world z, degrees) that counts as upright."""


def _task(reward, joint, qpos, goal, point, *, site=None, body=None, offset=(0.0, 0.0, 0.0),
          reach, rule, moved="", passed_at=None, max_tilt=None):
    radius_cm = f"{SUCCESS_RADIUS * 100:.0f} cm"
    if rule == "passed":
        success = (
            f"{point} within {radius_cm} of its goal position or past it ({moved} at least "
            f"{passed_at:.1%} of the way from its initial value to its goal {goal}, or beyond)"
        )
        threshold, success_progress = SUCCESS_RADIUS, passed_at
    elif rule == "distance":
        success = f"{point} within {radius_cm} of its goal position"
        if max_tilt is not None:
            success += f" and upright (its z axis less than {max_tilt:.0f} degrees from vertical)"
        threshold, success_progress = SUCCESS_RADIUS, None
    else:
        success = (
            f"{moved} ({joint}) at least {SUCCESS_PROGRESS:.0%} of the way from its initial "
            f"value to its goal {goal}"
        )
        threshold = success_progress = SUCCESS_PROGRESS
    return FKTask(reward, success, joint, qpos, goal, point, site, body, offset, reach, rule,
                  threshold, success_progress, max_tilt)


# Joint ranges and measured travel of the judged points (cm, initial -> goal; at half way the
# point is still this far from its goal): microwave handle 35.7 (18.2), hinge-cabinet handles
# 43.4-43.6 (23.2-23.3), slide-cabinet handle 37.1 (18.5), kettle 40.2 (20.1). The light-switch
# site moves 5.5 cm in all (a 5 cm rule would pass at 10% of the travel) and a knob pointer
# 4.1-4.3 cm, so those five tasks are judged on joint progress.
#
# The doors and the slide cabinet can go past their goals (microwave range [-2.094, 0], hinge
# doors [0, 1.57] and [-1.57, 0], slide cabinet [0, 0.44]): a two-sided 5 cm rule would fail a
# slide cabinet pushed to its end stop, so they succeed from the progress at which the handle
# first comes within 5 cm of its goal onwards (``passed_at``, measured: microwave 86.3%, hinge
# doors 89.4-89.5%, slide cabinet 86.5%; the test suite checks these against the model).
#
# Goals are gymnasium-robotics' OBS_ELEMENT_GOALS (kitchen_env.py) where it has one for the
# joint: bottom burner = knob_Joint_2 (qpos 11) -0.88, top burner = knob_Joint_4 (qpos 15) -0.92,
# light switch -0.69, slide cabinet 0.37, hinge cabinet qpos 21 1.45, microwave -0.75, kettle
# position (-0.23, 0.75, 1.62). Ours by symmetry, as gymnasium-robotics has no goal for them: the
# right-hand burners take their row's left-hand goal (top-right -0.92, bottom-right -0.88), and
# the left hinge door (qpos 20) opens to -1.45, the mirror image of the right door's 1.45
# (gymnasium-robotics' "hinge cabinet" goal keeps that door shut at 0.0). See docs/domains.md.
TASKS: dict[str, FKTask] = {
    "microwave": _task(
        "door-open", "microwave", 22, -0.75, "microwave handle (microhandle_site)",
        site="microhandle_site", reach="microhandle_site", rule="passed",
        moved="microwave door", passed_at=0.863),
    "right-hinge-cabinet": _task(
        "door-open", "right_hinge_cabinet", 21, 1.45, "right hinge door handle (hinge_site2)",
        site="hinge_site2", reach="hinge_site2", rule="passed", moved="right hinge door",
        passed_at=0.895),
    "left-hinge-cabinet": _task(
        "door-open", "left_hinge_cabinet", 20, -1.45, "left hinge door handle (hinge_site1)",
        site="hinge_site1", reach="hinge_site1", rule="passed", moved="left hinge door",
        passed_at=0.894),
    "light-switch": _task(
        "sweep", "light_switch", 17, -0.69, "light switch site",
        site="light_site", reach="light_site", rule="progress", moved="light switch"),
    "top-right-burner": _task(
        "dial-turn", "knob_Joint_3", 13, -0.92, "knob 3 pointer tip",
        body="knob 3", offset=KNOB_POINTER, reach="knob3_site", rule="progress",
        moved="burner knob"),
    "top-left-burner": _task(
        "dial-turn", "knob_Joint_4", 15, -0.92, "knob 4 pointer tip",
        body="knob 4", offset=KNOB_POINTER, reach="knob4_site", rule="progress",
        moved="burner knob"),
    "bottom-right-burner": _task(
        "dial-turn", "knob_Joint_1", 9, -0.88, "knob 1 pointer tip",
        body="knob 1", offset=KNOB_POINTER, reach="knob1_site", rule="progress",
        moved="burner knob"),
    "bottom-left-burner": _task(
        "dial-turn", "knob_Joint_2", 11, -0.88, "knob 2 pointer tip",
        body="knob 2", offset=KNOB_POINTER, reach="knob2_site", rule="progress",
        moved="burner knob"),
    "slide-cabinet": _task(
        "push", "slide_cabinet", 19, 0.37, "slide cabinet handle (slide_site)",
        site="slide_site", reach="slide_site", rule="passed", moved="slide cabinet door",
        passed_at=0.865),
    "kettle": _task(
        "pick-place", "kettle", 23, (-0.23, 0.75, 1.62), "kettle position (its free joint)",
        body="kettle", reach="kettle_site", rule="distance", max_tilt=MAX_TILT_DEG),
}

UNREACHABLE: dict[str, str] = {
    "left-hinge-cabinet": (
        "no scripted solve: its handle lies beyond the arm's reach at every opening (the "
        "end effector gets no closer than 5.6 cm to it, 24 cm at the success opening; "
        "docs/domains.md)"
    ),
}
"""Tasks that no controller of this arm can solve, with the measured reason."""

TASK_TABLE: dict[str, dict[str, Any]] = {
    name: {
        **asdict(t),
        "proof": UNREACHABLE.get(
            name,
            "scripted solver (salctl.envs.scripted) solves it from reset through actions "
            "(tests/test_scripted.py, bench/scripted.py)",
        ),
    }
    for name, t in TASKS.items()
}
"""`TASKS` as plain dicts (keys ``reward``, ``success``, ``joint``, ``goal``, ...), each with
``proof``: how the task is shown to be solvable."""

_ADROIT_NOTICE = "AdroitHandRelocateDense-v1, AdroitHandHammerDense-v1, AdroitHandDoorDense-v1"


def _kitchen_class():
    """gymnasium-robotics' `KitchenEnv`, imported without its Adroit notice.

    gymnasium-robotics prints (not warns) that notice to stderr on import; it is captured and
    every other line written meanwhile is passed on to stderr.
    """
    if "gymnasium_robotics" not in sys.modules:
        buf = io.StringIO()
        with contextlib.redirect_stderr(buf):
            import gymnasium_robotics  # noqa: F401
        rest = [ln for ln in buf.getvalue().splitlines(True) if not ln.startswith(_ADROIT_NOTICE)]
        sys.stderr.write("".join(rest))
    from gymnasium_robotics.envs.franka_kitchen.kitchen_env import KitchenEnv

    return KitchenEnv


def _close_effort(action) -> float:
    """The Franka's counterpart of Meta-World's gripper effort ``action[3]`` (+1 closes).

    The Franka's two finger actions are velocities that open the hand when positive, so the
    effort to close is minus their mean.
    """
    return -0.5 * (float(action[7]) + float(action[8]))


_mj: Any = None
_ru: Any = None
_KitchenEnv: Any = None


def _load() -> None:
    """Import MuJoCo, metaworld's reward utilities and the kitchen, once."""
    global _mj, _ru, _KitchenEnv
    if _KitchenEnv is None:
        import mujoco
        from metaworld.utils import reward_utils

        _mj, _ru, _KitchenEnv = mujoco, reward_utils, _kitchen_class()


def _tol(x, lo, hi, margin, sigmoid="long_tail") -> float:
    """metaworld's `reward_utils.tolerance` on scalars."""
    return float(_ru.tolerance(float(x), bounds=(lo, hi), margin=float(margin), sigmoid=sigmoid))


def _hp(a: float, b: float) -> float:
    """metaworld's `reward_utils.hamacher_product`."""
    return float(_ru.hamacher_product(a, b))


def _norm(v) -> float:
    return math.sqrt(float(v @ v))


# sawyer_door_v3's "opened" term: tolerance(2*pi/3 - angle, bounds=(0, 0.5), margin=pi/3).
_MW_DOOR_TARGET = math.pi / 2.0 + math.pi / 6.0
_MW_DOOR_BOUND = 0.5
_MW_DOOR_MARGIN = math.pi / 3.0


class FrankaKitchenTask(gym.Env):
    """One of the paper's ten Franka Kitchen tasks (see the module docstring)."""

    metadata = {"render_modes": [], "render_fps": 12}

    def __init__(self, task: str, seed: int = 0, max_episode_steps: int = 500,
                 reward_version: str = REWARD_VERSION):
        if task not in TASKS:
            raise SalctlError(
                f"unknown Franka Kitchen task {task!r}; valid tasks: {', '.join(TASKS)}"
            )
        if max_episode_steps < 1:
            raise SalctlError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        check_reward_version(reward_version)
        _load()
        self.task = task
        self.reward_version = str(reward_version)
        self.definition = TASKS[task]
        self.max_episode_steps = int(max_episode_steps)
        self._kitchen = _KitchenEnv(tasks_to_complete=[], terminate_on_tasks_completed=False)
        self._robot = self._kitchen.robot_env
        self.model = m = self._kitchen.model
        self.data = self._kitchen.data
        self.action_space = gym.spaces.Box(-1.0, 1.0, (9,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (62,), np.float64)
        self._pending_seed: int | None = int(seed)
        self.action_space.seed(int(seed))
        self._steps = 0
        self._last_action = np.zeros(9)
        self._setup_ids(m)
        self._setup_constants(m)
        self._kp = np.array(m.actuator_gainprm[:7, 0])
        robot_jnts = [*self._arm_joints, self._ljnt, self._rjnt]
        lo, hi = m.jnt_range[robot_jnts].T
        self._pose_mid, self._pose_half = (lo + hi) / 2.0, (hi - lo) / 2.0
        self.spec = gym.envs.registration.EnvSpec(
            id=f"salctl/FrankaKitchen-{task}-v0",
            entry_point="salctl.envs.fk:FrankaKitchenTask",
            kwargs={"task": task, "seed": int(seed), "max_episode_steps": self.max_episode_steps,
                    "reward_version": self.reward_version},
            max_episode_steps=None,
        )

    @property
    def _version(self) -> int:
        """The reward version as a number, for "from version N on" tests."""
        return int(self.reward_version)

    # ---- construction -------------------------------------------------------------
    def _setup_ids(self, m) -> None:
        t = self.definition
        J = _mj.mjtObj.mjOBJ_JOINT
        self._jid = _mj.mj_name2id(m, J, t.joint)
        self._qadr = int(m.jnt_qposadr[self._jid])
        self._vadr = int(m.jnt_dofadr[self._jid])
        self._free = m.jnt_type[self._jid] == _mj.mjtJoint.mjJNT_FREE
        # Joints tied to ours by a MuJoCo joint equality (burner slide = knob / 174, light
        # block = switch / 14): set along with ours so that no constraint snaps back.
        self._coupled = []
        for e in range(m.neq):
            if m.eq_type[e] == _mj.mjtEq.mjEQ_JOINT and m.eq_obj1id[e] == self._jid:
                j2 = int(m.eq_obj2id[e])
                a0, a1 = float(m.eq_data[e][0]), float(m.eq_data[e][1])
                qa2 = int(m.jnt_qposadr[j2])
                ref1, ref2 = float(m.qpos0[self._qadr]), float(m.qpos0[qa2])
                self._coupled.append((qa2, int(m.jnt_dofadr[j2]), a0, a1, ref1, ref2))
        S, B = _mj.mjtObj.mjOBJ_SITE, _mj.mjtObj.mjOBJ_BODY
        self._ee = _mj.mj_name2id(m, S, "end_effector")
        self._arm_joints = [_mj.mj_name2id(m, J, f"robot:panda0_joint{i}") for i in range(1, 8)]
        self._reach = _mj.mj_name2id(m, S, t.reach_site)
        self._lpad = _mj.mj_name2id(m, B, "panda0_leftfinger")
        self._rpad = _mj.mj_name2id(m, B, "panda0_rightfinger")
        self._ljnt = _mj.mj_name2id(m, J, "robot:panda0_finger_joint1")
        self._rjnt = _mj.mj_name2id(m, J, "robot:panda0_finger_joint2")
        self._fq = (int(m.jnt_qposadr[self._ljnt]), int(m.jnt_qposadr[self._rjnt]))
        if t.point_site is not None:
            self._psite, self._pbody = _mj.mj_name2id(m, S, t.point_site), -1
        else:
            self._psite, self._pbody = -1, _mj.mj_name2id(m, B, t.point_body)
        self._poffset = np.asarray(t.point_offset, dtype=np.float64)
        if min(self._jid, self._ee, self._reach, self._lpad, self._rpad,
               self._psite if self._pbody < 0 else self._pbody) < 0:
            raise RuntimeError(f"Franka Kitchen model lacks a name of task {self.task!r}")

    def _setup_constants(self, m) -> None:
        """Initial and goal values, from the (deterministic) reset state in scratch data."""
        t = self.definition
        self._init_qpos = np.array(self._robot.init_qpos, dtype=np.float64)
        scratch = _mj.MjData(m)
        scratch.qpos[:] = self._init_qpos
        _mj.mj_forward(m, scratch)
        g = self._gripper(scratch)
        self._init_tcp, self._init_lpad, self._init_rpad, self._init_u = (v.copy() for v in g)
        self._init_point = self._point(scratch).copy()
        self._init_reach = scratch.site_xpos[self._reach].copy()
        if self._free:
            self._q0 = self._init_qpos[self._qadr:self._qadr + 3].copy()
            self._qg = np.asarray(t.goal, dtype=np.float64)
            self._travel = self._qg - self._q0
            self._travel2 = float(self._travel @ self._travel)
        else:
            self._q0 = float(self._init_qpos[self._qadr])
            self._qg = float(t.goal)
        self._set_progress(scratch, 1.0)
        _mj.mj_forward(m, scratch)
        self.goal_pos = self._point(scratch).copy()
        """Goal position of the judged point (the observation's last 3 entries)."""
        self.success_progress = (SUCCESS_PROGRESS if t.rule == "progress"
                                 else self._progress_within(scratch, SUCCESS_RADIUS))
        """Joint progress from which the task counts as solved: the ``progress`` rule's 0.9;
        for the others the smallest progress at which the judged point is within 5 cm of its
        goal (the ``passed`` rule's threshold; for the kettle, along the straight path that
        `set_task_progress` puts it on, where it is judged on position and tilt instead)."""
        self._set_progress(scratch, SUCCESS_PROGRESS)
        _mj.mj_forward(m, scratch)
        # Distance of the judged point from its goal that the success rule stands for:
        # 5 cm, or for the progress rule its distance at 90% progress (light switch 0.56 cm,
        # knob pointers 0.42-0.44 cm). Meta-World's in-place terms use it as target radius
        # where their fixed 5 or 7 cm would exceed the point's whole travel.
        if t.rule == "progress":
            self._radius = _norm(self._point(scratch) - self.goal_pos)
        else:
            self._radius = SUCCESS_RADIUS
        self._init_to_goal = _norm(self._init_point - self.goal_pos)
        # Meta-World's x-z caging margin: tcp to object across the grasp axis, at reset.
        self._xz_margin0 = self._across(self._init_reach - self._init_tcp, self._init_u)
        # reach-v3's margin: the hand's distance to its object at reset (version 4's lead).
        self._reach_margin0 = _norm(self._init_reach - self._init_tcp)
        if not self._free:
            # door-open: Meta-World's "opened" term is 1 from 2*pi/3 - 0.5 rad (its target
            # angle less its bound) on; its angles are scaled so that this point is our
            # success opening (see `_reward_door_open`).
            self._open_goal = abs(self._qg - self._q0)
            self._open_success = self.success_progress * self._open_goal
            self._angle_scale = self._open_success / (_MW_DOOR_TARGET - _MW_DOOR_BOUND)
        self._reward_fn = {
            "door-open": self._reward_door_open,
            "sweep": self._reward_sweep,
            "dial-turn": self._reward_dial_turn,
            "push": self._reward_push,
            "pick-place": self._reward_pick_place,
        }[t.reward]

    # ---- state access -------------------------------------------------------------
    def _gripper(self, d):
        """tcp (end_effector site), finger COMs and the unit grasp axis (right -> left)."""
        return (d.site_xpos[self._ee], d.xipos[self._lpad], d.xipos[self._rpad],
                d.xaxis[self._ljnt])

    def _point(self, d):
        if self._pbody < 0:
            return d.site_xpos[self._psite]
        return d.xpos[self._pbody] + d.xmat[self._pbody].reshape(3, 3) @ self._poffset

    def _tilt_deg(self, d) -> float:
        """Angle (degrees) between the judged body's z axis and world z (the kettle's tilt)."""
        zz = float(d.xmat[self._pbody][8])  # row-major rotation matrix: R[2, 2]
        return math.degrees(math.acos(min(max(zz, -1.0), 1.0)))

    def _progress(self, d) -> float:
        if self._free:
            moved = d.qpos[self._qadr:self._qadr + 3] - self._q0
            return float(moved @ self._travel) / self._travel2
        return (float(d.qpos[self._qadr]) - self._q0) / (self._qg - self._q0)

    def _set_progress(self, d, fraction: float) -> None:
        a = self._qadr
        if self._free:
            d.qpos[a:a + 3] = self._q0 + fraction * self._travel
            d.qvel[self._vadr:self._vadr + 6] = 0.0
            return
        q = self._q0 + fraction * (self._qg - self._q0)
        d.qpos[a] = q
        d.qvel[self._vadr] = 0.0
        for qa2, va2, a0, a1, ref1, ref2 in self._coupled:
            # joint equality: q1 - ref1 = a0 + a1 * (q2 - ref2)
            d.qpos[qa2] = ref2 + (q - ref1 - a0) / a1
            d.qvel[va2] = 0.0

    def _progress_within(self, d, radius: float) -> float:
        """Smallest progress in [0, 1] at which the judged point is within ``radius`` of its
        goal, by bisection on the scratch data ``d`` (its distance falls monotonically from
        reset to the goal for every task: measured, and checked by the tests)."""
        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            self._set_progress(d, mid)
            _mj.mj_kinematics(self.model, d)
            if _norm(self._point(d) - self.goal_pos) <= radius:
                hi = mid
            else:
                lo = mid
        return hi

    @staticmethod
    def _across(v, u) -> float:
        """Length of ``v`` across the unit axis ``u`` (Meta-World's x-z plane norm)."""
        w = v - float(v @ u) * u
        return math.sqrt(float(w @ w))

    def _tcp_opened(self, d) -> float:
        """Meta-World's ``obs[3]``: finger gap over its maximum (0.08 m here), in [0, 1]."""
        gap = float(d.qpos[self._fq[0]] + d.qpos[self._fq[1]])
        return min(max(gap / 0.08, 0.0), 1.0)

    # ---- Meta-World gripper-caging terms, on the Franka's fingers -------------------
    # Meta-World's Sawyer opens its pads along world y and measures "x-z" across it. The
    # Franka's fingers open along their joint axis, which turns with the hand, so "y" here
    # is the coordinate along the current grasp axis u (right finger -> left finger) and
    # "x-z" is the distance across u. Pads are the finger bodies' centres of mass and the
    # tcp is the `end_effector` site (midway between them). Constants that Meta-World takes
    # from the reset state (initial pads, tcp, object) come from ours.
    def _caging_base(self, d, u, lpad, rpad, tcp, obj, action, obj_radius,
                     pad_success_thresh, xz_thresh, high_density):
        """SawyerXYZEnv._gripper_caging_reward (as push-v3 calls it).

        Meta-World takes each pad term's margin from the current pad and the object's initial
        position: while the object has not moved, the pad's distance sits at the margin's edge,
        where the long-tail tolerance is 0.1, until the pad is within ``pad_success_thresh`` of
        the object along the grasp axis. The Sawyer's pads start within a few cm of their objects
        along world y, so that costs Meta-World little; the Franka's start 28-37 cm from the
        slide cabinet's handle along its grasp axis, so reward version 1 pays nothing for the
        approach. Version 2 takes the margin from the pads at reset, as Meta-World takes its
        x-z margin from the reset state: each pad term then rises from 0.1 at reset to 1 within
        the threshold (docs/domains.md, "Reward versions").
        """
        so = float(obj @ u)
        soi = float(self._init_reach @ u)
        cag = []
        for pad, pad0 in ((lpad, self._init_lpad), (rpad, self._init_rpad)):
            sp = float(pad @ u)
            ref = sp if self._version == 1 else float(pad0 @ u)
            margin = abs(abs(ref - soi) - pad_success_thresh)
            cag.append(_tol(abs(sp - so), obj_radius, pad_success_thresh, margin))
        caging_y = _hp(cag[0], cag[1])
        xz_margin = self._xz_margin0 - xz_thresh
        caging_xz = _tol(self._across(tcp - obj, u), 0.0, xz_thresh, xz_margin)
        closed = min(max(0.0, _close_effort(action)), 1.0)
        caging = _hp(caging_y, caging_xz)
        gripping = closed if caging > 0.97 else 0.0
        out = _hp(caging, gripping)
        if high_density:
            out = (out + caging) / 2
        return out

    def _y_caging(self, u, lpad, rpad, obj, obj_radius, hi):
        """The pad terms (right, left) of sweep-v3's and pick-place-v3's own caging functions."""
        so = float(obj @ u)
        dl = float(lpad @ u) - so
        dr = so - float(rpad @ u)
        mr = abs(abs(so - float(self._init_rpad @ u)) - 0.05)
        ml = abs(abs(so - float(self._init_lpad @ u)) - 0.05)
        return _tol(dr, obj_radius, hi, mr), _tol(dl, obj_radius, hi, ml)

    def _xz_caging(self, u, tcp, obj):
        """The x-z term of sweep-v3's and pick-place-v3's own caging functions."""
        return _tol(self._across(tcp - obj, u), 0.0, 0.005, self._xz_margin0 - 0.005)

    def _sweep_grasp(self, u, lpad, rpad, tcp, obj):
        """SawyerSweepEnvV3._gripper_caging_reward (obj_radius 0.02, as sweep-v3 calls it)."""
        r = 0.02  # sweep-v3's OBJ_RADIUS
        rc, lc = self._y_caging(u, lpad, rpad, obj, r, 0.05)
        rg, lg = self._y_caging(u, lpad, rpad, obj, r, r + 0.01)
        y_caging = _hp(rc, lc)
        y_gripping = _hp(rg, lg)
        caging = _hp(y_caging, self._xz_caging(u, tcp, obj))
        gripping = y_gripping if caging > 0.95 else 0.0
        return (caging + gripping) / 2

    def _pick_place_grasp(self, u, lpad, rpad, tcp, obj, action):
        """SawyerPickPlaceEnvV3._gripper_caging_reward (its obj_radius 0.015)."""
        rc, lc = self._y_caging(u, lpad, rpad, obj, 0.015, 0.05)
        caging = _hp(_hp(lc, rc), self._xz_caging(u, tcp, obj))
        closed = min(max(0.0, _close_effort(action)), 1.0)
        gripping = closed if caging > 0.97 else 0.0
        return (_hp(caging, gripping) + caging) / 2

    # ---- the five ported reward functions (Meta-World v2 reward versions) ------------
    # Each returns (reward, grasp_reward, in_place_reward); reward is 10 on success, as
    # Meta-World's door-open, sweep, push and pick-place set it, and below 10 everywhere else
    # (docs/domains.md, "Reward properties").
    def _reward_door_open(self, d, g, point, to_goal, action):
        """door-open-v3. The hand must reach the handle (reach site), then the joint opens.

        Changed: Meta-World's hand "floor" funnel is in its absolute table-height frame (the
        kitchen's handles are approached from the front at 1.8-2.6 m, where it is always
        met), so it is 1; the hand target is the handle site itself rather than Meta-World's
        offset from its handle geom; the opening angle is signed so that opening is
        positive. Meta-World's "opened" term ``tolerance(2*pi/3 - angle, bounds=(0, 0.5),
        margin=pi/3)`` reaches 1 at 2*pi/3 - 0.5 rad, 76% of its target angle; scaled to our
        goal opening it would pay the full 10 from 76% of the way on, while success needs
        86-90% (`success_progress`). Its angles (target, bound and margin) are therefore
        scaled by the one factor that puts that point at our success opening: the term
        reaches 1 exactly where success begins and has Meta-World's shape below it. Meta-World's
        door stops at 2 rad, short of its target angle; ours can open past the scaled target,
        where the term stays 1.
        """
        tcp = g[0]
        reach = d.site_xpos[self._reach]
        in_place = _tol(_norm(tcp - reach), 0.0, 0.06, 0.5)
        ready = in_place  # hamacher_product(above_floor=1, in_place)
        grab = (min(max(_close_effort(action), -1.0), 1.0) + 1.0) / 2.0
        opening = (float(d.qpos[self._qadr]) - self._q0) * math.copysign(1.0, self._qg - self._q0)
        k = self._angle_scale
        opened = 0.2 * float(opening > math.pi / 90.0) + 0.8 * _tol(
            max(_MW_DOOR_TARGET * k - opening, 0.0), 0.0, _MW_DOOR_BOUND * k,
            _MW_DOOR_MARGIN * k)
        reward = 2.0 * _hp(ready, grab) + 8.0 * opened
        return reward, grab, opened

    def _led(self, grasped, tcp, obj) -> float:
        """Version 4's grasp term for push and sweep: ``grasped`` averaged with reach-v3's term.

        Meta-World's push and sweep lead the hand by their caging terms alone, which serves a
        Sawyer that starts a few cm from its object; the Franka starts 40-50 cm from the slide
        cabinet's handle and the light switch, and learners paid by caging alone stayed that far
        (docs/domains.md, "Reward versions"). Reach-v3's term, ``tolerance(|tcp - target|,
        bounds=(0, 0.05), margin=|tcp0 - target|, sigmoid="long_tail")`` with the margin from
        reset, pays the hand's distance directly; averaging keeps the term in [0, 1], so the
        reward's bound and its success value do not change.
        """
        if self._version < 4:
            return grasped
        reach = _tol(_norm(tcp - obj), 0.0, 0.05, self._reach_margin0)
        return (grasped + reach) / 2.0

    def _reward_sweep(self, d, g, point, to_goal, action):
        """sweep-v3 on the light switch site: cage it with the fingers, move it to its goal.

        Changed: the in-place radius is the switch site's distance at 90% progress (0.56 cm),
        not 5 cm, which exceeds 90% of its 5.5 cm travel.
        """
        tcp, lpad, rpad, u = g
        obj = d.site_xpos[self._reach]
        in_place = _tol(to_goal, 0.0, self._radius, self._init_to_goal)
        grasped = self._led(self._sweep_grasp(u, lpad, rpad, tcp, obj), tcp, obj)
        reward = 2 * grasped + 6 * _hp(grasped, in_place)
        return reward, grasped, in_place

    def _dial_turn_terms(self, tcp, knob, to_goal, action):
        """dial-turn-v3's (reward, reach, in_place) with ``knob`` as its push position."""
        in_place = _tol(to_goal, 0.0, self._radius, abs(self._init_to_goal - self._radius))
        radius = 0.005
        reach_margin = abs(_norm(self._init_reach - self._init_tcp) - radius)
        reach = _tol(_norm(knob - tcp), 0.0, radius, reach_margin, "gaussian")
        closed = min(max(0.0, _close_effort(action)), 1.0)
        reach = _hp(reach, closed)
        return 10.0 * _hp(reach, in_place), reach, in_place

    def _reward_dial_turn(self, d, g, point, to_goal, action):
        """dial-turn-v3 on a knob's pointer tip: reach the knob, turn the tip to its goal.

        Changed: the hand reaches the knob site (the handle centre) instead of Meta-World's
        push point beside its dial; the in-place radius is the tip's distance at 90% progress
        (0.42-0.44 cm), not 7 cm (more than the tip's 4.3 cm travel), its margin from the
        tip's initial distance to its goal (Meta-World measures that margin from its push
        point's initial position, not its dial's); and success sets the
        reward to 10 as in the other four functions (dial-turn's own reward is 0 whenever the
        fingers are not closing, so a turned knob would not pay more than an untouched one).
        """
        return self._dial_turn_terms(g[0], d.site_xpos[self._reach], to_goal, action)

    def _reward_push(self, d, g, point, to_goal, action):
        """push-v3 on the slide cabinet's handle site."""
        tcp, lpad, rpad, u = g
        obj = point  # the handle site is both the judged point and the object to cage
        in_place = _tol(to_goal, 0.0, self._radius, self._init_to_goal)
        grasped = self._caging_base(d, u, lpad, rpad, tcp, obj, action, obj_radius=0.015,
                                    pad_success_thresh=0.05, xz_thresh=0.005,
                                    high_density=True)
        grasped = self._led(grasped, tcp, obj)
        reward = 2 * grasped
        if _norm(obj - tcp) < 0.02 and self._tcp_opened(d) > 0:
            reward += 1.0 + reward + 5.0 * in_place
        return reward, grasped, in_place

    def _reward_pick_place(self, d, g, point, to_goal, action):
        """pick-place-v3 on the kettle: grasp its handle, carry the kettle to its goal.

        Changed: the gripper terms use the handle site (``kettle_site``, 26 cm above the
        kettle's origin) while distance to goal and lift use the kettle's position.
        """
        tcp, lpad, rpad, u = g
        handle = d.site_xpos[self._reach]
        in_place = _tol(to_goal, 0.0, self._radius, self._init_to_goal)
        grasped = self._pick_place_grasp(u, lpad, rpad, tcp, handle, action)
        reward = _hp(grasped, in_place)
        lifted = float(point[2]) - 0.01 > float(self._init_point[2])
        if _norm(handle - tcp) < 0.02 and self._tcp_opened(d) > 0 and lifted:
            reward += 1.0 + 5.0 * in_place
        return reward, grasped, in_place

    # ---- gymnasium API --------------------------------------------------------------
    def evaluate_state(self, action=None) -> tuple[float, dict[str, float]]:
        """Reward and info of the current simulation state, without stepping.

        ``action`` (default: the last action taken, zeros after reset) only enters the
        gripper-effort terms of the reward.
        """
        d = self.data
        action = self._last_action if action is None else action
        point = self._point(d)
        to_goal = _norm(point - self.goal_pos)
        progress = self._progress(d)
        t = self.definition
        tilt = None if t.max_tilt_deg is None else self._tilt_deg(d)
        if t.rule == "distance":  # the kettle: at its goal position and upright
            success = to_goal <= t.threshold and (tilt is None or tilt < t.max_tilt_deg)
        else:  # "passed" and "progress": at least this far, or beyond
            success = progress >= self.success_progress
        g = self._gripper(d)
        if self._version >= 3 and t.reward in CHANGED_IN["3"]:
            # Meta-World's grasp axis is world y, fixed; the Franka's turns with the hand, and a
            # learner paid by projections on it turned its hand instead of reaching (measured:
            # 0.32 per step from 35 cm away; docs/domains.md, "Reward versions"). Not the kettle:
            # its solver turns the hand to the handle, and a fixed axis flattened its approach
            # (rise 0.08 on seeds 1 and 2, against pick-place's 0.15).
            g = (*g[:3], self._init_u)
        reward, grasp, in_place = self._reward_fn(d, g, point, to_goal, action)
        if success:
            reward = 10.0
        if self._free:
            off = d.qpos[self._qadr:self._qadr + 7] - np.asarray(KETTLE_KITCHEN_GOAL)
            kitchen_gap = _norm(off)
        else:
            kitchen_gap = abs(float(d.qpos[self._qadr]) - self._qg)
        info = {
            "success": float(success),
            "kitchen_completed": float(kitchen_gap < KITCHEN_THRESHOLD),
            "progress": progress,
            "obj_to_target": to_goal,
            "grasp_reward": float(grasp),
            "in_place_reward": float(in_place),
        }
        if tilt is not None:
            info["tilt_deg"] = tilt
        return float(reward), info

    def _obs(self, robot_obs) -> np.ndarray:
        # The kitchen's own 59-d observation (noise included), then our goal: a new array.
        kobs = self._kitchen._get_obs(robot_obs)["observation"]
        return np.concatenate((kobs, self.goal_pos))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is None and self._pending_seed is not None:
            seed = self._pending_seed  # the construction seed, on the first reset
        self._pending_seed = None
        super().reset(seed=seed)
        robot_obs, _ = self._robot.reset(seed=seed)
        if self._version >= 5:
            robot_obs = self._perturb_arm()
        obs = self._obs(robot_obs)
        self._steps = 0
        self._last_action = np.zeros(9)
        _, info = self.evaluate_state()
        return obs, info

    def _perturb_arm(self) -> np.ndarray:
        """Version 5: move each arm joint by up to `ARM_RESET_NOISE` rad (uniform, from this
        episode's seeded generator, clipped to its range) and return the robot's observation of
        that state; the kitchen's next control target is taken from this observation."""
        m, d = self.model, self.data
        noise = self.np_random.uniform(-ARM_RESET_NOISE, ARM_RESET_NOISE, 7)
        lo, hi = m.jnt_range[self._arm_joints].T
        d.qpos[:7] = np.clip(d.qpos[:7] + noise, lo, hi)
        d.qvel[:7] = 0.0
        _mj.mj_forward(m, d)
        return self._robot._get_obs()

    def _toward(self, action: np.ndarray) -> np.ndarray:
        """Version 7: the target pose ``action`` (each joint's range mapped to [-1, 1]) as the
        kitchen's velocity action that moves toward it at up to full speed (2 rad/s, or m/s for
        the fingers): ``clip((target - observed) / (2 x 0.08), -1, 1)``, from the same observed
        position the kitchen adds that velocity to."""
        target = self._pose_mid + np.clip(action, -1.0, 1.0) * self._pose_half
        return np.clip((target - self._observed_pose()) / (2.0 * CONTROL_DT), -1.0, 1.0)

    def _observed_pose(self) -> np.ndarray:
        """The robot's nine joint positions as the kitchen last observed them, the position it
        adds a velocity action to (gymnasium-robotics keeps them in a private field: read here
        only)."""
        return np.asarray(self._robot._last_robot_qpos[:9], dtype=np.float64)

    def _hold(self, action: np.ndarray) -> np.ndarray:
        """Version 6: ``action`` plus the arm action that holds the current state against
        gravity (and the velocity terms), ``qfrc_bias / kp`` of servo lead as a velocity: the
        kitchen's position servos push ``kp x (target - position)`` with no gravity
        compensation, so without it a zero action lets the arm sag (0.6 rad in 50 steps from
        reset) and holding a pose takes a state-dependent action. The real Franka's
        controller compensates gravity itself. The sum is clipped to the action bounds."""
        out = action.copy()
        out[:7] += self.data.qfrc_bias[:7] / self._kp / (2.0 * CONTROL_DT)
        return np.clip(out, -1.0, 1.0)

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (9,):
            raise ValueError(f"action must have shape (9,), got {action.shape}")
        move = self._toward(action) if self._version >= 7 else action
        robot_obs, _, _, _, _ = self._robot.step(self._hold(move) if self._version >= 6
                                                 else move)
        obs = self._obs(robot_obs)
        # mj_step leaves positions one substep behind qpos; bring them up to date so the
        # reward and success judge the state the observation reports.
        _mj.mj_kinematics(self.model, self.data)
        self._last_action = action
        self._steps += 1
        reward, info = self.evaluate_state()
        # The tasks have no terminal state: episodes end only by the time limit.
        return obs, reward, False, self._steps >= self.max_episode_steps, info

    def hold_action(self) -> np.ndarray:
        """The action that keeps the robot where it is: from version 7 its current pose (each
        joint's position in its range mapped to [-1, 1]), before it zero velocity (which from
        version 6 holds the arm against gravity; before 6 it lets the arm sag)."""
        if self._version < 7:
            return np.zeros(9, np.float32)
        q = self._observed_pose()
        return np.clip((q - self._pose_mid) / self._pose_half, -1.0, 1.0).astype(np.float32)

    def set_task_progress(self, fraction: float) -> None:
        """See the module-level `set_task_progress`."""
        self._set_progress(self.data, float(fraction))
        _mj.mj_forward(self.model, self.data)

    def close(self) -> None:
        self._kitchen.close()

def check_reward_version(version: str) -> str:
    """``version`` when it is one of `REWARD_VERSIONS`, else a one-line error naming them."""
    if str(version) not in REWARD_VERSIONS:
        raise SalctlError(
            f"unknown Franka Kitchen reward version {version!r}; valid versions: "
            f"{', '.join(REWARD_VERSIONS)}"
        )
    return str(version)


def make_task_env(task: str, seed: int, max_episode_steps: int,
                  reward_version: str = REWARD_VERSION) -> gym.Env:
    """The Franka Kitchen task ``task`` with the reward of ``reward_version``
    (`REWARD_VERSIONS`); its first ``reset()`` without a seed uses ``seed``."""
    if task not in TASKS:
        raise SalctlError(f"unknown Franka Kitchen task {task!r}; valid tasks: {', '.join(TASKS)}")
    return FrankaKitchenTask(task, seed=seed, max_episode_steps=max_episode_steps,
                             reward_version=reward_version)


def set_task_progress(env: gym.Env, fraction: float) -> None:
    """Put the task's joint ``fraction`` of the way from its initial to its goal value.

    For the kettle the free joint's position is interpolated and its orientation kept. Joints
    tied to it by an equality (a burner's slide, the light block) follow; the moved joints get
    zero velocity, and the model is brought up to date with ``mj_forward``, so `evaluate_state`
    judges that state at once and the next ``step`` starts from it. Every interpolated kettle
    position rests on the stove top (its goal height equals its initial one, 1.62 m) and the
    doors, knobs and switch hold still, so a zero-action step keeps the state (measured: still
    solved at the goal, still at 50% from half way); a kettle put in the air would fall during
    that step, so judge such states with ``env.unwrapped.evaluate_state()``. For tests and
    checks; works on the env or any wrapper of it.
    """
    env.unwrapped.set_task_progress(fraction)
