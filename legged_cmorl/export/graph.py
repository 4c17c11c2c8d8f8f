"""The deployable function and its two serialised forms: ONNX (onnxruntime, TensorRT, ...) and TorchScript (libtorch).

Both files compute the same thing, `DeployablePolicy.forward`:

    actions       = actor(obs, preference)                 the deterministic mean, normaliser baked in
    joint_targets = default_pose + action_scale * clip(actions, -action_clip, action_clip)
                    [+ swing targets, where the task adds the robot's swing pose along the gait clock]
                                                           what the position actuators (or a robot's PD loop) track

`actions` are *scaled offsets* from the default pose in action units; `joint_targets` are absolute joint positions
in radians. A robot loop needs only `joint_targets`; `actions` is what the next observation's "last action" term
reads (the env keeps the unscaled action), so both are outputs.

The preference is not validated inside the graph (a graph cannot raise): the caller must pass rows on the simplex
(non-negative, summing to 1), as `legged_cmorl.policy.validate_preference` checks in the toolkit.
"""

from __future__ import annotations

import copy
import io
import logging
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import torch
from torch import nn

from legged_cmorl.algo.modules import UniversalActor

INPUT_NAMES = ("obs", "preference")
OUTPUT_NAMES = ("actions", "joint_targets")
# Opset 20 is what the torch 2.13 exporter targets natively and onnxruntime >= 1.17 runs; older opsets make the
# exporter run a version-conversion pass that buys nothing for Gemm/Elu/Concat graphs.
ONNX_OPSET = 20


class SwingTargets(nn.Module):
    """The env's swing reference (`TaskConfig.swing_reference`) from the observation: the gait phase from its
    (sin, cos) clock term, "told to stand" from its command term, then sum_f lift_f * pose[f] with
    lift_f = sin(pi s) over foot f's swing phase (`legged_cmorl.envs.terms.swing_lift`)."""

    def __init__(self, pose: Sequence[Sequence[float]], phase_offsets: Sequence[float], duty: float,
                 stand_threshold: float, phase_index: int, command_index: int,
                 command_scale: Sequence[float]) -> None:
        super().__init__()
        self.register_buffer("pose", torch.tensor([list(r) for r in pose], dtype=torch.float32))  # [F, nu]
        self.register_buffer("phase_offsets", torch.tensor(list(phase_offsets), dtype=torch.float32).unsqueeze(0))
        self.register_buffer("command_scale", torch.tensor(list(command_scale), dtype=torch.float32).unsqueeze(0))
        self.duty = float(duty)
        self.stand_threshold = float(stand_threshold)
        self.phase_index = int(phase_index)  # obs[:, i] = sin(2 pi phase), obs[:, i + 1] = cos(2 pi phase)
        self.command_index = int(command_index)  # obs[:, i:i + 3] = command * command_scale

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        angle = torch.atan2(obs[:, self.phase_index], obs[:, self.phase_index + 1])
        phase = torch.remainder(angle / (2.0 * torch.pi), 1.0)
        command = obs[:, self.command_index:self.command_index + 3] / self.command_scale
        speed = torch.sqrt(command[:, 0] * command[:, 0] + command[:, 1] * command[:, 1])  # no ONNX hypot
        standing = (speed < self.stand_threshold) & (
            torch.abs(command[:, 2]) < self.stand_threshold)
        local = torch.remainder(phase.unsqueeze(1) + self.phase_offsets, 1.0)
        lift = torch.sin(torch.pi * torch.clamp((local - self.duty) / (1.0 - self.duty), 0.0, 1.0))
        swinging = (local >= self.duty) & ~standing.unsqueeze(1)
        return torch.where(swinging, lift, torch.zeros_like(lift)) @ self.pose


class DeployablePolicy(nn.Module):
    """obs [B, obs_dim], preference [B, N] -> (actions [B, nu], joint_targets [B, nu]); eval mode, no gradients."""

    def __init__(self, actor: UniversalActor, default_pose: Sequence[float], action_scale: float,
                 action_clip: float | None = None, swing: SwingTargets | None = None) -> None:
        super().__init__()
        if len(default_pose) != actor.action_dim:
            raise ValueError(f"default_pose: expected {actor.action_dim} joint positions (one per action), "
                             f"got {len(default_pose)}")
        # A private copy: exporting must never flip the caller's actor out of training mode or share its buffers.
        self.actor = copy.deepcopy(actor).eval()
        self.register_buffer("default_pose", torch.tensor(list(default_pose), dtype=torch.float32).unsqueeze(0))
        self.action_scale = float(action_scale)
        # The env clips actions before scaling; the same clip here keeps joint_targets equal to what it applies.
        self.action_clip = float("inf") if action_clip is None else float(action_clip)
        self.has_swing = swing is not None
        self.swing = swing if swing is not None else nn.Identity()  # TorchScript needs a module in either case
        for p in self.parameters():
            p.requires_grad_(False)

    def forward(self, obs: torch.Tensor, preference: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        actions = self.actor(obs, preference)
        clipped = torch.clamp(actions, -self.action_clip, self.action_clip)
        targets = self.default_pose + self.action_scale * clipped
        if self.has_swing:
            targets = targets + self.swing(obs)
        return actions, targets


def _example_inputs(policy: DeployablePolicy, batch: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    # Batch 2, not 1: a size-1 example invites exporters to specialise the batch axis to a constant.
    obs = torch.zeros(batch, policy.actor.obs_dim)
    preference = torch.full((batch, policy.actor.num_objectives), 1.0 / policy.actor.num_objectives)
    return obs, preference


def onnx_bytes(policy: DeployablePolicy, metadata: dict[str, str] | None = None) -> bytes:
    """Serialise with the torch.export-based (dynamo) exporter into one self-contained ONNX model.

    Why this exporter: it is torch's supported path (the TorchScript-based one is deprecated and warns), and after
    its optimisation pass the graph is the minimal one, Sub/Div (normaliser) -> Concat -> Gemm/Elu... -> Mul/Add,
    identical op for op to what the legacy exporter gives, so it costs nothing at inference time; only the export
    itself is slower (~2 s). The weights are saved inside the file (no policy.onnx.data beside it). `metadata`
    becomes the model's metadata_props (string key -> string value), readable from any ONNX runtime.
    """
    import onnx  # fail here, with the import error, if the export extra is not installed

    obs, preference = _example_inputs(policy)
    batch = torch.export.Dim("batch", min=1)
    # The op registry logs a warning per torchvision op when torchvision is absent: irrelevant to an MLP.
    registry_log = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = registry_log.level
    registry_log.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the exporter's progress chatter and deprecation notes are not for users
            program = torch.onnx.export(
                policy,
                (obs, preference),
                dynamo=True,
                input_names=list(INPUT_NAMES),
                output_names=list(OUTPUT_NAMES),
                dynamic_shapes={"obs": {0: batch}, "preference": {0: batch}},
                opset_version=ONNX_OPSET,
                optimize=True,
                verbose=False,
            )
    finally:
        registry_log.setLevel(level)
    model = program.model_proto
    model.producer_name = "legged-cmorl"
    del model.metadata_props[:]
    for key, value in (metadata or {}).items():
        model.metadata_props.add(key=key, value=value)
    buffer = io.BytesIO()
    onnx.save_model(model, buffer, save_as_external_data=False)
    return buffer.getvalue()


def torchscript_bytes(policy: DeployablePolicy, extra_files: dict[str, str] | None = None) -> bytes:
    """Serialise with torch.jit.script (not trace): scripting keeps the batch axis symbolic by construction.

    `extra_files` (e.g. {"policy.json": ...}) ride inside the archive, readable with `torch.jit.load(..., _extra_files)`
    or libtorch's `torch::jit::load(path, device, extra_files)`, so the .pt is self-describing like the ONNX file.
    """
    with warnings.catch_warnings():
        # torch 2.13 marks TorchScript deprecated; libtorch still loads it
        warnings.simplefilter("ignore", DeprecationWarning)
        scripted = torch.jit.script(policy)
        buffer = io.BytesIO()
        torch.jit.save(scripted, buffer, _extra_files=extra_files or {})
    return buffer.getvalue()


def onnx_session(path: str | os.PathLike, threads: int = 1):
    """An onnxruntime CPU session with a fixed thread count (1 by default: a control loop wants no thread pool)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = threads
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(Path(path)), options, providers=["CPUExecutionProvider"])
