"""Tracking evaluation: what a user sees when they command a velocity at a preference.

For every preference of the grid and every command of a fixed per-task command grid (`tracking_commands`), R robots
walk for `horizon_s` with the command frozen. After `settle_s` the base-frame velocity (vx, vy, yaw rate), the joint
power and the fall count are averaged per episode. Reported per (w, command): achieved velocity, per-axis error
|achieved - command|, share of robots that fell, mean mechanical power sum_j |tau_j qdot_j| (W) and the cost of
transport CoT = power / (m g |v_xy|) at the achieved planar speed (walking commands with a planar part only).
Beside them, what the velocity alone cannot show: each constraint's mean cost per step over the same window (the
task's constraints hold on its command mix; one command may cost more than the threshold) and the gait the robot
walks with: each foot's stance share, the share of steps with every foot down (near 1: shuffling or marching in
place), touchdowns per foot and second (the gait reference's own rate is 1 / period; many more: feet that
vibrate on the ground instead of stepping) and steps per foot and second: the touchdowns after at least `min_air_s`
in the air, so a bounce or a short slip out of contact within a stance is a touchdown but not a step; and the gait
clock's rate (1 / period, unless the task lets the policy set it: `cadence_span`).

A robot that falls is reset by the env and would go on walking: from its fall on, its steps are left out of the
velocity and power means, and the fall is counted. A robot that falls before the measurement window has no
velocity; its row then holds NaN, so a summary built on it can never pass.

With `randomize=True` the task's domain randomisation is on and every robot gets a push every `push_interval_s`
(the task's pushes come every 8 s, longer than an evaluation episode); `friction_range`, `link_mass_scale` and
`base_mass_add_kg` replace the task's draw ranges of the same names where set.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from legged_cmorl.evaluate.subjects import PreferencePolicy

GRAVITY = 9.81


@dataclass(frozen=True)
class TrackingConfig:
    horizon_s: float = 6.0
    settle_s: float = 2.0  # the velocity and power means start here
    robots: int = 1  # per (preference, command): without randomisation every robot is the same, so 1 is exact
    seed: int = 0
    randomize: bool = False
    push_interval_s: float = 2.5  # with randomize: a push every this many seconds
    # with randomize: the draw ranges (TaskConfig's fields of these names); None: the task's own
    friction_range: tuple[float, float] | None = None
    link_mass_scale: tuple[float, float] | None = None
    base_mass_add_kg: tuple[float, float] | None = None
    max_envs: int = 1024
    # s a foot must be off the ground before a touchdown counts as a step (the trot's swing lasts 0.25 s)
    min_air_s: float = 0.06

    def validate(self) -> None:
        if not (np.isfinite(self.horizon_s) and np.isfinite(self.settle_s) and 0 <= self.settle_s < self.horizon_s):
            raise ValueError(f"horizon_s / settle_s: expected 0 <= settle_s < horizon_s, got {self.settle_s!r} / "
                             f"{self.horizon_s!r}")
        if not isinstance(self.robots, (int, np.integer)) or self.robots < 1:
            raise ValueError(f"robots: expected an integer >= 1, got {self.robots!r}")
        if not (np.isfinite(self.push_interval_s) and self.push_interval_s > 0):
            raise ValueError(f"push_interval_s: expected a positive number, got {self.push_interval_s!r}")
        # The ranges' values are the task's to check (TaskConfig refuses them when the env is made).
        for name in self.draw_ranges():
            if not self.randomize:
                raise ValueError(f"{name}: a draw range of the randomised evaluation; expected randomize=True")
        if not isinstance(self.max_envs, (int, np.integer)) or self.max_envs < 1:
            raise ValueError(f"max_envs: expected an integer >= 1, got {self.max_envs!r}")
        if not (np.isfinite(self.min_air_s) and self.min_air_s >= 0):
            raise ValueError(f"min_air_s: expected a number of seconds >= 0, got {self.min_air_s!r}")

    def draw_ranges(self) -> dict[str, tuple[float, float]]:
        """The draw ranges that replace the task's, by TaskConfig field name."""
        ranges = {"friction_range": self.friction_range, "link_mass_scale": self.link_mass_scale,
                  "base_mass_add_kg": self.base_mass_add_kg}
        return {name: (float(v[0]), float(v[1])) for name, v in ranges.items() if v is not None}


def tracking_commands(lin_vel_x: tuple[float, float], lin_vel_y: tuple[float, float],
                      yaw_rate: tuple[float, float]) -> list[tuple[str, tuple[float, float, float]]]:
    """The fixed command grid of a task with these command ranges: (name, (vx, vy, yaw_rate)) rows.

    Forward at a third, two thirds and all of the top speed; backward at half and all of the backward range;
    lateral both ways, yaw in place both ways, forward with yaw and forward with lateral; stand. An axis whose range
    is empty (the biped has no lateral command) gets no rows.
    """
    (x_lo, x_hi), (y_lo, y_hi), (r_lo, r_hi) = lin_vel_x, lin_vel_y, yaw_rate
    rows: list[tuple[str, tuple[float, float, float]]] = [("stand", (0.0, 0.0, 0.0))]
    if x_hi > 0:
        rows += [(f"forward {f * x_hi:.2f}", (f * x_hi, 0.0, 0.0)) for f in (1 / 3, 2 / 3, 1.0)]
    if x_lo < 0:
        rows += [(f"backward {f * x_lo:.2f}", (f * x_lo, 0.0, 0.0)) for f in (0.5, 1.0)]
    for name, value in (("left", y_hi), ("right", y_lo)):
        if value != 0:
            rows.append((f"lateral {name} {value:.2f}", (0.0, value, 0.0)))
    for name, value in (("left", r_hi), ("right", r_lo)):
        if value != 0:
            rows.append((f"yaw {name} {value:.2f}", (0.0, 0.0, value)))
    if x_hi > 0 and r_hi > 0:
        rows.append((f"forward {x_hi / 3:.2f} + yaw {r_hi:.2f}", (x_hi / 3, 0.0, r_hi)))
    if x_hi > 0 and y_hi > 0:
        rows.append((f"forward {x_hi / 3:.2f} + lateral {y_hi:.2f}", (x_hi / 3, y_hi, 0.0)))
    return [(name, tuple(round(v, 4) for v in cmd)) for name, cmd in rows]


def task_tracking_commands(env: Any) -> list[tuple[str, tuple[float, float, float]]]:
    """`tracking_commands` for the command ranges an env samples from (`env.command_ranges`)."""
    return tracking_commands(*(tuple(float(v) for v in r) for r in env.command_ranges))


def forward_rows(doc: dict[str, Any], min_speed: float = 0.0) -> list[int]:
    """Indices of a tracking document's commands that move straight forward, at more than `min_speed` m/s (at
    least, when `min_speed` > 0)."""
    return [i for i, c in enumerate(doc["commands"]) if not any(c["command"][1:])
            and (c["command"][0] >= min_speed if min_speed > 0 else c["command"][0] > 0)]


def evaluate_tracking(policy: PreferencePolicy, make_env: Callable[..., Any], preferences: np.ndarray,
                      config: TrackingConfig | None = None) -> dict[str, Any]:
    """Roll `policy` out on every (preference, tracking command) and return the tracking document (JSON-able).

    `make_env(num_envs, seed, **overrides)` builds the task env.
    """
    config = config or TrackingConfig()
    config.validate()
    preferences = np.asarray(preferences, dtype=np.float32)
    overrides: dict[str, Any] = {"resample_commands": False, "randomize": bool(config.randomize)}
    if config.randomize:
        overrides["push_interval_s"] = float(config.push_interval_s)
        overrides.update(config.draw_ranges())
    probe = make_env(num_envs=1, seed=config.seed, **overrides)
    rows = task_tracking_commands(probe)
    if preferences.ndim != 2 or preferences.shape[1] != probe.num_objectives:
        raise ValueError(f"preferences: expected [P, {probe.num_objectives}], got shape {preferences.shape}")
    facts = _Facts.of(probe, config)
    del probe

    commands = np.array([c for _, c in rows], dtype=np.float64)
    # one env per (preference p, command c, robot r): row ((p * C) + c) * R + r
    P, C, R = len(preferences), len(commands), config.robots
    per_point = C * R
    points_per_chunk = max(1, config.max_envs // per_point)
    parts = []
    for index, start in enumerate(range(0, P, points_per_chunk)):
        w = preferences[start:start + points_per_chunk]
        env = make_env(num_envs=len(w) * per_point, seed=config.seed + index, **overrides)
        cmd = np.tile(np.repeat(commands, R, axis=0), (len(w), 1))
        parts.append(_rollout(policy, env, np.repeat(w, per_point, axis=0), cmd, facts))
    stats = {key: np.concatenate([p[key] for p in parts]).reshape(P, C, R, *parts[0][key].shape[1:])
             for key in parts[0]}
    return _document(preferences, rows, commands, stats, facts, config)


@dataclass(frozen=True)
class _Facts:
    """What the document states about the task and the episode window, read once from a probe env."""

    mass: float  # kg, nominal (the CoT's m)
    constraints: dict[str, list]  # {"names": [...], "thresholds": [...]}, the env's cost order
    gait_period_s: float
    dt: float  # control step, s
    horizon: int  # steps per episode
    settle: int  # steps before the measured window
    min_air: int  # control steps a foot is off the ground before its touchdown is a step

    @classmethod
    def of(cls, env: Any, config: TrackingConfig) -> _Facts:
        dt = float(env.control_dt)
        horizon = max(1, min(int(round(config.horizon_s / dt)), int(env.max_episode_steps)))
        return cls(mass=env.robot_mass,
                   constraints={"names": list(env.constraint_names),
                                "thresholds": [float(d) for d in env.constraint_thresholds]},
                   gait_period_s=float(env.robot.gait.period_s), dt=dt, horizon=horizon,
                   settle=min(int(round(config.settle_s / dt)), horizon - 1),
                   min_air=int(np.ceil(config.min_air_s / dt - 1e-9)))


def _rollout(policy: PreferencePolicy, env: Any, w: np.ndarray, commands: np.ndarray, facts: _Facts
             ) -> dict[str, np.ndarray]:
    from legged_cmorl.envs.terms import base_ang_vel, base_lin_vel

    B = env.num_envs
    env.reset()
    env.set_commands(commands)
    obs = env.observe()
    alive = np.ones(B, dtype=bool)
    vel_sum, power_sum, counted = np.zeros((B, 3)), np.zeros(B), np.zeros(B)
    cost_sum = np.zeros((B, env.num_constraints))
    down = np.asarray(env.foot_contacts, dtype=bool)
    stance_sum, feet_down_sum, touchdowns = np.zeros(down.shape), np.zeros(B), np.zeros(down.shape)
    steps, air = np.zeros(down.shape), np.zeros(down.shape, dtype=np.int64)  # air: control steps off the ground
    phase, clock_sum = np.asarray(env.gait_phase, dtype=np.float64), np.zeros(B)
    for t in range(facts.horizon):
        obs, _obj, cost, terminated, _trunc, info = env.step(np.asarray(policy(obs, w), dtype=np.float32))
        alive &= ~np.asarray(terminated, dtype=bool)
        was_down, down = down, np.asarray(env.foot_contacts, dtype=bool)
        touchdown = down & ~was_down
        step = touchdown & (air >= facts.min_air)
        air = np.where(down, 0, air + 1)
        # the clock's advance over the step (its phase wraps at 1; a robot reset this step is left out below)
        was_phase, phase = phase, np.asarray(env.gait_phase, dtype=np.float64)
        clock_hz = np.mod(phase - was_phase, 1.0) / facts.dt
        if t >= facts.settle:
            # velocities of the state the step ended in; a robot that fell this step is already reset: skip it
            lin, ang = base_lin_vel(env.qpos, env.qvel), base_ang_vel(env.qvel)
            vel_sum[alive] += np.stack([lin[:, 0], lin[:, 1], ang[:, 2]], axis=1)[alive]
            power_sum[alive] += np.asarray(info["power"], dtype=np.float64)[alive]
            cost_sum[alive] += np.asarray(cost, dtype=np.float64)[alive]
            stance_sum[alive] += down[alive]
            feet_down_sum[alive] += down.all(axis=1)[alive]
            touchdowns[alive] += touchdown[alive]
            steps[alive] += step[alive]
            clock_sum[alive] += clock_hz[alive]
            counted += alive
    with np.errstate(invalid="ignore", divide="ignore"):
        return {"velocity": vel_sum / counted[:, None], "power": power_sum / counted, "fell": ~alive,
                "costs": cost_sum / counted[:, None], "stance": stance_sum / counted[:, None],
                "all_feet_down": feet_down_sum / counted,
                "touchdown_hz": touchdowns.mean(axis=1) / (counted * facts.dt),
                "step_hz": steps.mean(axis=1) / (counted * facts.dt), "clock_hz": clock_sum / counted}


def _document(preferences: np.ndarray, rows: list, commands: np.ndarray, stats: dict[str, np.ndarray], facts: _Facts,
              config: TrackingConfig) -> dict[str, Any]:
    velocity, power, fell = stats["velocity"], stats["power"], stats["fell"]  # [P, C, R, 3], [P, C, R], [P, C, R]
    with warnings.catch_warnings():
        # a command whose every robot fell before the window has no velocity: NaN, never a pass
        warnings.simplefilter("ignore", RuntimeWarning)
        mean_v, mean_p = np.nanmean(velocity, axis=2), np.nanmean(power, axis=2)
        # per (p, c): [M] costs, [F] stance shares, every-foot-down share, touchdowns and steps per foot and second
        costs, stance = np.nanmean(stats["costs"], axis=2), np.nanmean(stats["stance"], axis=2)
        feet_down = np.nanmean(stats["all_feet_down"], axis=2)
        touchdown_hz, step_hz = np.nanmean(stats["touchdown_hz"], axis=2), np.nanmean(stats["step_hz"], axis=2)
        clock_hz = np.nanmean(stats["clock_hz"], axis=2)
    none_measured = ~np.isfinite(mean_p)  # every robot of the command fell before the window
    error = np.abs(mean_v - commands[None])
    speed = np.hypot(mean_v[..., 0], mean_v[..., 1])
    planar = np.hypot(commands[:, 0], commands[:, 1]) > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        cot = np.where(planar[None], mean_p / (facts.mass * GRAVITY * speed), np.nan)
    points = []
    for p, w in enumerate(preferences):
        cmds = []
        for c, (name, cmd) in enumerate(rows):
            cmds.append({
                "name": name, "command": list(cmd), "achieved": _floats(mean_v[p, c]),
                "error": _floats(error[p, c]), "fell": float(fell[p, c].mean()), "power_w": _float(mean_p[p, c]),
                "cot": _float(cot[p, c]), "costs": _floats(costs[p, c]),
                "gait": {"stance_share": _floats(stance[p, c]), "all_feet_down": _float(feet_down[p, c]),
                         "touchdown_hz": _float(touchdown_hz[p, c]), "step_hz": _float(step_hz[p, c]),
                         "clock_hz": _float(clock_hz[p, c])},
            })
        walking = planar & ~none_measured[p]
        points.append({
            "preference": [float(x) for x in w], "commands": cmds,
            "max_lin_error": _float(np.max(error[p, :, :2])) if np.isfinite(error[p, :, :2]).all() else None,
            "max_yaw_error": _float(np.max(error[p, :, 2])) if np.isfinite(error[p, :, 2]).all() else None,
            "fell": float(fell[p].mean()),
            "mean_power_w": _float(np.mean(mean_p[p, walking])) if walking.any() else None,
        })
    return {
        "format": "legged-cmorl-tracking/3", "config": asdict(config), "control_dt": facts.dt,
        "horizon_steps": facts.horizon, "settle_steps": facts.settle, "robot_mass_kg": facts.mass,
        "constraints": facts.constraints, "gait_period_s": facts.gait_period_s,
        "commands": [{"name": n, "command": list(c)} for n, c in rows], "points": points,
    }


def _float(x: Any) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def _floats(xs: np.ndarray) -> list[float | None]:
    return [_float(x) for x in xs]


def tracking_summary(doc: dict[str, Any], min_forward: float = 0.5) -> dict[str, Any]:
    """The figures the locomotion targets are stated in, from a tracking document whose first point is the first
    objective's end (w = (1, 0, ...)) and whose last is the last objective's end (the grid's order).

    speed_end_*: worst errors and falls at the first point; walk_ratio: the least achieved / commanded vx over every
    point and every forward command of at least `min_forward` m/s (does every preference walk?); energy_end_ratio:
    the same at the last point alone; cot_ratio: the largest CoT of the last point over the first's on those
    commands; max_fell: the largest fall share of any point. None where a robot fell before it was measured.
    """
    points = doc["points"]
    forward = forward_rows(doc, min_forward)

    def ratios(point: dict[str, Any]) -> list[float | None]:
        out = []
        for i in forward:
            got = point["commands"][i]["achieved"][0]
            out.append(None if got is None else got / point["commands"][i]["command"][0])
        return out

    every = [r for p in points for r in ratios(p)]
    first, last = points[0], points[-1]
    cot = [(last["commands"][i]["cot"], first["commands"][i]["cot"]) for i in forward]
    return {
        "speed_end_max_lin_error": first["max_lin_error"], "speed_end_max_yaw_error": first["max_yaw_error"],
        "speed_end_fell": first["fell"],
        "walk_ratio": None if not every or None in every else min(every),
        "energy_end_ratio": None if None in ratios(last) or not forward else min(ratios(last)),
        "cot_ratio": None if any(a is None or b is None for a, b in cot) or not cot else max(a / b for a, b in cot),
        "max_fell": max(p["fell"] for p in points),
    }


def format_tracking(doc: dict[str, Any]) -> str:
    """A table a person reads at a glance: per preference, the achieved (vx, vy, yaw) of every command, its power
    and CoT, the share of steps with every foot down, touchdowns and steps per foot and second, and each
    constraint's cost."""
    names = [c["name"] for c in doc["commands"]]
    cost_names = doc["constraints"]["names"]
    lines = ["costs: " + ", ".join(f"{n} (d = {d:g})" for n, d in zip(cost_names, doc["constraints"]["thresholds"]))]
    for point in doc["points"]:
        w = ", ".join(f"{x:.2f}" for x in point["preference"])
        err = point["max_lin_error"]
        yaw = point["max_yaw_error"]
        power = point["mean_power_w"]
        lines.append(f"w = ({w}): max error {_fmt(err)} m/s, {_fmt(yaw)} rad/s; fell {point['fell']:.0%}; "
                     f"walking power {_fmt(power, '.0f')} W")
        for name, row in zip(names, point["commands"]):
            got = ", ".join(_fmt(v) for v in row["achieved"])
            cmd = ", ".join(f"{v:.2f}" for v in row["command"])
            gait = row["gait"]
            down = "-" if gait["all_feet_down"] is None else f"{gait['all_feet_down']:.0%}"
            costs = " ".join(_fmt(c) for c in row["costs"])
            lines.append(f"    {name:<28} cmd ({cmd})  got ({got})  fell {row['fell']:.0%}  "
                         f"P {_fmt(row['power_w'], '.0f')} W  CoT {_fmt(row['cot'])}  all feet down {down}  "
                         f"touchdowns {_fmt(gait['touchdown_hz'], '.1f')} Hz  steps {_fmt(gait['step_hz'], '.1f')} Hz"
                         f"  clock {_fmt(gait['clock_hz'])} Hz  costs {costs}")
    return "\n".join(lines)


def format_tracking_summary(doc: dict[str, Any]) -> str:
    """One line per preference: worst errors, falls, the forward commands' achieved speed, walking power, CoT and
    steps per foot and second."""
    forward = forward_rows(doc)
    lines = []
    for point in doc["points"]:
        w = ", ".join(f"{x:.2f}" for x in point["preference"])
        speeds = " ".join(f"{point['commands'][i]['command'][0]:.2f}->{_fmt(point['commands'][i]['achieved'][0])}"
                          for i in forward)
        cot = [point["commands"][i]["cot"] for i in forward]
        steps = " ".join(_fmt(point["commands"][i]["gait"]["step_hz"], ".1f") for i in forward)
        lines.append(f"w = ({w})  max error {_fmt(point['max_lin_error'])} m/s {_fmt(point['max_yaw_error'])} rad/s"
                     f"  fell {point['fell']:.0%}  forward {speeds}  power {_fmt(point['mean_power_w'], '.0f')} W"
                     f"  CoT {' '.join(_fmt(c) for c in cot)}  steps {steps} Hz")
    return "\n".join(lines)


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)
