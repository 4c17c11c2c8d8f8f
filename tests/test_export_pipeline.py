"""`legged-cmorl export` end to end on the real quadruped task, and the ONNX deployment runner against the env."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from apps import deploy_sim
from legged_cmorl.checkpoint import CheckpointError, save_checkpoint
from legged_cmorl.cli import main as cli_main
from legged_cmorl.envs import make
from legged_cmorl.export import pipeline
from legged_cmorl.export.graph import DeployablePolicy, onnx_session
from legged_cmorl.export.metadata import POLICY_FORMAT
from legged_cmorl.export.synthetic import checkpoint_payload, random_actor
from legged_cmorl.policy import load_policy, shipped_policy_dir
from legged_cmorl.robots import load_robot

pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
REPO = Path(__file__).resolve().parents[1]
TASK = "quadruped"
PREFERENCE = np.array([0.6, 0.4], dtype=np.float32)
COMMAND = np.array([0.5, 0.0, 0.2])


def _write_run(folder: Path, env, seed: int = 1, obs_dim: int | None = None) -> Path:
    """A run folder holding a random (seeded) actor for `env`'s task. Its output is scaled down so the robot moves
    its joints visibly yet stays up for the 2 s rollout (a full-size random policy falls and the env resets)."""
    actor = random_actor(obs_dim or env.obs_dim, env.num_objectives, env.action_dim, seed=seed)
    with torch.no_grad():
        actor.mean_net[-1].weight.mul_(0.3)
    payload = checkpoint_payload(actor, TASK, list(env.objective_names), list(env.constraint_names),
                                 run_id="run-test", iteration=7)
    save_checkpoint(folder / "checkpoints" / "latest.pt", payload)
    return folder


@pytest.fixture(scope="module")
def env():
    return make(TASK, num_envs=1, seed=0)


@pytest.fixture(scope="module")
def exported(tmp_path_factory, env):
    root = tmp_path_factory.mktemp("export")
    run_dir = _write_run(root / "run", env)
    result = pipeline.export_policy(run_dir, root / "out")
    return run_dir, result


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


# ---------------------------------------------------------------------------------------------------------------
# Files and numerical parity


def test_writes_exactly_the_three_files(exported):
    _, result = exported
    assert sorted(p.name for p in result.out_dir.iterdir()) == sorted(pipeline.EXPORTED_FILES)
    assert not [p for p in result.out_dir.parent.iterdir() if ".export-" in p.name], "temporary folder left behind"
    model = onnx.load(str(result.files["policy.onnx"]))
    onnx.checker.check_model(model, full_check=True)


@pytest.mark.parametrize("batch", [1, 64])
def test_exported_files_match_trained_policy(exported, env, batch):
    run_dir, result = exported
    policy = load_policy(run_dir)
    rng = np.random.default_rng(batch)
    obs = (rng.normal(size=(batch, env.obs_dim)) * 2).astype(np.float32)
    w = rng.dirichlet(np.ones(env.num_objectives), size=batch).astype(np.float32)
    reference = policy.act(obs, w)
    onnx_actions = onnx_session(result.files["policy.onnx"]).run(["actions"], {"obs": obs, "preference": w})[0]
    scripted = torch.jit.load(str(result.files["policy.pt"]))
    ts_actions = scripted(torch.from_numpy(obs), torch.from_numpy(w))[0].numpy()
    assert np.abs(onnx_actions - reference).max() < 1e-5
    assert np.abs(ts_actions - reference).max() < 1e-5
    assert result.max_abs_diff["onnx"] < 1e-5 and result.max_abs_diff["torchscript"] < 1e-5


# ---------------------------------------------------------------------------------------------------------------
# policy.json


def test_policy_json_matches_robot_spec_and_env(exported, env):
    _, result = exported
    doc = json.loads(result.files["policy.json"].read_text())
    robot = load_robot(TASK)
    assert doc["format"] == POLICY_FORMAT
    r, c = doc["robot"], doc["control"]
    assert r["name"] == robot.name and Path(r["scene_xml"]) == robot.scene_xml
    assert r["joint_names"] == list(robot.joint_names) and r["actuator_names"] == list(robot.actuator_names)
    assert r["default_pose"] == list(robot.default_pose)
    assert (r["kp"], r["kd"], r["torque_limit"]) == (robot.kp, robot.kd, robot.torque_limit)
    assert len(r["joint_range"]) == len(r["ctrl_range"]) == env.action_dim
    assert c["action_scale"] == robot.action_scale and c["action_clip"] == env.config.action_clip
    assert (c["control_dt"], c["physics_dt"]) == (env.control_dt, env.physics_dt)
    assert c["decimation"] * c["physics_dt"] == pytest.approx(c["control_dt"])
    assert doc["gait"]["period_s"] == robot.gait.period_s
    assert doc["gait"]["phase_offsets"] == list(robot.gait.phase_offsets)
    for key in ("lin_vel_x", "lin_vel_y", "yaw_rate"):
        assert doc["commands"][key] == list(getattr(env.task_spec.commands, key))
    layout = [(t["name"], t["start"], t["stop"], tuple(t["scale"])) for t in doc["observation"]["terms"]]
    assert layout == [(t.name, t.start, t.stop, t.scale) for t in env.obs_layout]
    assert all(t["definition"] for t in doc["observation"]["terms"])
    assert doc["observation"]["dim"] == env.obs_dim
    task = doc["task"]
    assert task["name"] == TASK
    assert task["objective_names"] == list(env.objective_names)
    assert task["constraint_names"] == list(env.constraint_names) == ["foot_contact", "balance", "height"]
    assert task["constraint_thresholds"] == pytest.approx(env.constraint_thresholds.tolist())
    assert task["overrides"] == env.overrides
    assert doc["preference"]["dim"] == env.num_objectives
    assert doc["training"]["run_id"] == "run-test" and doc["training"]["iteration"] == 7
    assert doc["onnx"]["outputs"]["joint_targets"] == ["batch", env.action_dim]


def test_onnx_metadata_and_torchscript_extra_file_equal_policy_json(exported):
    _, result = exported
    doc = json.loads(result.files["policy.json"].read_text())
    model = onnx.load(str(result.files["policy.onnx"]))
    props = {p.key: json.loads(p.value) for p in model.metadata_props}
    assert props == doc
    extra = {"policy.json": ""}
    torch.jit.load(str(result.files["policy.pt"]), _extra_files=extra)
    assert json.loads(extra["policy.json"]) == doc


# ---------------------------------------------------------------------------------------------------------------
# Deployment runner vs the toolkit's env


def test_runner_reproduces_env_rollout(exported, env):
    """2 s from the same state, same command and preference: env + TrainedPolicy vs runner + onnxruntime."""
    run_dir, result = exported
    policy = load_policy(run_dir)
    sim = policy.make_env(num_envs=1, seed=0, randomize=False, resample_commands=False)
    sim.reset()
    sim.set_commands(COMMAND)
    qpos0, qvel0 = sim.qpos[0].copy(), sim.qvel[0].copy()
    obs = sim.observe()
    env_obs, env_qpos = [], []
    steps = int(round(2.0 / sim.control_dt))
    for _ in range(steps):
        env_obs.append(obs[0].copy())
        obs, _, _, terminated, truncated, _ = sim.step(policy.act(obs, PREFERENCE))
        assert not (terminated[0] or truncated[0]), "the test policy must stay up for the whole comparison"
        env_qpos.append(sim.qpos[0].copy())
    env_obs, env_qpos = np.array(env_obs), np.array(env_qpos)

    log = deploy_sim.run(result.out_dir, PREFERENCE, COMMAND, 2.0, qpos=qpos0, qvel=qvel0)
    assert log["qpos"].shape == env_qpos.shape
    # The observation rebuilt from policy.json alone equals the env's, step by step.
    assert np.abs(log["obs"] - env_obs).max() < 1e-5
    assert np.abs(log["qpos"] - env_qpos).max() < 1e-5
    # Not vacuous: the joints moved well beyond the tolerance (obs[9:9+J] is the joint_pos term).
    assert np.ptp(env_qpos[:, 7:], axis=0).max() > 0.1
    assert np.abs(np.diff(env_obs[:, 9:9 + env.action_dim], axis=0)).max() > 0.01


def test_runner_imports_neither_torch_nor_legged_cmorl(exported):
    _, result = exported
    script = (
        "import runpy, sys\n"
        f"sys.argv = ['deploy_sim', {str(result.out_dir)!r}, '--preference', '0.5', '0.5', '--seconds', '0.2']\n"
        "try:\n"
        f"    runpy.run_path({str(REPO / 'apps' / 'deploy_sim.py')!r}, run_name='__main__')\n"
        "except SystemExit as exc:\n"
        "    assert exc.code == 0, exc.code\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'legged_cmorl', 'onnx'))\n"
        "print('FORBIDDEN', bad)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, env=env,
                         cwd=result.out_dir)
    assert out.returncode == 0, out.stderr
    assert "FORBIDDEN []" in out.stdout, out.stdout
    assert "base moved" in out.stdout


def test_play_onnx_command_and_bad_preference(exported, capsys):
    _, result = exported
    assert cli_main(["play-onnx", str(result.out_dir), "--preference", "0.5", "0.5", "--seconds", "0.1"]) == 0
    assert "quadruped" in capsys.readouterr().out
    assert cli_main(["play-onnx", str(result.out_dir), "--preference", "0.7", "0.7"]) == 2
    assert "preference" in capsys.readouterr().err
    assert cli_main(["play-onnx", str(result.out_dir), "--preference", "1.0"]) == 2
    assert "expected 2 weights" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------------------------
# Refusals leave DIR untouched


@pytest.fixture
def previous_export(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    for name in pipeline.EXPORTED_FILES:
        (out / name).write_text(f"previous {name}")
    return out


def _assert_untouched(out: Path) -> None:
    assert _snapshot(out) == {name: f"previous {name}".encode() for name in sorted(pipeline.EXPORTED_FILES)}
    assert not [p for p in out.parent.iterdir() if ".export-" in p.name], "temporary folder left behind"


def test_truncated_checkpoint_is_refused_and_dir_untouched(tmp_path, env, previous_export, capsys):
    run_dir = _write_run(tmp_path / "run", env)
    ckpt = run_dir / "checkpoints" / "latest.pt"
    ckpt.write_bytes(ckpt.read_bytes()[:2000])
    assert cli_main(["export", str(run_dir), "--out", str(previous_export)]) == 2
    err = capsys.readouterr().err
    assert "latest.pt" in err and "not a readable checkpoint" in err
    _assert_untouched(previous_export)


def test_nan_weights_are_refused(tmp_path, env, previous_export):
    run_dir = _write_run(tmp_path / "run", env)
    ckpt = run_dir / "checkpoints" / "latest.pt"
    payload = torch.load(ckpt, weights_only=False)
    payload["actor"]["mean_net.2.weight"][0, 0] = float("nan")
    save_checkpoint(ckpt, payload)
    with pytest.raises(CheckpointError, match=r"mean_net\.2\.weight holds NaN"):
        pipeline.export_policy(run_dir, previous_export)
    _assert_untouched(previous_export)


def test_checkpoint_of_another_obs_layout_is_refused(tmp_path, env, previous_export):
    run_dir = _write_run(tmp_path / "run", env, obs_dim=env.obs_dim - 3)
    with pytest.raises(CheckpointError, match=f"obs_dim: the checkpoint has {env.obs_dim - 3}"):
        pipeline.export_policy(run_dir, previous_export)
    _assert_untouched(previous_export)


def test_failed_verification_leaves_dir_untouched(tmp_path, env, exported, previous_export, monkeypatch):
    """An exporter that produced a wrong graph is caught before any file moves. The wrong graph here is another
    policy's (the module export, seed 1, relabelled with this export's metadata): cheap and maximally wrong."""
    run_dir = _write_run(tmp_path / "run", env, seed=2)
    other = onnx.load(str(exported[1].files["policy.onnx"]))

    def wrong_graph(policy: DeployablePolicy, metadata):
        del other.metadata_props[:]
        for key, value in metadata.items():
            other.metadata_props.add(key=key, value=value)
        return other.SerializeToString()

    monkeypatch.setattr(pipeline, "onnx_bytes", wrong_graph)
    with pytest.raises(pipeline.ExportError, match="onnx output differs"):
        pipeline.export_policy(run_dir, previous_export)
    _assert_untouched(previous_export)


def test_a_graph_slightly_off_is_still_refused(tmp_path, env, previous_export, monkeypatch):
    """The tolerance is relative to the output's scale (1e-5 of it), not loose: the real graph with its largest
    weight matrix scaled by 1 + 1e-4 fails verification."""
    from onnx import numpy_helper

    run_dir = _write_run(tmp_path / "run", env, seed=3)
    real = pipeline.onnx_bytes

    def slightly_off(policy: DeployablePolicy, metadata):
        model = onnx.load_from_string(real(policy, metadata))
        weight = max(model.graph.initializer, key=lambda t: int(np.prod(t.dims)))
        weight.CopyFrom(numpy_helper.from_array(numpy_helper.to_array(weight) * np.float32(1 + 1e-4), weight.name))
        return model.SerializeToString()

    monkeypatch.setattr(pipeline, "onnx_bytes", slightly_off)
    with pytest.raises(pipeline.ExportError, match=r"onnx output differs .* \(tolerance .*: 1e-05 of the largest"):
        pipeline.export_policy(run_dir, previous_export)
    _assert_untouched(previous_export)


def test_no_run_dir_exports_the_policy_shipped_for_the_task(tmp_path, capsys):
    for task, argv in (("quadruped", []), ("biped", ["--task", "biped"])):
        out = tmp_path / task
        assert cli_main(["export", *argv, "--out", str(out)]) == 0, capsys.readouterr().err
        assert json.loads((out / "policy.json").read_text())["task"]["name"] == task
        assert (out / "policy.onnx").is_file() and (out / "policy.pt").is_file()
    assert cli_main(["export", "--task", "hexapod", "--out", str(tmp_path / "x")]) == 2
    assert "no shipped policy for task 'hexapod'" in capsys.readouterr().err
    assert cli_main(["export", str(shipped_policy_dir("biped")), "--task", "quadruped", "--out",
                     str(tmp_path / "y")]) == 2
    assert "quadruped" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_runner_observation_equals_env_on_random_states(exported, env):
    """Tilted, spinning, off-pose states (far from the upright rollout) with a random command, last action and
    phase: the runner's observation, built from policy.json, equals the env's."""
    _, result = exported
    spec = json.loads(result.files["policy.json"].read_text())
    build = deploy_sim.ObservationBuilder(spec)
    sim = make(TASK, num_envs=8, seed=0, randomize=False, resample_commands=False)
    sim.reset()
    rng = np.random.default_rng(5)
    # First a few steps with a known action from standing (nobody falls, so nothing resets), so that last_action
    # and the gait clock are non-trivial; then jump to the random states (set_state keeps both).
    actions = rng.uniform(-2, 2, size=(8, env.action_dim)).astype(np.float32)
    for _ in range(3):
        assert not sim.step(actions)[3].any()
    qpos = np.array(sim.qpos)
    quat = rng.normal(size=(8, 4))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qpos[:, 7:] += rng.uniform(-0.3, 0.3, size=(8, env.action_dim))
    qvel = rng.normal(size=(8, sim.model.nv))
    sim.set_state(qpos, qvel)
    commands = rng.uniform(-1, 1, size=(8, 3))
    sim.set_commands(commands)
    expected = sim.observe()
    robot = deploy_sim.SimRobot(spec)
    for i in range(8):
        robot.data.qpos[:], robot.data.qvel[:] = sim.qpos[i], sim.qvel[i]
        phase = (3 * sim.control_dt / spec["gait"]["period_s"]) % 1.0
        obs = build(robot.read(), commands[i], np.clip(actions[i], -10, 10), phase)
        np.testing.assert_allclose(obs, expected[i], atol=1e-6, rtol=0)


def test_an_export_removes_the_working_folder_of_a_killed_export(tmp_path):
    """The first export is SIGKILLed after writing its files into the working folder; the next one into the same
    folder removes that leftover (and one named before PIDs were part of the name), not a live export's."""
    import signal

    from apps.explorer.untrained import write_untrained_run

    run = write_untrained_run(tmp_path / "run")
    out = tmp_path / "out"
    code = ("import os, sys; from legged_cmorl.export import pipeline\n"
            "pipeline._verify = lambda *a: os.kill(os.getpid(), 9)\n"
            "pipeline.export_policy(sys.argv[1], sys.argv[2])\n")
    assert subprocess.run([sys.executable, "-c", code, str(run), str(out)]).returncode == -signal.SIGKILL
    (killed,) = [p for p in tmp_path.iterdir() if p.name.startswith(".out.export-")]
    assert (killed / "policy.onnx").is_file() and not out.exists()
    legacy = tmp_path / ".out.export-k3j4h5g6"
    live = tmp_path / f".out.export-{os.getpid()}-abcdefgh"
    for folder in (legacy, live):
        folder.mkdir()
    pipeline.export_policy(run, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["run", "out", live.name])
