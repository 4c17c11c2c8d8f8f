"""A non-editable install works: the wheel carries the robots, the shipped policies and the apps (as the package
legged_cmorl_apps, no top-level `apps`), runs a task and the apps' commands, and says in one line when the apps are
missing.

The wheel is built from a copy of the sources (so no build/ folder of the checkout leaks stale files into it) with
`pip wheel --no-deps --no-build-isolation`, and installed with `--no-deps --no-index` into a fresh venv whose only
other path is this environment's site-packages (through a .pth file, which adds the folder but does not run the
editable install's finder in it). Everything then runs from a folder outside the checkout, so only the installed
copy of legged_cmorl can be imported. Nothing needs the network.
"""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from legged_cmorl.envs import make

REPO = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "setup.py", "README.md", "legged_cmorl", "apps", "robots")

STEP = """
import json, sys
import gymnasium, numpy as np
import legged_cmorl
from legged_cmorl.robots import ROBOTS_DIR
env = gymnasium.make("legged_cmorl/Quadruped-v0")
obs, _ = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape, np.float32))
print(json.dumps({"package": legged_cmorl.__file__, "robots": str(ROBOTS_DIR), "obs": list(obs.shape),
                  "reward": list(reward.shape), "cost": list(info["cost"].shape),
                  "max_episode_steps": env.spec.max_episode_steps}))
"""


def _run(command: list[str], cwd: Path, env: dict[str, str]) -> str:
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"{command} exited {done.returncode}:\n{done.stdout}\n{done.stderr}"
    return done.stdout


@pytest.mark.slow
def test_wheel_installs_into_a_fresh_venv_and_runs_a_task(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "assets"))
        else:
            shutil.copy2(path, src / name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LEGGED_CMORL_ROBOTS")}
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
          str(tmp_path / "dist"), str(src)], tmp_path, env)
    (wheel,) = (tmp_path / "dist").glob("legged_cmorl-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for robot in ("quadruped", "biped"):
        for file in ("robot.toml", "scene.xml", f"{robot}.xml"):
            assert f"legged_cmorl/robots/assets/{robot}/{file}" in names
        assert f"legged_cmorl/policies/{robot}/checkpoints/latest.pt" in names
    assert {name.split("/")[0] for name in names} == {"legged_cmorl", "legged_cmorl_apps",
                                                      "legged_cmorl-0.1.0.dist-info"}
    for module in ("commands", "deploy_sim", "explorer/cli", "explorer/bench", "explorer/app"):
        assert f"legged_cmorl_apps/{module}.py" in names

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path, env)
    python = venv / "bin" / "python"
    purelib = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path,
                   env).strip()
    (Path(purelib) / "dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q",
          str(wheel)], tmp_path, env)

    work = tmp_path / "elsewhere"
    work.mkdir()
    tasks = _run([str(venv / "bin" / "legged-cmorl"), "tasks", "--json"], work, env)
    assert {t["task"] for t in json.loads(tasks)["tasks"]} == {"quadruped", "biped"}
    out = json.loads(_run([str(python), "-c", STEP], work, env).strip().splitlines()[-1])
    assert out["package"].startswith(purelib) and out["robots"] == str(Path(purelib) / "legged_cmorl" / "robots" /
                                                                       "assets")
    assert out["obs"] == [make("quadruped").obs_dim] and out["reward"] == [2] and out["cost"] == [3]
    assert out["max_episode_steps"] == 1000

    cli = str(venv / "bin" / "legged-cmorl")
    listed = " ".join(_run([cli, "--help"], work, env).split())
    assert "explore open the viser preference explorer in a browser" in listed and "play-onnx drive" in listed
    assert "--allow-origin ORIGIN" in _run([cli, "explore", "--help"], work, env)
    assert "--preference" in _run([cli, "play-onnx", "--help"], work, env)
    assert "--seconds SECONDS" in _run([cli, "bench", "explore", "--help"], work, env)

    shutil.rmtree(Path(purelib) / "legged_cmorl_apps")  # the apps missing: their commands say so, the rest works
    done = subprocess.run([cli, "explore", "--port", "0"], cwd=work, env=env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == [
        "legged-cmorl explore: error: unavailable: entry point 'explore = legged_cmorl_apps.commands:EXPLORE' "
        "(group legged_cmorl.commands) does not load: ModuleNotFoundError: No module named 'legged_cmorl_apps'"]
    assert "unavailable" in _run([cli, "--help"], work, env)
    assert {t["task"] for t in json.loads(_run([cli, "tasks", "--json"], work, env))["tasks"]} == {"quadruped",
                                                                                                  "biped"}
