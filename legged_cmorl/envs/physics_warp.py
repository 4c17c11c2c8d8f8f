"""`WarpBatchPhysics`: the `BatchPhysics` seam on MuJoCo Warp (`mujoco_warp`), one Warp world per env.

Selected by `make(task, num_envs, seed, physics="warp", device=...)`; needs the `warp` extra
(`pip install 'legged-cmorl[warp]'`, which pins mujoco-warp to the release matching our mujoco). It steps the same
compiled task model (`build_task_model`: the same contact sensors) with the same substeps and ctrl, and returns the same
`StepResult`. What differs from the `mujoco.batch` backend, and is documented in docs/tasks.md ("Physics backends"):

- Warp computes in float32, so trajectories follow the `mujoco.batch` ones within a tolerance, not bit for bit
  (tests/test_physics_warp.py states and checks it).
- Domain randomisation writes per-world model fields (`put_model` batch sizes) and reruns `mujoco_warp.set_const`
  on every world (it takes no world subset); the derived constants match `mj_setConst` to float32 rounding.
- Health: a world is unstable on NaN/inf, a velocity above MAX_ABS_QVEL, or a Warp overflow flag (bad qacc,
  constraint or contact buffers full); MuJoCo's C warning counters do not exist here.
- The task terms are numpy, so every control step copies qpos/qvel (and the recorded substep forces and sensors)
  to the host once; the substeps themselves run on the device with no host copy.
"""

from __future__ import annotations

import copy
from typing import Any

import mujoco
import numpy as np

from legged_cmorl.envs.physics import (
    MAX_ABS_QVEL,
    HeldFootContacts,
    StepResult,
    _has_key,
    check_array,
    check_keys,
    robot_slices,
)
from legged_cmorl.envs.terms import joint_power
from legged_cmorl.robots.spec import RobotSpec

try:  # the optional `warp` extra
    import mujoco_warp as mjw
    import warp as wp
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError("physics='warp' needs mujoco_warp, which the 'warp' extra installs: "
                      f"pip install 'legged-cmorl[warp]' ({exc})") from exc


# Domain randomisation writes these (host mirrors below, uploaded on change)...
_RANDOMISED = ("geom_friction", "body_mass", "body_inertia")
# ...and mujoco_warp.set_const derives these from them: all held per world.
_PER_ENV_FIELDS = _RANDOMISED + ("body_subtreemass", "body_invweight0", "dof_invweight0", "tendon_invweight0",
                                 "actuator_acc0")


def _unstable_mask() -> int:
    """Warp overflow bits that mean a world's step is not to be trusted (like MuJoCo's warnings)."""
    kind = mjw.OverflowType
    return int(kind.BADQACC | kind.NEFC | kind.NJMAX_NNZ | kind.BROADPHASE | kind.NARROWPHASE)


class WarpBatchPhysics(HeldFootContacts):
    """num_envs Warp worlds of one model, stepped `substeps` physics steps per control step.

    `qpos`, `qvel`, `ctrl` are float64 host arrays [B, nq|nv|nu] the env reads and writes, as with `BatchPhysics`;
    they are uploaded before every step (float64 -> float32) and qpos/qvel are read back after it.
    """

    def __init__(self, model: mujoco.MjModel, robot: RobotSpec, num_envs: int, substeps: int, foot_adr: int,
                 term_adr: int, device: str | None = None):
        self.model = model
        self.num_envs = num_envs
        self.substeps = substeps
        self.device = wp.get_device(device) if device is not None else wp.get_preferred_device()
        with wp.ScopedDevice(self.device):
            # Per-world copies of the randomised fields and of what set_const derives from them.
            self.wmodel = mjw.put_model(model, batch_sizes={name: num_envs for name in _PER_ENV_FIELDS
                                                            if getattr(model, name).size})
            self.wmodel.opt.warn_overflow = 0  # overflow is reported through unstable(), not printed
            self.wdata = mjw.make_data(model, nworld=num_envs)
            B, S = num_envs, substeps
            # Per-substep records on the device, read back once per control step.
            self._rec_force = wp.zeros((S, B, model.nu), dtype=float)
            self._rec_qvel = wp.zeros((S, B, model.nv), dtype=float)  # qvel before each substep
            self._rec_sens = wp.zeros((S, B, model.nsensordata), dtype=float)
            self._reset_mask = wp.zeros(B, dtype=bool)
        self.qpos = np.tile(model.qpos0, (num_envs, 1))
        self.qvel = np.zeros((num_envs, model.nv))
        self.ctrl = np.zeros((num_envs, model.nu))
        self._sensordata = np.zeros((num_envs, model.nsensordata))  # of the last call, per env
        self._overflow = np.zeros(num_envs, dtype=np.int64)
        self._unstable_bits = _unstable_mask()
        self._foot, self._term, self._dof, self._act = robot_slices(model, robot, foot_adr, term_adr)
        self._held_contacts: np.ndarray | None = None
        self._held: np.ndarray | None = None
        self.home_key = model.key("home").id if _has_key(model, "home") else -1
        # float64 host mirrors of the randomised fields, [B, ...] (what env_model and state_dict report)
        self._fields = {name: np.tile(getattr(model, name), (num_envs,) + (1,) * getattr(model, name).ndim)
                        for name in _RANDOMISED}

    # -- host <-> device ------------------------------------------------------------------------------------
    def _upload(self) -> None:
        d = self.wdata
        for host, dev in ((self.qpos, d.qpos), (self.qvel, d.qvel), (self.ctrl, d.ctrl)):
            dev.assign(host.astype(np.float32))

    def _download_state(self) -> None:
        self.qpos[...] = self.wdata.qpos.numpy()
        self.qvel[...] = self.wdata.qvel.numpy()
        self._overflow[...] = self.wdata.overflow.numpy()

    # -- stepping -------------------------------------------------------------------------------------------
    def step(self) -> StepResult:
        """Advance every env `substeps` physics steps with the current ctrl; measure power, contacts, health."""
        self._held_contacts = self._held = None
        d, B = self.wdata, self.num_envs
        nv, nu, ns = self.model.nv, self.model.nu, self.model.nsensordata
        with wp.ScopedDevice(self.device):
            self._upload()
            for k in range(self.substeps):
                wp.copy(self._rec_qvel, d.qvel, dest_offset=k * B * nv, count=B * nv)
                mjw.step(self.wmodel, d)
                # actuator_force and sensordata of substep k are those of the state before it, as in MuJoCo's
                # mj_step (and the mujoco.batch records).
                wp.copy(self._rec_force, d.actuator_force, dest_offset=k * B * nu, count=B * nu)
                if ns:
                    wp.copy(self._rec_sens, d.sensordata, dest_offset=k * B * ns, count=B * ns)
            self._download_state()
            force = self._rec_force.numpy().transpose(1, 0, 2).astype(np.float64)  # [B, S, nu]
            joint_vel = self._rec_qvel.numpy().transpose(1, 0, 2)[:, :, self._dof].astype(np.float64)
            sens = self._rec_sens.numpy().transpose(1, 0, 2)  # [B, S, nsensordata]
        self._sensordata[...] = sens[:, -1]
        power = joint_power(force[:, :, self._act], joint_vel)
        foot = sens[:, -1, self._foot] > 0
        term = np.any(sens[:, :, self._term] > 0, axis=(1, 2))
        return StepResult(power=power, foot_contacts=foot, termination_contact=term, unstable=self.unstable())

    def unstable(self) -> np.ndarray:
        """bool [B]: a Warp overflow flag (bad qacc, full buffers), NaN/inf, or a velocity above MAX_ABS_QVEL."""
        flagged = (self._overflow & self._unstable_bits) != 0
        finite = np.isfinite(self.qpos).all(axis=1) & np.isfinite(self.qvel).all(axis=1)
        fast = np.abs(np.nan_to_num(self.qvel, nan=np.inf)).max(axis=1) > MAX_ABS_QVEL
        return flagged | ~finite | fast

    def _forward(self, ids: np.ndarray) -> None:
        """Upload the host state, recompute derived quantities, keep the new sensors of envs `ids` only."""
        with wp.ScopedDevice(self.device):
            self._upload()
            mjw.forward(self.wmodel, self.wdata)  # every world; forward changes no state (warm-start, time)
            self._sensordata[ids] = self.wdata.sensordata.numpy()[ids]

    # -- state ----------------------------------------------------------------------------------------------
    def reset(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
        """Reset envs `ids` (sorted int array) to the given state: clears time, warm-start, overflow flags."""
        if len(ids) == 0:
            return
        self._release_held(ids)
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[ids] = True
        with wp.ScopedDevice(self.device):
            self._reset_mask.assign(mask)
            mjw.reset_data(self.wmodel, self.wdata, reset=self._reset_mask)
        self._overflow[ids] = 0
        self.qpos[ids] = qpos
        self.qvel[ids] = qvel
        self.ctrl[ids] = ctrl
        self._forward(ids)

    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Overwrite positions and velocities of envs `ids` (keeps time and ctrl) and recompute their sensors."""
        self._release_held(ids)
        self.qpos[ids] = qpos
        self.qvel[ids] = qvel
        self._forward(ids)

    # -- snapshot -------------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """The device state that decides later steps (float32 as Warp holds it), the randomised model fields
        (set_const re-derives the rest on load) and the last foot contacts."""
        d = self.wdata
        state = {name: getattr(d, name).numpy().copy() for name in ("qpos", "qvel", "ctrl", "time",
                                                                        "qacc_warmstart")}
        return {"backend": "warp", "state": state, "overflow": self._overflow.copy(),
                "foot_contacts": self.foot_contacts_now().copy(),
                "model": {name: values.copy() for name, values in self._fields.items()}}

    def load_state_dict(self, state: dict[str, Any], where: str = "physics") -> None:
        """Restore `state_dict()` of a Warp batch of the same model and size; ValueError naming a bad field."""
        check_keys(state, {"backend", "state", "overflow", "foot_contacts", "model"}, where)
        if state["backend"] != "warp":
            raise ValueError(f"{where}.backend: expected 'warp' (this env's physics), got {state['backend']!r}")
        d, B = self.wdata, self.num_envs
        rows = state["state"]
        check_keys(rows, {"qpos", "qvel", "ctrl", "time", "qacc_warmstart"}, f"{where}.state")
        arrays = {name: check_array(rows[name], f"{where}.state.{name}", getattr(d, name).shape, np.floating)
                  for name in rows}
        overflow = check_array(state["overflow"], f"{where}.overflow", (B,), np.integer)
        nfoot = self._foot.stop - self._foot.start
        contacts = check_array(state["foot_contacts"], f"{where}.foot_contacts", (B, nfoot), np.bool_)
        check_keys(state["model"], set(_RANDOMISED), f"{where}.model")
        fields = {name: check_array(state["model"][name], f"{where}.model.{name}", values.shape, np.floating)
                  for name, values in self._fields.items()}
        for name, values in fields.items():
            self._fields[name][...] = values
        self._upload_fields(_RANDOMISED)
        self._set_const()
        with wp.ScopedDevice(self.device):
            for name, values in arrays.items():
                getattr(d, name).assign(values.astype(np.float32))
            d.overflow.assign(overflow.astype(np.int32))
        self._download_state()
        self.ctrl[...] = arrays["ctrl"]
        self._held_contacts = contacts.copy()
        self._held = np.ones(B, dtype=bool)

    # -- domain randomisation -------------------------------------------------------------------------------
    def set_geom_friction(self, ids: np.ndarray, geom_ids: np.ndarray, mu: np.ndarray) -> None:
        """Sliding friction mu [len(ids)] on geoms `geom_ids` of envs `ids` (the feet, which have contact priority)."""
        self._fields["geom_friction"][np.ix_(ids, geom_ids, [0])] = mu[:, None, None]
        self._upload_fields(("geom_friction",))

    def set_body_mass(self, ids: np.ndarray, body_ids: np.ndarray, mass: np.ndarray, inertia: np.ndarray) -> None:
        """Per-env masses [n, K] and diagonal inertias [n, K, 3] of bodies `body_ids`; recomputes model constants."""
        self._fields["body_mass"][np.ix_(ids, body_ids)] = mass
        self._fields["body_inertia"][np.ix_(ids, body_ids)] = inertia
        self._upload_fields(("body_mass", "body_inertia"))
        self._set_const()

    def _upload_fields(self, names: tuple[str, ...]) -> None:
        with wp.ScopedDevice(self.device):
            for name in names:
                getattr(self.wmodel, name).assign(self._fields[name].astype(np.float32))

    def _set_const(self) -> None:
        """Re-derive the per-world constants (every world: mujoco_warp.set_const takes no world subset)."""
        with wp.ScopedDevice(self.device):
            self._upload()
            mjw.set_const(self.wmodel, self.wdata)

    def env_model(self, env_id: int) -> mujoco.MjModel:
        """A standalone MjModel of env `env_id` with its randomised parameters (for rendering or checks)."""
        out = copy.copy(self.model)
        for name, values in self._fields.items():
            getattr(out, name)[...] = values[env_id]
        mujoco.mj_setConst(out, mujoco.MjData(out))
        return out
