"""Scripted solvers of the four Fetch tasks: controllers that act from the observation alone.

>>> solver = scripted_policy("push")
>>> action = solver.get_action(obs)

A domain is proven by solving it through its actions (docs/domains.md, "How the kitchen is
proven"); these are the Fetch domain's solvers, found by `salctl.envs.scripted_policy` through
this package's ``scripted_policy(task)``. Each reads the 31-d observation (`salctl_fetch.env`,
`OBS_LAYOUT`) and nothing else: not the simulator, not the step count. Each is stateless, one
decision per observation, like Meta-World's scripted policies, so one solver serves any number
of episodes (`salctl.envs.scripted.run_episode` reuses it over seeds without telling it).

The Fetch action moves the end effector: its mocap target is put ``0.05 x action`` metres from
where the gripper is, and the arm follows through a weld, so the gripper lags its target and
moves at most about 0.5-0.8 m/s (less the farther the arm reaches out). `_toward` turns a
target position into an action.

- reach: straight to the goal.
- push: line up behind the block on the line from the goal through the block (above it when
  the gripper would cross the block), lower the closed fingers to the block's height and push
  along that line, correcting sideways every step, until the block's centre is at the goal.
- pick-and-place: fingers open above the block, down around it, close, then carry the block to
  the goal (in the air or on the table) with the fingers closed; a dropped block is picked up
  again.
- slide: one strike. The goal often lies beyond the arm's reach (the fingers reach x = 1.34 to
  1.38 m at the table's height, goals lie up to x = 1.69 m), so the puck must leave the fingers
  with the speed that makes it slide to the goal and stop there, heading where the table sends
  it to the goal. The solver lines the closed fingers up `SlideSolver.RUN_UP` behind the puck,
  with the fingers' leading corner on the strike line through the puck's centre (a corner's
  contact normal points at the puck's centre, a face's along the face), then drives in with
  the gripper speed servoed to the launch speed wanted (`release_speed`, from the measured
  slides of `SLIDE_TRAVEL`) over the impact ratio `SlideSolver.KAPPA`, and keeps still while
  the puck slides. The strike line is turned from the goal's direction by `slide_turn`: the
  table's friction is a pyramid aligned with world x and y, which turns a sliding puck towards
  the nearer diagonal. A puck that stops short and can still be reached is struck again. Why
  some seeds fail: the package README.
"""

from __future__ import annotations

import numpy as np

from salctl_fetch.env import DT, OBS, check_task

STEP = 0.05
"""Metres of mocap displacement per unit of action (gymnasium-robotics' fetch_env.py)."""
OPEN, CLOSE = 1.0, -1.0
"""Gripper actions: +1 opens the fingers, -1 closes them."""
FINGER_HALF = np.array([0.0135, 0.0149])
"""Half extents (world x, y) of the two closed fingers seen from above: each finger box is
0.0135 m deep in world x and the pair spans +-0.0149 m in y (robot.xml: boxes of half size
0.0385 x 0.007 x 0.0135 at +-0.0079 m when closed; the gripper points down)."""
BLOCK_HALF = 0.025
"""Half the size of push's and pick-and-place's cube (push.xml, pick_and_place.xml)."""
PUCK_RADIUS = 0.025
"""The slide puck's radius (slide.xml)."""


def _toward(grip: np.ndarray, target: np.ndarray, gain: float = 1.0) -> np.ndarray:
    """The x, y, z action that puts the mocap target at ``target`` (``gain`` 1), clipped."""
    return np.clip(gain * (np.asarray(target) - grip) / STEP, -1.0, 1.0)


def _action(xyz: np.ndarray, gripper: float = 0.0) -> np.ndarray:
    return np.clip(np.append(xyz, gripper), -1.0, 1.0).astype(np.float32)


def _segment_distance(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> float:
    """Distance from point ``p`` to the segment ``a``-``b`` (all 2-d)."""
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(a + t * ab - p))


def _travel(grip: np.ndarray, target: np.ndarray, obstacle: np.ndarray, clearance: float,
            low: float, high: float, gripper: float = 0.0) -> np.ndarray:
    """The action that brings the gripper to ``target`` without sweeping through an object at
    ``obstacle``: straight when the horizontal path keeps ``clearance`` from it or the gripper
    is above ``high``; otherwise up to ``high`` first, across, and down once above the target.
    ``low`` is the height under which the fingers would hit the object."""
    g2, t2, o2 = grip[:2], target[:2], obstacle[:2]
    blocked = _segment_distance(g2, t2, o2) < clearance
    if not blocked:
        return _action(_toward(grip, target), gripper)
    if grip[2] < low:  # lift in place (a little away from the object) before crossing
        away = g2 + 0.02 * (g2 - o2) / max(float(np.linalg.norm(g2 - o2)), 1e-9)
        return _action(_toward(grip, np.r_[away, high]), gripper)
    over = np.r_[t2, high if np.linalg.norm(g2 - t2) > 0.015 else target[2]]
    return _action(_toward(grip, over), gripper)


class _Solver:
    """What every Fetch solver shares: reading the observation."""

    task = ""

    def get_action(self, obs: np.ndarray) -> np.ndarray:
        """The action for observation ``obs`` (float32, shape (4,), in [-1, 1])."""
        obs = np.asarray(obs, np.float64)
        return self._act(obs[OBS["grip_pos"]], obs[OBS["object_pos"]], obs[OBS["desired_goal"]],
                         obs)

    def _act(self, grip, obj, goal, obs) -> np.ndarray:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.task!r})"


class ReachSolver(_Solver):
    """Reach: move the grip site straight to the goal."""

    task = "reach"

    def _act(self, grip, obj, goal, obs):
        return _action(_toward(grip, goal))


class PushSolver(_Solver):
    """Push: behind the block, on the line from the goal through it, then push along it."""

    task = "push"
    REACH = BLOCK_HALF + FINGER_HALF[0] + 0.004
    """Gripper centre to block centre, horizontally, when the fingers touch the block face."""
    PRE = 0.035
    """How far behind that contact point the gripper lines up before it pushes."""
    ALIGNED = 0.008
    """Largest sideways offset from the push line at which pushing starts (m)."""
    STEP_PUSH = 0.02
    """How far ahead of the contact point the gripper aims while pushing (m)."""

    def _act(self, grip, obj, goal, obs):
        d = goal[:2] - obj[:2]
        dist = float(np.linalg.norm(d))
        if dist < 0.01:
            return _action(np.zeros(3))
        u = d / dist
        n = np.array([-u[1], u[0]])
        rel = grip[:2] - obj[:2]
        along, side = float(rel @ u), float(rel @ n)
        height = obj[2]
        behind = -self.REACH - self.PRE - 0.01 < along < -self.REACH + 0.01
        if behind and abs(side) < self.ALIGNED and abs(grip[2] - height) < 0.01:
            # Push: the target is the contact point moved on towards the goal by at most
            # `STEP_PUSH`; aiming at the contact point takes out the sideways error each step.
            target = obj[:2] + (min(dist, self.STEP_PUSH) - self.REACH) * u
            return _action(np.r_[(target - grip[:2]) / STEP, (height - grip[2]) / STEP])
        start = np.r_[obj[:2] - (self.REACH + self.PRE) * u, height]
        return _travel(grip, start, obj, BLOCK_HALF + FINGER_HALF[1] + 0.02,
                       low=obj[2] + 0.05, high=obj[2] + 0.07)


class PickAndPlaceSolver(_Solver):
    """Pick-and-place: open above the block, down, close, carry to the goal."""

    task = "pick-and-place"
    HELD = 0.06
    """Finger opening (sum of the two finger joints) under which closed fingers hold the
    5 cm block: they stop at about 0.048 on it and close to 0 on nothing."""

    def _act(self, grip, obj, goal, obs):
        fingers = float(np.sum(obs[OBS["gripper_state"]]))
        rel = obj - grip
        at_block = np.linalg.norm(rel[:2]) < 0.012 and abs(rel[2]) < 0.012
        if at_block and fingers < self.HELD:
            return _action(_toward(grip, goal), CLOSE)  # holding it: carry to the goal
        if at_block:
            return _action(_toward(grip, obj), CLOSE)  # around it: close
        above = np.linalg.norm(rel[:2]) < 0.01
        if above and fingers > 0.08:
            return _action(_toward(grip, obj), OPEN)  # open above it: go down
        if np.linalg.norm(rel[:2]) < 0.03 and grip[2] < obj[2] + 0.04 and not above:
            return _action(_toward(grip, np.r_[grip[:2], obj[2] + 0.06]), OPEN)  # clear it
        return _action(_toward(grip, np.r_[obj[:2], max(grip[2], obj[2] + 0.03)]), OPEN)


class SlideSolver(_Solver):
    """Slide: one speed-servoed strike of the fingers' leading corner through the puck's
    centre, along the line that the table's friction bends to the goal (see the module
    docstring). The constants were set on seeds 0-59; bench/solvers.py measures the solver."""

    task = "slide"
    RUN_UP = 0.08
    """Distance behind the puck the fingers strike from (m): room for the gripper to gather
    its speed (it gains at most about 0.3 m/s a step)."""
    MOVING = 0.08
    """Puck speed (m/s) above which the puck counts as sliding."""
    DONE = 0.015
    """Distance to the goal (m) under which a resting puck is left alone."""
    ALIGNED = 0.003
    """Largest sideways error of the leading corner from the push line at which the fingers
    move in (m): at 0.7 m of slide, 3 mm of offset turns the puck by about 4 cm."""
    V_PER_ACTION = 0.8
    """Feed-forward of the speed servo: the action wanted for a gripper speed is that speed
    over this (m/s); the servo adds `GAIN` per m/s it is short."""
    BIAS = 0.0
    """Metres beyond the goal the strike aims at (0: at the goal; more raises the share of
    pucks that pass through the goal and lowers the share that stop there)."""
    TOUCH = 0.004
    """The fingers touch the puck when their corner is less than this far behind it (m)."""
    ACCEL = 0.3
    """Largest gain in servoed gripper speed per step (m/s)."""
    GAIN = 1.0
    """Extra action per m/s the gripper is slower than its pushing speed."""
    CLEAR = PUCK_RADIUS + 0.03
    """Horizontal distance from the puck's centre (m) that the fingers keep when they move
    around it, and within which they rise off a puck that moves without being struck."""
    DRAGGED = 0.2
    """A puck that moves slower than this (m/s) beside fingers that did not strike it is
    caught on them: they rise off it."""
    KAPPA = 1.39
    """The strike servoes the gripper to the wanted launch speed over this. The puck leaves
    the fingers at about 1.7 times the gripper's speed at impact, and the gripper falls short
    of its servo target; with 1.39 the launch speed averages the wanted one (seeds 0-29:
    1.01 +- 0.08 of it)."""

    def _act(self, grip, obj, goal, obs):
        vel = (obs[OBS["object_velp"]] + obs[OBS["grip_velp"]])[:2] / DT
        speed = float(np.linalg.norm(vel))
        d = goal[:2] - obj[:2]
        dist = float(np.linalg.norm(d))
        if dist < self.DONE and speed <= self.MOVING:
            return _action(np.zeros(3))
        heading = float(np.arctan2(d[1], d[0]))
        need = release_speed(dist + self.BIAS, heading)
        # Aim off the goal by the turn the table's friction gives the sliding puck.
        aim = heading - slide_turn(need, heading)
        u = np.array([np.cos(aim), np.sin(aim)])
        n = np.array([-u[1], u[0]])
        corner = np.sign(u) * FINGER_HALF
        rel = grip[:2] + corner - obj[:2]
        along, side = float(rel @ u) + PUCK_RADIUS, float(rel @ n)
        height = obj[2]
        low = abs(grip[2] - height) < 0.012
        v_along = float(vel @ u)
        g_along = float(obs[OBS["grip_velp"]][:2] @ u) / DT
        touching = -self.TOUCH < along < 0.006 and abs(side) < 0.006 and low
        behind = -self.RUN_UP - 0.015 < along <= -self.TOUCH and abs(side) < self.ALIGNED and low
        z = (height - grip[2]) / STEP

        def servo(speed_cmd: float) -> np.ndarray:
            """Forward at ``speed_cmd`` (m/s), reached at most `ACCEL` m/s per step faster."""
            target = min(speed_cmd, max(g_along, 0.0) + self.ACCEL)
            forward = target / self.V_PER_ACTION + self.GAIN * (target - g_along)
            xy = float(np.clip(forward, 0.0, 1.0)) * u - side * n / STEP
            return _action(np.r_[xy, z])

        strike = min(need / self.KAPPA, self.V_PER_ACTION)
        if speed > self.MOVING:
            if v_along < need and touching:
                return servo(strike)  # the impact is not over: drive on
            near = np.linalg.norm(grip[:2] - obj[:2]) < 2 * self.CLEAR and grip[2] < obj[2] + 0.06
            if near and speed < self.DRAGGED:
                return _action(np.array([0.0, 0.0, 1.0]))  # a puck caught on the fingers
            return _action(np.zeros(3))  # let it slide
        if behind or touching:
            return servo(strike)
        start = np.r_[obj[:2] - (PUCK_RADIUS + self.RUN_UP) * u - corner, height]
        return _travel(grip, start, obj, self.CLEAR, low=obj[2] + 0.045, high=obj[2] + 0.065)


SLIDE_TRAVEL = (
    (0.0, 0.0, 0.0), (0.1, 0.054, 0.035), (0.2, 0.075, 0.050), (0.3, 0.115, 0.095),
    (0.4, 0.144, 0.138), (0.5, 0.184, 0.206), (0.6, 0.241, 0.288), (0.7, 0.302, 0.375),
    (0.8, 0.377, 0.464), (0.9, 0.460, 0.584), (1.0, 0.560, 0.720), (1.1, 0.654, 0.864),
    (1.2, 0.772, 1.024), (1.3, 0.894, 1.235),
)
"""(launch speed in m/s, slide in m along a table axis, slide along a diagonal): how far a
puck set sliding on the table goes in 45 steps. Measured in the environment's own model by
launching the resting puck at each speed and heading (0 to 45 degrees in 5-degree steps;
columns averaged over 0-10 and 35-45 degrees). The table's friction is a pyramid aligned with
world x and y (MuJoCo's default cone), so a puck slides farther along a diagonal."""


def slide_distance(speed: float, heading: float) -> float:
    """How far a puck sliding at ``speed`` (m/s) along ``heading`` (rad) goes (`SLIDE_TRAVEL`;
    between the axis and the diagonal by sin(2 x heading) squared)."""
    v, axis, diag = (np.array(c) for c in zip(*SLIDE_TRAVEL, strict=True))
    w = float(np.sin(2.0 * heading) ** 2)
    return float(np.interp(speed, v, (1.0 - w) * axis + w * diag))


SLIDE_TURN = ((0.0, 0.0), (0.5, 0.0), (0.6, 1.5), (0.7, 2.5), (0.8, 3.75), (0.9, 4.5), (1.0, 5.0),
              (1.3, 5.5))
"""(launch speed in m/s, degrees): by how much the resting puck's direction from its start is
turned from the strike line towards the nearer diagonal, for a strike midway (22.5 degrees)
between a table axis and a diagonal. Without it the solver's pucks ended 5-6 cm to that side at
0.5-0.75 m (seeds 0-29), about 5 degrees; a puck launched without spin in `SLIDE_TRAVEL`'s
measurement turns twice as far. Below 0.5 m/s the turn is smaller than its scatter."""


def slide_turn(speed: float, heading: float) -> float:
    """The angle (rad, counter-clockwise) by which a puck launched along ``heading`` at
    ``speed`` ends up turned: towards the nearer diagonal, largest midway, 0 on the axes and
    diagonals (`SLIDE_TURN` x sin(4 x heading))."""
    v, deg = zip(*SLIDE_TURN, strict=True)
    return float(np.radians(np.interp(speed, v, deg)) * np.sin(4.0 * heading))


def release_speed(distance: float, heading: float) -> float:
    """The speed (m/s) at which a puck let go along ``heading`` slides ``distance`` metres."""
    v, axis, diag = (np.array(c) for c in zip(*SLIDE_TRAVEL, strict=True))
    w = float(np.sin(2.0 * heading) ** 2)
    return float(np.interp(distance, (1.0 - w) * axis + w * diag, v))


SOLVERS = {
    "reach": ReachSolver,
    "push": PushSolver,
    "slide": SlideSolver,
    "pick-and-place": PickAndPlaceSolver,
}


def scripted_policy(task: str) -> _Solver:
    """The scripted solver of Fetch task ``task``; an unknown task is one `SalctlError` line."""
    return SOLVERS[check_task(task)]()
