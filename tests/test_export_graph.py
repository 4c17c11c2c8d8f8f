"""ONNX and TorchScript files compute exactly what `TrainedPolicy.act` computes (no env needed)."""

from __future__ import annotations

import io

import numpy as np
import onnx
import pytest
import torch

from legged_cmorl.algo.modules import NetworkConfig
from legged_cmorl.checkpoint import save_checkpoint
from legged_cmorl.export.graph import DeployablePolicy, onnx_bytes, onnx_session, torchscript_bytes
from legged_cmorl.export.synthetic import checkpoint_payload, random_actor
from legged_cmorl.policy import load_policy

OBS_DIM, N, NU = 45, 3, 12
# torch 2.13 marks torch.jit.load deprecated; loading TorchScript is exactly what a libtorch user does.
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")

DEFAULT_POSE = np.linspace(-1.0, 1.0, NU).astype(np.float32)
ACTION_SCALE = 0.25
ACTION_CLIP = 0.5  # small, so that some random actions exceed it and the clip is exercised


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A checkpoint on disk -> TrainedPolicy (the reference) and the two exported files written from it."""
    folder = tmp_path_factory.mktemp("graph")
    config = NetworkConfig(actor_hidden=[64, 32], activation="elu")
    actor = random_actor(OBS_DIM, N, NU, config, seed=3)
    save_checkpoint(folder / "ckpt.pt", checkpoint_payload(actor, "quadruped", ["a", "b", "c"],
                                                           ["foot_contact", "balance", "height"], config=config))
    policy = load_policy(folder / "ckpt.pt")
    deployable = DeployablePolicy(policy.actor, DEFAULT_POSE.tolist(), ACTION_SCALE, ACTION_CLIP)
    (folder / "policy.onnx").write_bytes(onnx_bytes(deployable, {"answer": "42"}))
    (folder / "policy.pt").write_bytes(torchscript_bytes(deployable, {"policy.json": '{"k": 1}'}))
    return policy, folder


def _inputs(batch: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    obs = (rng.normal(size=(batch, OBS_DIM)) * 3.0).astype(np.float32)
    preference = rng.dirichlet(np.ones(N), size=batch).astype(np.float32)
    return obs, preference


@pytest.mark.parametrize("batch", [1, 64])
def test_onnx_and_torchscript_match_trained_policy(exported, batch):
    policy, folder = exported
    obs, preference = _inputs(batch, seed=batch)
    reference = policy.act(obs, preference)
    assert np.abs(reference).max() > ACTION_CLIP, "reference actions too small for the comparison to mean anything"
    expected_targets = DEFAULT_POSE + ACTION_SCALE * np.clip(reference, -ACTION_CLIP, ACTION_CLIP)

    session = onnx_session(folder / "policy.onnx")
    actions, targets = session.run(["actions", "joint_targets"], {"obs": obs, "preference": preference})
    assert actions.shape == (batch, NU) and actions.dtype == np.float32
    assert np.abs(actions - reference).max() < 1e-5
    np.testing.assert_allclose(targets, expected_targets, atol=1e-5, rtol=0)

    scripted = torch.jit.load(io.BytesIO((folder / "policy.pt").read_bytes()))
    ts_actions, ts_targets = scripted(torch.from_numpy(obs), torch.from_numpy(preference))
    assert np.abs(ts_actions.numpy() - reference).max() < 1e-5
    np.testing.assert_allclose(ts_targets.numpy(), expected_targets, atol=1e-5, rtol=0)


def test_normaliser_and_preference_matter(exported):
    """Guards the parity test against a vacuous pass: both inputs change the output well beyond the tolerance."""
    policy, folder = exported
    session = onnx_session(folder / "policy.onnx")
    obs, preference = _inputs(8, seed=7)
    base = session.run(["actions"], {"obs": obs, "preference": preference})[0]
    other_w = np.roll(preference, 1, axis=1)
    assert np.abs(session.run(["actions"], {"obs": obs, "preference": other_w})[0] - base).max() > 1e-3
    # Without the normaliser the net would see raw obs: emulate it by undoing the normaliser on the input.
    norm = policy.actor.normalizer
    pre_normalised = (obs * (norm._std + norm.eps).numpy() + norm._mean.numpy()).astype(np.float32)
    direct = session.run(["actions"], {"obs": pre_normalised, "preference": preference})[0]
    assert np.abs(direct - base).max() > 1e-3


def test_onnx_file_is_self_contained_and_valid(exported):
    _, folder = exported
    assert sorted(p.name for p in folder.iterdir()) == ["ckpt.pt", "policy.onnx", "policy.pt"]  # no .data file
    model = onnx.load(str(folder / "policy.onnx"), load_external_data=False)
    onnx.checker.check_model(model, full_check=True)
    assert not any(t.data_location == onnx.TensorProto.EXTERNAL for t in model.graph.initializer)
    names = {i.name: i for i in model.graph.input}
    assert set(names) == {"obs", "preference"}
    assert [o.name for o in model.graph.output] == ["actions", "joint_targets"]
    for name, width in (("obs", OBS_DIM), ("preference", N)):
        dims = names[name].type.tensor_type.shape.dim
        assert dims[0].dim_param and not dims[0].dim_value, f"{name}: batch axis must be symbolic"
        assert dims[1].dim_value == width
    assert {p.key: p.value for p in model.metadata_props} == {"answer": "42"}
    # The minimal graph: no shape plumbing, no training-only ops.
    assert [n.op_type for n in model.graph.node] == ["Sub", "Div", "Concat", "Gemm", "Elu", "Gemm", "Elu", "Gemm",
                                                     "Clip", "Mul", "Add"]


def test_torchscript_carries_extra_files(exported):
    _, folder = exported
    extra = {"policy.json": ""}
    torch.jit.load(str(folder / "policy.pt"), _extra_files=extra)
    assert extra["policy.json"] == b'{"k": 1}'


def test_export_leaves_the_callers_actor_alone(exported):
    policy, _ = exported
    policy.actor.train()
    DeployablePolicy(policy.actor, DEFAULT_POSE.tolist(), ACTION_SCALE)
    assert policy.actor.training and all(p.requires_grad for p in policy.actor.parameters())
    policy.actor.eval()


def test_default_pose_length_is_checked(exported):
    policy, _ = exported
    with pytest.raises(ValueError, match="default_pose"):
        DeployablePolicy(policy.actor, [0.0] * (NU - 1), ACTION_SCALE)


def test_bench_export_runs_and_checks_agreement():
    """The benchmark's figures are not asserted (timing is not a test); that it runs, and cross-checks the three
    backends against each other, is."""
    from legged_cmorl.bench.export import run

    result = run(calls=40, rounds=2)
    assert set(result["latency"]) == {"torch_eager", "torchscript", "onnxruntime"}
    assert result["calls_per_backend"] == 40
    assert all(s["median_us"] > 0 and s["p99_us"] >= s["median_us"] for s in result["latency"].values())
