"""Packaging beside pyproject.toml, for what it cannot say: two top-level folders of the repository ship under
other names. robots/ is `legged_cmorl/robots/assets/` (`legged_cmorl.robots.ROBOTS_DIR` finds it there in an
installed wheel; an editable install reads robots/ in place), and apps/ is the package `legged_cmorl_apps` (a
top-level `apps` would collide with any other distribution's), whose commands the CLI finds through the entry
points in pyproject.toml."""

from setuptools import find_packages, setup

APPS = "legged_cmorl_apps"

setup(
    packages=find_packages(include=["legged_cmorl*"]) + ["legged_cmorl.robots.assets", APPS]
    + [f"{APPS}.{name}" for name in find_packages("apps")],
    package_dir={"legged_cmorl.robots.assets": "robots", APPS: "apps"},
)
