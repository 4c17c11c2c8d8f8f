"""Robot specs: `load_robot(name_or_folder) -> RobotSpec`, `list_robots()`, `RobotSpecError`.

A robot is a folder `robots/<name>/` holding `robot.toml`, `scene.xml` and `<name>.xml`; adding a robot means adding
a folder (see docs/robots.md).
"""

from legged_cmorl.robots.loader import (
    HOME_KEY,
    ROBOTS_DIR,
    RobotSpecError,
    compile_model,
    list_robots,
    load_robot,
    robots_dir,
)
from legged_cmorl.robots.spec import GaitSpec, RobotSpec

__all__ = [
    "HOME_KEY",
    "ROBOTS_DIR",
    "GaitSpec",
    "RobotSpec",
    "RobotSpecError",
    "compile_model",
    "list_robots",
    "load_robot",
    "robots_dir",
]
