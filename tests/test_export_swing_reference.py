"""Export of a policy whose task adds the swing reference: the graph's joint_targets equal the env's on a rollout."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from legged_cmorl.checkpoint import save_checkpoint
from legged_cmorl.envs import make
from legged_cmorl.export import pipeline
from legged_cmorl.export.graph import onnx_session
from legged_cmorl.export.synthetic import checkpoint_payload, random_actor

pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
OVERRIDES = {"swing_reference": 0.7}


@pytest.fixture(scope="module", params=["biped", "quadruped"])
def exported(request, tmp_path_factory):
    task = request.param
    env = make(task, num_envs=1, **OVERRIDES)
    actor = random_actor(env.obs_dim, env.num_objectives, env.action_dim, seed=3)
    with torch.no_grad():
        actor.mean_net[-1].weight.mul_(0.2)
    payload = checkpoint_payload(actor, task, list(env.objective_names), list(env.constraint_names),
                                 task_overrides=OVERRIDES, run_id="run-swing", iteration=1)
    root = tmp_path_factory.mktemp("swing")
    save_checkpoint(root / "run" / "checkpoints" / "latest.pt", payload)
    return task, pipeline.export_policy(root / "run", root / "out")


def test_policy_json_states_the_swing_term(exported) -> None:
    task, exported = exported
    doc = json.loads((exported.out_dir / "policy.json").read_text())
    gait = doc["gait"]
    assert gait["swing_reference"] == 0.7
    robot = make(task, num_envs=1).robot
    assert np.asarray(gait["swing_pose"]).shape == (len(robot.foot_geoms), len(robot.joint_names))
    assert gait["stand_threshold"] == 0.1
    assert "swing_pose" in doc["control"]["joint_target"]


def test_exported_joint_targets_equal_the_envs_along_a_rollout(exported) -> None:
    """Through stance, swing and a stand command (row 2), both files' joint_targets are what the env applies."""
    task, exported = exported
    env = make(task, num_envs=3, seed=0, randomize=False, resample_commands=False, **OVERRIDES)
    obs = env.reset(seed=0)
    env.set_commands(np.array([[0.5, 0.0, 0.0], [0.0, 0.0, -0.4], [0.0, 0.0, 0.0]]))
    obs = env.observe()
    session = onnx_session(exported.out_dir / "policy.onnx")
    scripted = torch.jit.load(str(exported.out_dir / "policy.pt"))
    preference = np.full((3, 2), 0.5, dtype=np.float32)
    swung = 0
    for _ in range(45):  # more than one clock period (biped 37.5 steps, quadruped 25)
        actions, targets = session.run(["actions", "joint_targets"], {"obs": obs, "preference": preference})
        clipped = np.clip(actions.astype(np.float64), -env.config.action_clip, env.config.action_clip)
        expected = env.joint_targets(clipped)
        np.testing.assert_allclose(targets, expected, atol=2e-5)
        ts_targets = scripted(torch.from_numpy(obs), torch.from_numpy(preference))[1].numpy()
        np.testing.assert_allclose(ts_targets, expected, atol=2e-5)
        plain = env.default_pose + env.robot.action_scale * clipped
        swung += int(np.abs(expected[:2] - plain[:2]).max() > 1e-3)
        np.testing.assert_allclose(expected[2], plain[2], atol=1e-12)  # told to stand: no swing term
        obs = env.step(actions)[0]
    assert swung > 30  # the swing term was on for most steps of the walking rows
