"""The browser the explorer tests drive: Debian's chromium, found on PATH or installed where that is possible.

`make test` runs this file first (`python tests/browser_setup.py`). It prints one line: the browser the tests will
use, that it just installed one with apt-get, or why the browser tests will be skipped (no apt-get, or not root:
installing is impossible) or fail (apt-get was possible but failed). tests/test_explorer_browser.py asks the same
two functions, `find_browser()` and `cannot_install_reason()`, so the script and the tests never disagree: a
missing browser is a skip only where it cannot be installed.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

EXECUTABLES = ("chromium", "chromium-browser")
APT_PACKAGE = "chromium"


def find_browser() -> str | None:
    """The path of a chromium executable on PATH, or None."""
    for name in EXECUTABLES:
        path = shutil.which(name)
        if path:
            return path
    return None


def cannot_install_reason() -> str | None:
    """None where this process can install chromium (apt-get on PATH, running as root), else why it cannot."""
    if shutil.which("apt-get") is None:
        return "no apt-get on this machine"
    if os.geteuid() != 0:
        return "not root, and apt-get install needs root"
    return None


def install() -> str | None:
    """apt-get update + install chromium; None on success, else the last line apt-get printed."""
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for command in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", APT_PACKAGE]):
        done = subprocess.run(command, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True)
        if done.returncode != 0:
            lines = (done.stderr or done.stdout).strip().splitlines()
            return f"{' '.join(command)} exited {done.returncode}: {lines[-1] if lines else 'no output'}"
    return None


def _version(path: str) -> str:
    try:
        done = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return "version unknown"
    return done.stdout.strip() or "version unknown"


def main() -> int:
    """Print the one line; always exit 0 (the browser tests themselves pass, skip or fail)."""
    path = find_browser()
    if path is not None:
        print(f"browser: {_version(path)} at {path} for the explorer browser tests")
        return 0
    reason = cannot_install_reason()
    if reason is not None:
        print(f"browser: chromium not found and it cannot be installed here ({reason}): the explorer browser tests "
              f"are skipped; install chromium to run them")
        return 0
    failure = install()
    path = find_browser()
    if failure is None and path is not None:
        print(f"browser: installed Debian's chromium with apt-get ({_version(path)} at {path}) for the explorer "
              f"browser tests")
    else:
        why = failure or "no chromium on PATH after the install"
        print(f"browser: chromium not found and apt-get could not install it ({why}): the explorer browser tests "
              f"will fail")
    return 0


if __name__ == "__main__":
    sys.exit(main())
