"""What the package declares matches what the code needs: the pinned ranges hold the installed versions, the pin's
reason (mujoco.batch with Batch.expanded) is there, and the commands that need the export extra say so in one line."""

from __future__ import annotations

import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement

REPO = Path(__file__).resolve().parents[1]


def _declared(name: str) -> Requirement:
    for text in metadata.requires("legged-cmorl") or []:
        requirement = Requirement(text)
        if requirement.name == name and requirement.marker is None:
            return requirement
    raise AssertionError(f"legged-cmorl declares no {name} requirement")


@pytest.mark.parametrize("name", ["mujoco", "rsl-rl-lib", "gymnasium", "torch"])
def test_installed_versions_lie_in_the_declared_ranges(name):
    requirement = _declared(name)
    installed = metadata.version(name)
    assert requirement.specifier.contains(installed, prereleases=True), (name, installed, str(requirement))


def test_the_mujoco_pin_is_what_the_batched_physics_needs():
    from mujoco import batch

    assert hasattr(batch, "Batch") and hasattr(batch.Batch, "expanded")
    assert str(_declared("mujoco").specifier) in ("<5,>=4.0", ">=4.0,<5")


@pytest.mark.parametrize("argv", [["export", "--out", "OUT"], ["bench", "export", "--json"]])
def test_without_the_export_extra_the_command_says_so_in_one_line(tmp_path, argv):
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in argv]
    code = ("import sys\n"
            "for name in ('onnx', 'onnxruntime', 'onnxscript'):\n"
            "    sys.modules[name] = None  # as if the extra were not installed: importing it fails\n"
            "from legged_cmorl.cli import main\n"
            f"sys.exit(main({argv!r}))\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stdout == ""
    command = "legged-cmorl " + " ".join(argv[:2] if argv[0] == "bench" else argv[:1])
    assert done.stderr.splitlines() == [f"{command}: error: needs onnx, onnxruntime, onnxscript, which the 'export' "
                                        f"extra installs: pip install 'legged-cmorl[export]'"]
    assert not (tmp_path / "out").exists()
