"""The commands the apps add to `legged-cmorl`, each named by an entry point in pyproject.toml (groups
``legged_cmorl.commands`` and ``legged_cmorl.benchmarks``).

Names and help lines only: ``legged-cmorl --help`` loads this module, and a command's own module (viser, torch,
onnxruntime) is imported when the command runs. Module names follow this package's own name, so the table holds
both installed (``legged_cmorl_apps``) and imported from a checkout (``apps``).
"""

from legged_cmorl.cli.plugins import Command

EXPLORE = Command(f"{__package__}.explorer.cli", "open the viser preference explorer in a browser")
PLAY_ONNX = Command(f"{__package__}.deploy_sim",
                    "drive the MuJoCo robot from an exported policy.onnx (sim-to-sim check)")
BENCH_EXPLORE = Command(f"{__package__}.explorer.bench", "explorer live-loop and headless render rates")
