"""Batched MuJoCo stepping behind one small class; `physics_warp.WarpBatchPhysics` is the same seam on MuJoCo Warp.

`BatchPhysics` owns every env's simulation state as rows of a `mujoco.batch.Batch` (mujoco >= 4): one C call steps
all envs for all substeps of a control step on a persistent thread pool, with no Python loop over envs. Measured on
the 2-core machine it is as fast as `mujoco.rollout` (it keeps each env's solver warm-start in its state row, and its
results are bit-identical at any thread count, so runs are reproducible whatever the core count).

The task adds, at load time through `mujoco.MjSpec`, the sensors it needs, so the robot MJCF carries no task needs:
a `contact` sensor ("found") per foot geom against the floor and one per termination body against the floor.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from legged_cmorl.envs.terms import joint_power
from legged_cmorl.robots.spec import RobotSpec

_STAGE_NONE = mujoco.mjtStage.mjSTAGE_NONE.value
_STAGE_ACC = mujoco.mjtStage.mjSTAGE_ACC.value

# A state is declared blown up when any velocity exceeds this (rad/s or m/s): far beyond any gait, well before
# MuJoCo's own 1e10 "huge value" check.
MAX_ABS_QVEL = 1.0e3


def _find_floor(spec: mujoco.MjSpec) -> str:
    """The name of the world's plane geom (flat terrain), naming it if the scene left it anonymous."""
    planes = [g for g in spec.worldbody.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE]
    if not planes:
        raise ValueError("scene: expected a plane geom in the worldbody as the floor, found none")
    if not planes[0].name:
        planes[0].name = "cmorl_floor"
    return planes[0].name


def build_task_model(robot: RobotSpec) -> tuple[mujoco.MjModel, int, int]:
    """Compile the robot's scene with the task's contact sensors; returns (model, foot_adr, termination_adr).

    foot_adr / termination_adr are the sensordata addresses of the len(foot_geoms) foot sensors and the
    len(termination_bodies) termination sensors (each one value: the number of contacts found, 0 when none).
    """
    spec = mujoco.MjSpec.from_file(str(robot.scene_xml))
    floor = _find_floor(spec)
    found = [1, 0, 1]  # intprm: data = "found" (bit 0), reduce = none, num = 1
    for geom in robot.foot_geoms:
        spec.add_sensor(name=f"cmorl_foot_{geom}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=geom,
                        reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=floor, intprm=found)
    for body in robot.termination_bodies:
        spec.add_sensor(name=f"cmorl_term_{body}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_BODY, objname=body,
                        reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=floor, intprm=found)
    model = spec.compile()
    foot_adr = int(model.sensor(f"cmorl_foot_{robot.foot_geoms[0]}").adr[0])
    term_adr = int(model.sensor(f"cmorl_term_{robot.termination_bodies[0]}").adr[0])
    return model, foot_adr, term_adr


@dataclass
class StepResult:
    """What one control step measured, per env (arrays with batch axis B)."""

    power: np.ndarray  # [B] W, `terms.joint_power`: sum_j |tau_j qdot_j| averaged over the substeps
    foot_contacts: np.ndarray  # bool [B, F], during the last substep
    termination_contact: np.ndarray  # bool [B], a termination body touched the floor in any substep
    unstable: np.ndarray  # bool [B], NaN / MuJoCo warning / absurd velocity: the state must be reset


class HeldFootContacts:
    """Foot contacts of the last call, of either physics backend: live from the contact sensors, except for envs
    whose contacts a restored state holds (`_held` [B] bool, `_held_contacts` [B, F]) until they are reset or set."""

    _sensordata: np.ndarray
    _foot: Any
    _held: np.ndarray | None
    _held_contacts: np.ndarray | None

    def foot_contacts_now(self) -> np.ndarray:
        """bool [B, F] from the sensors of the last call (after step: the last substep; after reset: the state)."""
        live = self._sensordata[:, self._foot] > 0
        if self._held is None:
            return live
        return np.where(self._held[:, None], self._held_contacts, live)

    def _release_held(self, ids: np.ndarray) -> None:
        if self._held is not None:
            self._held[ids] = False


class BatchPhysics(HeldFootContacts):
    """num_envs simulations of one model, stepped `substeps` physics steps per control step."""

    def __init__(self, model: mujoco.MjModel, robot: RobotSpec, num_envs: int, substeps: int, num_threads: int,
                 foot_adr: int, term_adr: int):
        self.model = model
        self.num_envs = num_envs
        self.substeps = substeps
        self.batch = mjbatch.Batch(model, nsim=num_envs, nthread=num_threads)
        self.qpos = self.batch.bind("qpos")  # live [B, nq] views of the state rows
        self.qvel = self.batch.bind("qvel")
        self.ctrl = self.batch.bind("ctrl")
        self._time = self.batch.bind("time")
        self._sensordata = self.batch.bind("sensordata")  # refreshed by every call
        self._warning = self.batch.warning  # [B, mjNWARNING, (lastinfo, number)]
        self._foot, self._term, self._dof, self._act = robot_slices(model, robot, foot_adr, term_adr)
        self._out: dict | None = None  # reused record buffers
        # After load_state_dict: the saved foot contacts, per env, until that env's next call (see foot_contacts_now).
        self._held_contacts: np.ndarray | None = None
        self._held: np.ndarray | None = None
        self.home_key = model.key("home").id if _has_key(model, "home") else -1  # reset keyframe, -1: qpos0

    # -- stepping -------------------------------------------------------------------------------------------
    def step(self) -> StepResult:
        """Advance every env `substeps` physics steps with the current ctrl; measure power, contacts, health."""
        self._held_contacts = self._held = None  # every env gets fresh sensors
        qvel_before = self.qvel[:, self._dof].copy()
        self._out = self.batch.rollout(self.substeps, record=("qvel", "actuator_force", "sensordata"),
                                       out=self._out)
        # actuator_force of substep k was computed at the state before substep k, whose velocity is the recorded
        # qvel of substep k-1: pair them so power is tau * qdot of one instant.
        joint_vel = np.empty((self.num_envs, self.substeps, qvel_before.shape[1]))
        joint_vel[:, 0] = qvel_before
        joint_vel[:, 1:] = self._out["qvel"][:, :-1, self._dof]
        power = joint_power(self._out["actuator_force"][:, :, self._act], joint_vel)
        sens = self._out["sensordata"]
        foot = sens[:, -1, self._foot] > 0
        term = np.any(sens[:, :, self._term] > 0, axis=(1, 2))
        return StepResult(power=power, foot_contacts=foot, termination_contact=term, unstable=self.unstable())

    def unstable(self) -> np.ndarray:
        """bool [B]: a MuJoCo warning fired, or the state holds NaN/inf or a velocity above MAX_ABS_QVEL."""
        warned = self._warning[:, :, 1].any(axis=1)
        finite = np.isfinite(self.qpos).all(axis=1) & np.isfinite(self.qvel).all(axis=1)
        fast = np.abs(np.nan_to_num(self.qvel, nan=np.inf)).max(axis=1) > MAX_ABS_QVEL
        return warned | ~finite | fast

    # -- state ----------------------------------------------------------------------------------------------
    def reset(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
        """Reset envs `ids` (sorted int array) to the given state: clears time, warm-start, warnings, forces."""
        if len(ids) == 0:
            return
        self._release_held(ids)
        self.batch.reset(ids, keyframe=self.home_key, stage=_STAGE_NONE)
        self.qpos[ids] = qpos
        self.qvel[ids] = qvel
        self.ctrl[ids] = ctrl
        self.batch.forward(ids, stage=_STAGE_ACC)  # sensors (contacts) of the new state

    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Overwrite positions and velocities of envs `ids` (keeps time and ctrl) and recompute their sensors."""
        self._release_held(ids)
        self.qpos[ids] = qpos
        self.qvel[ids] = qvel
        self.batch.forward(ids, stage=_STAGE_ACC)

    # -- snapshot (exact resume) ----------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything that decides this batch's future steps, as numpy arrays.

        The batch keeps each env in its mjSTATE_INTEGRATION row (time, qpos, qvel, act, ctrl, the solver's
        qacc_warmstart, applied forces, mocap...), so the rows plus the warning counters (a rising counter stops a
        rollout) plus the per-env model fields (what domain randomisation wrote and what set_const derived from it)
        fix every later call. The foot contacts of the last call are derived data a fresh batch cannot recompute
        one substep behind the state, so they are saved as they are.
        """
        model = {}
        for name in sorted(mjbatch.MODEL_FIELDS):
            values = self.batch.expanded(name)
            if values is not None:
                model[name] = values.copy()
        return {"state": self.batch.state.copy(), "warning": self._warning.copy(),
                "foot_contacts": self.foot_contacts_now().copy(), "model": model}

    def load_state_dict(self, state: dict[str, Any], where: str = "physics") -> None:
        """Restore `state_dict()` of a batch of the same model and size; ValueError naming a bad field.

        Randomised fields are written back and `set_const` rerun on every env (a fresh batch may have been
        randomised differently in between), then every per-env field is checked bit for bit against the saved one.
        """
        B = self.num_envs
        check_keys(state, {"state", "warning", "foot_contacts", "model"}, where)
        rows = check_array(state["state"], f"{where}.state", (B, self.batch.nstate), np.float64)
        warning = check_array(state["warning"], f"{where}.warning", self._warning.shape, np.integer)
        nfoot = self._foot.stop - self._foot.start
        contacts = check_array(state["foot_contacts"], f"{where}.foot_contacts", (B, nfoot), np.bool_)
        model = state["model"]
        if not isinstance(model, dict):
            raise ValueError(f"{where}.model: expected a dict of per-env model fields, got {type(model).__name__}")
        saved: dict[str, np.ndarray] = {}
        for name, values in model.items():
            if name not in mjbatch.MODEL_FIELDS:
                raise ValueError(f"{where}.model.{name}: not a per-env MuJoCo model field")
            shape, dtype = self._field_layout(name)
            saved[name] = check_array(values, f"{where}.model.{name}", shape, dtype)
        if not np.all(np.isfinite(rows)):
            raise ValueError(f"{where}.state: expected finite values")

        # Model first: a field expanded here but not in the saved batch goes back to the model's own value.
        expanded_now = [n for n in sorted(mjbatch.MODEL_FIELDS) if self.batch.expanded(n) is not None]
        nominal = {n: self._nominal(n) for n in expanded_now if n not in saved}
        for name, values in {**nominal, **saved}.items():
            self.batch.expand(name)[...] = values
        if saved or nominal:
            self.batch.set_const()
        for name, values in {**nominal, **saved}.items():
            now = self.batch.expanded(name)  # None: shared, the model's own value
            if not np.array_equal(self._nominal(name) if now is None else now, values):
                raise ValueError(f"{where}.model.{name}: set_const did not reproduce the saved values")
        self.batch.state[...] = rows
        self._warning[...] = warning
        self._held_contacts = contacts.copy()
        self._held = np.ones(B, dtype=bool)

    def _field_layout(self, name: str) -> tuple[tuple[int, ...], np.dtype]:
        """Shape and dtype of model field `name` expanded per env (MjOption fields are stored as float64 or int32)."""
        if name.startswith("opt."):
            template = np.asarray(getattr(self.model.opt, name[4:]))
            dtype = np.dtype(np.float64) if template.dtype.kind == "f" else np.dtype(np.int32)
            return (self.num_envs, *template.shape), dtype
        template = getattr(self.model, name)
        return (self.num_envs, *template.shape), template.dtype

    def _nominal(self, name: str) -> np.ndarray:
        """The model's own value of field `name`, repeated for every env."""
        value = getattr(self.model.opt, name[4:]) if name.startswith("opt.") else getattr(self.model, name)
        shape, dtype = self._field_layout(name)
        return np.broadcast_to(np.asarray(value, dtype=dtype), shape)

    # -- domain randomisation -------------------------------------------------------------------------------
    def set_geom_friction(self, ids: np.ndarray, geom_ids: np.ndarray, mu: np.ndarray) -> None:
        """Sliding friction mu [len(ids)] on geoms `geom_ids` of envs `ids` (the feet, which have contact priority)."""
        friction = self.batch.expand("geom_friction")
        friction[np.ix_(ids, geom_ids, [0])] = mu[:, None, None]

    def set_body_mass(self, ids: np.ndarray, body_ids: np.ndarray, mass: np.ndarray, inertia: np.ndarray) -> None:
        """Per-env masses [n, K] and diagonal inertias [n, K, 3] of bodies `body_ids`; recomputes model constants."""
        self.batch.expand("body_mass")[np.ix_(ids, body_ids)] = mass
        self.batch.expand("body_inertia")[np.ix_(ids, body_ids)] = inertia
        self.batch.set_const(ids)

    def env_model(self, env_id: int) -> mujoco.MjModel:
        """A standalone MjModel of env `env_id` with its randomised parameters (for rendering or checks)."""
        return self.batch.get_model(env_id)


def _has_key(model: mujoco.MjModel, name: str) -> bool:
    try:
        model.key(name)
        return True
    except KeyError:
        return False


def check_keys(state: Any, expected: set[str], where: str) -> None:
    """`state` must be a dict with exactly the keys `expected`; ValueError naming `where` and the odd keys if not."""
    if not isinstance(state, dict):
        raise ValueError(f"{where}: expected a dict with keys {sorted(expected)}, got {type(state).__name__}")
    missing, extra = expected - set(state), set(state) - expected
    if missing or extra:
        raise ValueError(f"{where}: expected keys {sorted(expected)}; missing {sorted(missing)}, "
                         f"unexpected {sorted(extra)}")


def check_array(value: Any, where: str, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    """`value` as an array of exactly `shape` whose dtype is of kind `dtype`; ValueError naming `where` if not."""
    arr = np.asarray(value)
    if arr.shape != tuple(shape):
        raise ValueError(f"{where}: expected shape {tuple(shape)}, got {arr.shape} (was the state saved from an env "
                         f"with another num_envs, task or robot?)")
    if not np.issubdtype(arr.dtype, dtype):
        raise ValueError(f"{where}: expected {getattr(dtype, '__name__', str(dtype))} values, got {arr.dtype}")
    return arr


def robot_slices(model: mujoco.MjModel, robot: RobotSpec, foot_adr: int, term_adr: int
                 ) -> tuple[slice, slice, slice | np.ndarray, slice | np.ndarray]:
    """Where the robot's parts sit in a step's arrays, for either backend: (foot sensors, termination sensors) in
    sensordata, (joint dofs in qvel, actuators in ctrl / actuator_force), as slices where contiguous."""
    foot = slice(foot_adr, foot_adr + len(robot.foot_geoms))
    term = slice(term_adr, term_adr + len(robot.termination_bodies))
    dof = np.array([model.jnt_dofadr[model.joint(j).id] for j in robot.joint_names])
    act = np.array([model.actuator(a).id for a in robot.actuator_names])
    return foot, term, _as_slice(dof), _as_slice(act)


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """A contiguous ascending index array as a slice (basic indexing: views, faster); otherwise the array."""
    if len(index) and np.all(np.diff(index) == 1):
        return slice(int(index[0]), int(index[-1]) + 1)
    return index
