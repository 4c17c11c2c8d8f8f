"""Packaging beside pyproject.toml, for one thing it cannot say: the repository's top-level robots/ folder ships inside
the package as `legged_cmorl/robots/assets/` (`legged_cmorl.robots.ROBOTS_DIR` finds it there in an installed wheel;
an editable install reads robots/ in place)."""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["legged_cmorl*", "apps*"]) + ["legged_cmorl.robots.assets"],
    package_dir={"legged_cmorl.robots.assets": "robots"},
)
