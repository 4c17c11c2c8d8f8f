"""The MuJoCo Warp backend (`make(..., physics="warp")`) against the `mujoco.batch` one.

The comparison tests are opt-in (`pytest -m warp`, tests/conftest.py) and skip when mujoco_warp is not installed
(the `warp` extra): on a CPU their first run compiles Warp's kernels for about a minute or two (cached afterwards
in Warp's kernel cache). The refusals below them need no Warp and run in the suite.

Tolerance (docs/tasks.md, "Physics backends"): Warp computes in float32, so from the same state and with the same
actions the two backends agree to float32 rounding that the contact dynamics amplify a little, not bit for bit.
Over STEPS control steps of 6 envs (home pose plus joint and base-velocity noise, or the randomised reset with
pushes; random actions) the test asks |qpos| <= 1e-4, |qvel| <= 1e-3 (rad, m, rad/s, m/s), power within 1e-2 W,
and identical foot contacts; docs/results.md has the measured deviations.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from legged_cmorl.envs import make

REPO = Path(__file__).resolve().parents[1]
NUM_ENVS = 6
STEPS = 20
QPOS_TOL, QVEL_TOL, POWER_TOL = 1e-4, 1e-3, 1e-2


def _warp_available() -> bool:
    try:
        import mujoco_warp  # noqa: F401
    except ImportError:
        return False
    return True


needs_warp = pytest.mark.skipif(not _warp_available(), reason="needs the warp extra (pip install 'legged-cmorl[warp]')")


def _pair(task: str, randomize: bool = False):
    """The two backends' envs in the same states: home pose plus noise set by hand (randomize=False), or the
    env's own randomised reset (friction, masses, joint and velocity noise, yaw; pushes every 0.2 s)."""
    options = {"randomize": True, "push_interval_s": 0.2} if randomize else {"randomize": False}
    ref = make(task, num_envs=NUM_ENVS, seed=0, **options)
    warp = make(task, num_envs=NUM_ENVS, seed=0, physics="warp", device="cpu", **options)
    rng = np.random.default_rng(1)
    if randomize:
        ref.reset()
        warp.reset()
        return ref, warp, rng
    qpos = np.tile(ref.qpos[0], (NUM_ENVS, 1))
    qpos[:, ref._qadr] += rng.uniform(-0.05, 0.05, (NUM_ENVS, ref.action_dim))
    qvel = np.zeros((NUM_ENVS, ref.model.nv))
    qvel[:, :6] = rng.uniform(-0.1, 0.1, (NUM_ENVS, 6))
    for env in (ref, warp):
        env.set_state(qpos, qvel)
    return ref, warp, rng


@pytest.mark.warp
@needs_warp
@pytest.mark.parametrize("randomize", [False, True], ids=["exact", "randomized"])
@pytest.mark.parametrize("task", ["quadruped", "biped"])
def test_warp_follows_mujoco_batch(task, randomize):
    ref, warp, rng = _pair(task, randomize)
    assert np.array_equal(ref.qpos, warp.qpos) and np.array_equal(ref.foot_contacts, warp.foot_contacts)
    worst = {"qpos": 0.0, "qvel": 0.0, "power": 0.0}
    for _ in range(STEPS):
        actions = rng.normal(0.0, 0.3, (NUM_ENVS, ref.action_dim)).astype(np.float32)
        a = ref.step(actions)
        b = warp.step(actions)
        assert not (a[3].any() or b[3].any()), "an env ended: the comparison would compare two resets"
        assert np.array_equal(ref.foot_contacts, warp.foot_contacts)
        worst["qpos"] = max(worst["qpos"], float(np.abs(ref.qpos - warp.qpos).max()))
        worst["qvel"] = max(worst["qvel"], float(np.abs(ref.qvel - warp.qvel).max()))
        worst["power"] = max(worst["power"], float(np.abs(a[5]["power"] - b[5]["power"]).max()))
    print(task, "randomized" if randomize else "exact", "max deviation", worst)
    assert worst["qpos"] <= QPOS_TOL and worst["qvel"] <= QVEL_TOL and worst["power"] <= POWER_TOL, worst


@pytest.mark.warp
@needs_warp
def test_warp_randomised_model_fields_match_mujoco_batch():
    """The same draws land in the same per-env fields; set_const derives the same constants (to float32)."""
    ref, warp, _ = _pair("quadruped", randomize=True)
    for i in range(NUM_ENVS):
        mine, theirs = ref.physics.env_model(i), warp.physics.env_model(i)
        for name in ("geom_friction", "body_mass", "body_inertia"):
            assert np.array_equal(getattr(mine, name), getattr(theirs, name)), name
    assert not np.array_equal(ref.physics.env_model(0).body_mass, ref.physics.env_model(1).body_mass)
    for name in ("body_subtreemass", "body_invweight0", "dof_invweight0", "actuator_acc0"):
        device = getattr(warp.physics.wmodel, name).numpy().reshape(NUM_ENVS, -1)
        host = np.stack([getattr(ref.physics.env_model(i), name).reshape(-1) for i in range(NUM_ENVS)])
        assert np.allclose(device, host, rtol=1e-5, atol=0.0), name


@pytest.mark.warp
@needs_warp
def test_warp_state_dict_resumes_exactly():
    """A fresh warp env that loads another's state steps exactly as that env does (same device, CPU), randomised
    model fields included."""
    _, a, rng = _pair("quadruped", randomize=True)
    actions = rng.normal(0.0, 0.3, (4, NUM_ENVS, a.action_dim)).astype(np.float32)
    a.step(actions[0])
    b = make("quadruped", num_envs=NUM_ENVS, seed=5, push_interval_s=0.2, physics="warp", device="cpu")
    b.load_state_dict(a.state_dict())
    assert np.array_equal(a.foot_contacts, b.foot_contacts)
    for act in actions[1:]:
        ra, rb = a.step(act), b.step(act)
        assert np.array_equal(ra[0], rb[0]) and np.array_equal(ra[1], rb[1])
    assert np.array_equal(a.qpos, b.qpos) and np.array_equal(a.qvel, b.qvel)


# -- refusals (no Warp needed) ------------------------------------------------------------------------------------
def test_unknown_physics_and_a_device_for_mujoco_are_refused():
    with pytest.raises(ValueError, match=r"physics: expected one of \['mujoco', 'warp'\], got 'mjx'"):
        make("quadruped", num_envs=2, physics="mjx")
    with pytest.raises(ValueError, match="only physics='warp' takes a device"):
        make("quadruped", num_envs=2, device="cuda")


def test_without_the_warp_extra_make_names_it():
    code = ("import sys\n"
            "sys.modules['mujoco_warp'] = None  # as if the extra were not installed: importing it fails\n"
            "from legged_cmorl.envs import make\n"
            "try:\n"
            "    make('quadruped', num_envs=2, randomize=False, physics='warp')\n"
            "except ImportError as exc:\n"
            "    print(exc)\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "pip install 'legged-cmorl[warp]'" in done.stdout


@pytest.mark.warp
@needs_warp
def test_bench_env_measures_the_warp_backend(capsys):
    import json

    from legged_cmorl.cli import main

    assert main(["bench", "env", "--physics", "warp", "--device", "cpu", "--num-envs", "2", "--steps", "2",
                 "--rounds", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["physics"] == "warp" and out["device"] == "cpu" and out["randomize"] is True
    for key in ("env_steps_per_s", "raw_warp_physics_steps_per_s", "ratio_env_vs_raw_warp"):
        assert out[key] > 0
    assert out["startup_s"]["make_and_reset"] > 0


def test_without_the_warp_extra_bench_env_says_so_in_one_line():
    code = ("import sys\n"
            "sys.modules['mujoco_warp'] = None  # as if the extra were not installed: importing it fails\n"
            "from legged_cmorl.cli import main\n"
            "sys.exit(main(['bench', 'env', '--physics', 'warp', '--json']))\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stdout == ""
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("legged-cmorl bench env: error: physics='warp' needs mujoco_warp")
    assert "pip install 'legged-cmorl[warp]'" in lines[0]


@pytest.mark.warp
@needs_warp
def test_warp_resets_a_blown_up_env_like_mujoco_batch():
    ref, warp, _ = _pair("quadruped")
    qpos, qvel = ref.qpos.copy(), ref.qvel.copy()
    qvel[0, 6:] = 5e3  # joint velocities far beyond MAX_ABS_QVEL
    actions = np.zeros((NUM_ENVS, ref.action_dim), dtype=np.float32)
    for env in (ref, warp):
        env.set_state(qpos, qvel)
        obs, _, _, terminated, _, info = env.step(actions)
        assert info["physics_reset"].tolist() == [True] + [False] * (NUM_ENVS - 1)
        assert terminated[0] and np.all(np.isfinite(obs)) and np.abs(env.qvel).max() < 1e3


@pytest.mark.warp
@needs_warp
def test_warp_follows_mujoco_batch_through_a_partial_randomised_reset():
    """Env 0 falls (dropped below the fall height) and is reset with new random parameters mid-run; every env,
    the reset one and those that go on, keeps following mujoco.batch."""
    ref, warp, rng = _pair("quadruped", randomize=True)
    low = ref.qpos[:1].copy()
    low[0, 2] = 0.5 * ref.robot.fall_height
    actions = rng.normal(0.0, 0.3, (12, NUM_ENVS, ref.action_dim)).astype(np.float32)
    for env in (ref, warp):
        env.set_state(low, np.zeros((1, ref.model.nv)), env_ids=[0])
    for k, act in enumerate(actions):
        a, b = ref.step(act), warp.step(act)
        assert np.array_equal(a[3], b[3]) and a[3].tolist() == [k == 0] + [False] * (NUM_ENVS - 1)
        assert np.array_equal(ref.foot_contacts, warp.foot_contacts)
        assert np.abs(ref.qpos - warp.qpos).max() <= QPOS_TOL and np.abs(ref.qvel - warp.qvel).max() <= QVEL_TOL
    mine, theirs = ref.physics.env_model(0), warp.physics.env_model(0)
    assert np.array_equal(mine.body_mass, theirs.body_mass)
