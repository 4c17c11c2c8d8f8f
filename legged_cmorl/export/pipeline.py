"""Export a run (or the shipped policy) into DIR: policy.onnx, policy.pt, policy.json — all or nothing.

Order of work, chosen so that a failure at any step leaves DIR exactly as it was:

1. load and validate the checkpoint (CheckpointError names the file and the problem; non-finite weights included);
2. make the task's env once (1 env) to read what only the env knows: observation layout, dt, thresholds;
3. write the three files into a fresh temporary folder beside DIR, `.DIR.export-PID-*` (same filesystem, so renames
   are atomic), after removing the ones left by exports that were killed (their PID no longer runs);
4. verify them there: `onnx.checker` (full check), and onnxruntime and TorchScript outputs against
   `TrainedPolicy.act` on random inputs (within 1e-5 of the output's scale), ONNX metadata equal to policy.json;
5. only then create DIR if needed and `os.replace` each verified file into it; the temporary folder is removed.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from legged_cmorl.checkpoint import CheckpointError
from legged_cmorl.export.graph import DeployablePolicy, onnx_bytes, onnx_session, torchscript_bytes
from legged_cmorl.export.metadata import action_mapping, build_policy_json, onnx_metadata, swing_targets
from legged_cmorl.io import remove_stale_temporaries
from legged_cmorl.policy import TrainedPolicy, load_policy, shipped_policy_dir

EXPORTED_FILES = ("policy.onnx", "policy.pt", "policy.json")
# Agreement of the exported files with the checkpoint's policy, relative to the size of its outputs: float32 rounding
# scales with the magnitudes computed, so an absolute bound fails correct exports of large actions. 1e-5 of the
# largest |action| (at least 1) is ~80 float32 ulps of it; two correct implementations differ by a few (the shipped
# biped: 1.1e-5 at actions of 32 on these random inputs, 3.6e-7 of the scale), a wrong graph by orders more.
PARITY_RTOL = 1e-5


def export_temporary_pattern(name: str) -> re.Pattern[str]:
    """The working folders an export into NAME makes beside it, `.NAME.export-PID-XXXXXXXX` (before the PID was
    part of the name: `.NAME.export-XXXXXXXX`); group 1 is the PID."""
    return re.compile(rf"^\.{re.escape(name)}\.export-(?:(\d+)-)?[a-z0-9_]+$")


class ExportError(RuntimeError):
    """An export that failed its own verification; nothing was written to the output folder."""


@dataclass(frozen=True)
class ExportResult:
    out_dir: Path
    files: dict[str, Path]  # file name -> path in out_dir
    source: str  # the checkpoint file exported
    max_abs_diff: dict[str, float]  # "onnx" / "torchscript" -> worst difference to TrainedPolicy.act
    policy_json: dict[str, Any]


def _make_env(policy: TrainedPolicy):
    try:
        env = policy.make_env(num_envs=1, seed=0)
    except ValueError as exc:
        raise CheckpointError(f"{policy.meta['_path']}: cannot make its task {policy.task!r} with overrides "
                              f"{policy.meta['task_overrides']} ({exc})") from exc
    for key in ("obs_dim", "action_dim", "num_objectives", "num_constraints"):
        if int(getattr(env, key)) != int(policy.meta[key]):
            raise CheckpointError(f"{policy.meta['_path']}: {key}: the checkpoint has {policy.meta[key]} but task "
                                  f"{policy.task!r} now has {getattr(env, key)} (the task changed since training)")
    return env


def _verify(folder: Path, policy: TrainedPolicy, doc: dict[str, Any]) -> dict[str, float]:
    """Check the written files against the policy they came from; raise ExportError on any disagreement."""
    import onnx

    model = onnx.load(str(folder / "policy.onnx"))
    try:
        onnx.checker.check_model(model, full_check=True)
    except onnx.checker.ValidationError as exc:
        raise ExportError(f"policy.onnx failed onnx.checker: {exc}") from exc
    props = {p.key: p.value for p in model.metadata_props}
    if props != onnx_metadata(doc):
        raise ExportError("policy.onnx metadata_props differ from policy.json")
    if json.loads((folder / "policy.json").read_text()) != doc:
        raise ExportError("policy.json on disk differs from the document built")

    rng = np.random.default_rng(0)
    batch = 64
    obs = rng.normal(size=(batch, policy.meta["obs_dim"])).astype(np.float32)
    preference = rng.dirichlet(np.ones(policy.num_objectives), size=batch).astype(np.float32)
    reference = policy.act(obs, preference)
    onnx_actions = onnx_session(folder / "policy.onnx").run(["actions"], {"obs": obs, "preference": preference})[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        scripted = torch.jit.load(str(folder / "policy.pt"))
    with torch.no_grad():
        ts_actions = scripted(torch.from_numpy(obs), torch.from_numpy(preference))[0].numpy()
    diffs = {"onnx": float(np.abs(onnx_actions - reference).max()),
             "torchscript": float(np.abs(ts_actions - reference).max())}
    tolerance = parity_tolerance(reference)
    for name, diff in diffs.items():
        if not diff < tolerance:
            raise ExportError(f"{name} output differs from the checkpoint's policy by {diff:.3g} (tolerance "
                              f"{tolerance:.3g}: {PARITY_RTOL} of the largest |action| {np.abs(reference).max():.3g})")
    return diffs


def parity_tolerance(reference: np.ndarray) -> float:
    """The largest difference to `reference` (the checkpoint's actions) an exported file may show: PARITY_RTOL of
    the output's scale, max(1, max |action|)."""
    return PARITY_RTOL * max(1.0, float(np.abs(reference).max()))


def _install(tmp: Path, out_dir: Path) -> dict[str, Path]:
    """Move verified files into out_dir, each with one atomic rename (policy.json last: it announces the set)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    installed = {}
    for name in EXPORTED_FILES:
        with open(tmp / name, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp / name, out_dir / name)
        installed[name] = out_dir / name
    fd = os.open(out_dir, os.O_RDONLY)  # make the renames themselves durable
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    return installed


def export_policy(source: str | os.PathLike | None, out_dir: str | os.PathLike,
                  task: str | None = None) -> ExportResult:
    """Export the run folder / checkpoint `source` (None: the policy shipped for `task`, default quadruped) into
    `out_dir`. With both given, the checkpoint must be of `task`."""
    source = shipped_policy_dir(task or "quadruped") if source is None else source
    policy = load_policy(source, expect_task=task)  # refuses non-finite weights
    env = _make_env(policy)
    doc = build_policy_json(policy.meta, env)
    deployable = DeployablePolicy(policy.actor, *action_mapping(env), swing=swing_targets(env))
    text = json.dumps(doc, indent=2) + "\n"

    out_dir = Path(out_dir).resolve()
    if out_dir.exists() and not out_dir.is_dir():
        raise ExportError(f"--out {out_dir}: exists and is not a folder")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out_dir.parent, export_temporary_pattern(out_dir.name))
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.export-{os.getpid()}-", dir=out_dir.parent))
    try:
        (tmp / "policy.onnx").write_bytes(onnx_bytes(deployable, onnx_metadata(doc)))
        (tmp / "policy.pt").write_bytes(torchscript_bytes(deployable, {"policy.json": text}))
        (tmp / "policy.json").write_text(text)
        diffs = _verify(tmp, policy, doc)
        files = _install(tmp, out_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return ExportResult(out_dir=out_dir, files=files, source=policy.meta["_path"], max_abs_diff=diffs,
                        policy_json=doc)
