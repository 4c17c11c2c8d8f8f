"""`LocomotionEnv.state_dict()` / `load_state_dict()`: a fresh env that loads a saved state steps bit-identically.

The reference is the original env itself: env A runs K steps, its state goes through `torch.save` / `torch.load`
(as in a checkpoint), a fresh env B of another seed loads it, and both then take the same actions. The episodes are
made short and the timers fast so that the 50 compared steps cross automatic resets (time-outs and falls), command
resamples and pushes, with domain randomisation on.
"""

from __future__ import annotations

import copy
import io

import numpy as np
import pytest
import torch

from legged_cmorl.envs import make

# 0.3 s episodes (15 steps), commands every 0.1 s, a push every 0.12 s: all of them happen within 50 steps.
FAST = dict(episode_length_s=0.3, resample_s=0.1, push_interval_s=0.12, randomize=True)
NUM_ENVS = 12
PUSH_STEPS = 6  # push_interval_s / control_dt (0.02 s on both robots)


def _actions(env, count: int, seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 0.8, (count, env.num_envs, env.action_dim))


def _saved(env) -> dict:
    """The env's state after a round trip through torch.save / torch.load, as a checkpoint stores it."""
    buffer = io.BytesIO()
    torch.save(env.state_dict(), buffer)
    buffer.seek(0)
    return torch.load(buffer, weights_only=False)


def _assert_same_step(out_a, out_b, k: int) -> None:
    names = ("obs", "objectives", "costs", "terminated", "truncated")
    for name, x, y in zip(names, out_a[:5], out_b[:5]):
        assert np.array_equal(x, y), f"step {k}: {name} differs"
    assert out_a[5].keys() == out_b[5].keys()
    for key in out_a[5]:
        assert np.array_equal(out_a[5][key], out_b[5][key]), f"step {k}: info[{key!r}] differs"


def _assert_same_env(a, b) -> None:
    assert np.array_equal(a.observe(), b.observe())
    assert np.array_equal(a.qpos, b.qpos) and np.array_equal(a.qvel, b.qvel)
    assert np.array_equal(a.physics.batch.state, b.physics.batch.state)  # time, act, ctrl, warm-start too
    assert np.array_equal(a.foot_contacts, b.foot_contacts)
    assert np.array_equal(a.commands, b.commands) and np.array_equal(a.gait_phase, b.gait_phase)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state


@pytest.mark.parametrize("task", ["quadruped", "biped"])
def test_loaded_env_steps_exactly_like_the_original(task):
    a = make(task, num_envs=NUM_ENVS, seed=3, num_threads=1, **FAST)
    actions = _actions(a, 20 + 50)
    a.reset()
    for k in range(20):
        a.step(actions[k])
    state = _saved(a)

    # Another seed, another thread count, already reset (so randomised differently): the load must overwrite it all.
    b = make(task, num_envs=NUM_ENVS, seed=11, num_threads=2, **FAST)
    b.reset()
    assert not np.array_equal(a.observe(), b.observe())
    b.load_state_dict(state)
    _assert_same_env(a, b)
    for i in (0, NUM_ENVS - 1):  # the randomised model of an env (friction, masses) came along
        ma, mb = a.physics.env_model(i), b.physics.env_model(i)
        assert np.array_equal(ma.geom_friction, mb.geom_friction) and np.array_equal(ma.body_mass, mb.body_mass)
        assert np.array_equal(ma.dof_M0, mb.dof_M0)

    ended = resampled = pushed = 0
    for k in range(20, 70):
        before = a.commands.copy()
        due_push = np.any((a.episode_step > 0) & (a.episode_step % PUSH_STEPS == 0))  # pushed in this step
        out_a, out_b = a.step(actions[k]), b.step(actions[k])
        _assert_same_step(out_a, out_b, k)
        done = out_a[3] | out_a[4]
        ended += int(done.sum())
        resampled += int(np.any((a.commands != before).any(axis=1) & ~done))
        pushed += int(bool(due_push))
    _assert_same_env(a, b)
    # The compared window really crossed what makes a resume hard.
    assert ended >= NUM_ENVS and resampled >= 3 and pushed >= 3, (ended, resampled, pushed)


def test_the_state_carries_what_decides_the_steps():
    """The check above can fail: a state without the solver warm-start, or with other frictions, diverges.

    Episodes are long here, so that no reset (which clears the warm-start) hides a cold start.
    """
    long = dict(FAST, episode_length_s=2.0)
    a = make("quadruped", num_envs=NUM_ENVS, seed=5, **long)
    actions = _actions(a, 30, seed=1)
    a.reset()
    for k in range(10):
        a.step(actions[k])
    state = _saved(a)

    slippery = copy.deepcopy(state)
    slippery["physics"]["model"]["geom_friction"][:, :, 0] *= 0.5
    envs = {}
    for name, variant in {"exact": state, "cold": state, "slippery": slippery}.items():
        envs[name] = make("quadruped", num_envs=NUM_ENVS, seed=5, **long)
        envs[name].load_state_dict(variant)
    warm = envs["cold"].physics.batch.bind("qacc_warmstart")  # a live view of the state rows
    assert np.any(warm != 0)
    warm[...] = 0.0
    for k in range(10, 30):
        a.step(actions[k])
        for env in envs.values():
            env.step(actions[k])
    assert np.array_equal(envs["exact"].qpos, a.qpos)
    assert not np.array_equal(envs["cold"].qpos, a.qpos)
    assert not np.array_equal(envs["slippery"].qpos, a.qpos)


def test_state_saved_before_the_first_reset_restores_the_nominal_model():
    a = make("quadruped", num_envs=4, seed=2, **FAST)  # never reset: no randomised field yet
    state = _saved(a)
    assert state["needs_reset"] and not state["physics"]["model"]
    b = make("quadruped", num_envs=4, seed=9, **FAST)
    b.reset()  # randomised: the load must put the model's own values back
    b.load_state_dict(state)
    assert np.array_equal(b.physics.env_model(0).geom_friction, b.model.geom_friction)
    actions = _actions(a, 5)
    for k in range(5):
        _assert_same_step(a.step(actions[k]), b.step(actions[k]), k)


def _refused(env, state, *fragments: str) -> None:
    before = env.state_dict()
    with pytest.raises(ValueError) as info:
        env.load_state_dict(state)
    for fragment in fragments:
        assert fragment in str(info.value), str(info.value)
    after = env.state_dict()  # a refused state changes nothing
    assert np.array_equal(before["physics"]["state"], after["physics"]["state"])
    assert before["rng"] == after["rng"] and np.array_equal(before["commands"], after["commands"])


def test_bad_states_are_refused_naming_the_field():
    a = make("quadruped", num_envs=4, seed=0, **FAST)
    a.reset()
    a.step(np.zeros((4, a.action_dim)))
    good = _saved(a)
    b = make("quadruped", num_envs=4, seed=1, **FAST)
    b.reset()

    def edited(**changes):
        state = copy.deepcopy(good)
        for path, value in changes.items():
            target = state
            *parents, leaf = path.split("__")
            for p in parents:
                target = target[p]
            if value is KeyError:
                del target[leaf]
            else:
                target[leaf] = value
        return state

    _refused(b, _saved(make("quadruped", num_envs=5, seed=0, **FAST)), "env_state.num_envs", "expected 4")
    _refused(b, edited(task="biped"), "env_state.task")
    _refused(b, edited(config__push_vel=0.9), "env_state.config.push_vel", "0.5")
    _refused(b, edited(commands=np.zeros((4, 2))), "env_state.commands", "(4, 3)")
    _refused(b, edited(episode_step=np.zeros(4)), "env_state.episode_step", "integer")
    _refused(b, edited(rng={"bit_generator": "MT19937"}), "env_state.rng")
    _refused(b, edited(last_action=KeyError), "env_state", "missing ['last_action']")
    _refused(b, edited(physics__state=good["physics"]["state"][:, :-1]), "env_state.physics.state")
    _refused(b, edited(physics__model__geom_frictoin=good["physics"]["model"]["geom_friction"]),
             "env_state.physics.model.geom_frictoin")
    _refused(b, edited(physics__model__body_mass=np.ones((4, 3))), "env_state.physics.model.body_mass")
    biped = make("biped", num_envs=4, seed=0, **FAST)
    _refused(biped, good, "env_state.task")
    # num_threads has no effect on results, so it may differ.
    make("quadruped", num_envs=4, seed=0, num_threads=1, **FAST).load_state_dict(good)
