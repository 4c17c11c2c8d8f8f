"""The CLI finds the apps' commands (and any other distribution's) through entry points: `--help` lists them
without importing them, a plugin adds a working command, and one whose entry point does not load says so in one line.

Each case runs the real `legged-cmorl` in a subprocess; a plugin is a real distribution (a dist-info folder with
entry_points.txt beside its module) put on PYTHONPATH.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from legged_cmorl.cli.plugins import BENCHMARK_GROUP, COMMAND_GROUP, Command, discover

HEAVY = ("torch", "viser", "onnxruntime", "legged_cmorl_apps.explorer", "legged_cmorl_apps.deploy_sim")

LOADED_AFTER = """
import sys
from legged_cmorl.cli import main
try:
    main({argv!r})
except SystemExit:
    pass
print("LOADED", *sorted(sys.modules), file=sys.stderr)
"""


def _cli(argv: list[str], tmp_path: Path, pythonpath: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, MUJOCO_GL="egl")
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    return subprocess.run([sys.executable, "-m", "legged_cmorl", *argv], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)


def _plugin(root: Path, module: str, source: str, entry_points: str) -> Path:
    """A minimal installed distribution under `root`: its module and its dist-info with entry_points.txt."""
    root.mkdir(exist_ok=True)
    (root / f"{module}.py").write_text(source)
    info = root / f"{module}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module}\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(entry_points)
    return root


def test_the_apps_commands_are_found_under_their_installed_name():
    commands, benchmarks = discover(COMMAND_GROUP), discover(BENCHMARK_GROUP)
    assert commands["explore"] == Command("legged_cmorl_apps.explorer.cli",
                                          "open the viser preference explorer in a browser")
    assert commands["play-onnx"].module == "legged_cmorl_apps.deploy_sim"
    assert benchmarks["explore"].module == "legged_cmorl_apps.explorer.bench"


def test_the_apps_table_names_modules_of_its_own_package():
    from apps import commands

    assert commands.EXPLORE.module == "apps.explorer.cli"  # imported from the checkout, as the tests do


@pytest.mark.parametrize("argv", [["--help"], ["tasks"], ["bench", "--help"]])
def test_help_and_tasks_import_no_app_and_no_torch(tmp_path, argv):
    done = subprocess.run([sys.executable, "-c", LOADED_AFTER.format(argv=argv)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    (loaded,) = [line.split()[1:] for line in done.stderr.splitlines() if line.startswith("LOADED")]
    assert [m for m in loaded if m.startswith(HEAVY)] == []


@pytest.mark.parametrize("argv, lines", [
    (["--help"], ["explore open the viser preference explorer in a browser",
                  "play-onnx drive the MuJoCo robot from an exported policy.onnx (sim-to-sim check)"]),
    (["bench", "--help"], ["explore explorer live-loop and headless render rates"]),
])
def test_help_lists_the_apps_commands_with_their_line(tmp_path, argv, lines):
    done = _cli(argv, tmp_path)
    assert done.returncode == 0
    listed = " ".join(done.stdout.split())
    assert [line for line in lines if line not in listed] == []


def test_a_plugin_distribution_adds_a_command(tmp_path):
    source = ('"""legged-cmorl hello."""\n'
              "def add_arguments(parser):\n    parser.add_argument('--name', default='world')\n"
              "def main(args):\n    print(f'hello {args.name}')\n    return 3\n"
              "HELLO = ('hello_plugin', 'say hello')\n"
              "TASKS = ('hello_plugin', 'not the tasks command')\n")
    root = _plugin(tmp_path / "site", "hello_plugin", source,
                   f"[{COMMAND_GROUP}]\nhello = hello_plugin:HELLO\ntasks = hello_plugin:TASKS\n")
    done = _cli(["hello", "--name", "robot"], tmp_path, root)
    assert (done.returncode, done.stdout, done.stderr) == (3, "hello robot\n", "")
    listed = " ".join(_cli(["--help"], tmp_path, root).stdout.split())
    assert "hello say hello" in listed and "not the tasks command" not in listed  # built-in names stay built in
    assert "quadruped" in _cli(["tasks"], tmp_path, root).stdout


def test_a_command_whose_entry_point_does_not_load_is_a_one_line_error(tmp_path):
    root = _plugin(tmp_path / "site", "gone_plugin", "",
                   f"[{COMMAND_GROUP}]\ngone = not_installed_anywhere.commands:GONE\n"
                   f"[{BENCHMARK_GROUP}]\ngone = gone_plugin:NOTHING\n")
    for argv, prog in ((["gone", "--port", "0"], "legged-cmorl gone"), (["bench", "gone"], "legged-cmorl bench gone")):
        done = _cli(argv, tmp_path, root)
        assert done.returncode == 2 and done.stdout == ""
        assert len(done.stderr.splitlines()) == 1, done.stderr
        assert done.stderr.startswith(f"{prog}: error: unavailable: entry point 'gone = ")
    assert "No module named 'not_installed_anywhere'" in _cli(["gone"], tmp_path, root).stderr
    assert "AttributeError" in _cli(["bench", "gone"], tmp_path, root).stderr
    listed = _cli(["--help"], tmp_path, root)  # the other commands still work
    assert listed.returncode == 0 and "gone" in listed.stdout and "explore" in listed.stdout
