"""`legged-cmorl export [RUN_DIR] [--task TASK] --out DIR`: write policy.onnx, policy.pt and policy.json
(see docs/export.md)."""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", nargs="?", help="run folder or .pt checkpoint (default: the shipped policy)")
    parser.add_argument("--task", default=None,
                        help="without RUN_DIR: whose shipped policy to export (default quadruped); with RUN_DIR: "
                             "the task the checkpoint must be of")
    parser.add_argument("--out", required=True, help="output folder (created; files in it are replaced atomically)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary instead of text")


def main(args: argparse.Namespace) -> int:
    import json

    from legged_cmorl.export.extra import missing_extra_message

    missing = missing_extra_message("legged-cmorl export")
    if missing is not None:
        print(missing, file=sys.stderr)
        return 2
    from legged_cmorl.checkpoint import CheckpointError
    from legged_cmorl.export.pipeline import ExportError, export_policy

    try:
        result = export_policy(args.run_dir, args.out, task=args.task)
    except (CheckpointError, ExportError) as exc:
        print(f"legged-cmorl export: error: {exc}", file=sys.stderr)
        return 2
    training = result.policy_json["training"]
    if args.json:
        print(json.dumps({"out_dir": str(result.out_dir), "files": {k: str(v) for k, v in result.files.items()},
                          "source": result.source, "max_abs_diff": result.max_abs_diff,
                          "run_id": training["run_id"], "iteration": training["iteration"]}, indent=2))
        return 0
    print(f"exported {result.source} (run {training['run_id']}, iteration {training['iteration']}) to "
          f"{result.out_dir}:")
    for name, path in result.files.items():
        print(f"  {name:12s} {path.stat().st_size:>9d} bytes")
    print(f"  verified: onnxruntime / TorchScript vs the checkpoint, max |diff| "
          f"{result.max_abs_diff['onnx']:.1e} / {result.max_abs_diff['torchscript']:.1e}")
    return 0
