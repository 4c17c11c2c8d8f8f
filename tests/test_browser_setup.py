"""tests/browser_setup.py, which `make test` runs first: one line, and chromium installed wherever apt-get can.

The install path runs against a stand-in apt-get on a PATH without the real chromium (the machine's chromium stays
untouched); the stand-in "installs" a chromium that answers --version, as Debian's package would.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import browser_setup
import pytest

SCRIPT = Path(__file__).resolve().parent / "browser_setup.py"

FAKE_APT = """#!{python}
import os, sys
folder = os.path.dirname(os.path.abspath(__file__))
with open(os.path.join(folder, "calls.txt"), "a") as f:
    f.write(" ".join(sys.argv[1:]) + " frontend=" + os.environ.get("DEBIAN_FRONTEND", "") + "\\n")
if {fail!r} and sys.argv[1] == "install":
    print("E: Unable to locate package chromium", file=sys.stderr)
    sys.exit(100)
if sys.argv[1] == "install":
    exe = os.path.join(folder, "chromium")
    with open(exe, "w") as f:
        f.write("#!/bin/sh\\necho 'Chromium 1.2.3 stand-in'\\n")
    os.chmod(exe, 0o755)
"""


def _run(bin_dir: Path) -> list[str]:
    done = subprocess.run([sys.executable, str(SCRIPT)], env={**os.environ, "PATH": str(bin_dir)},
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return done.stdout.splitlines()


def _fake_apt(bin_dir: Path, fail: bool) -> None:
    bin_dir.mkdir()
    apt = bin_dir / "apt-get"
    apt.write_text(FAKE_APT.format(python=sys.executable, fail=fail))
    apt.chmod(0o755)


@pytest.mark.skipif(os.geteuid() != 0, reason="installing with apt-get needs root")
def test_installs_chromium_with_apt_get_and_says_so_in_one_line(tmp_path):
    _fake_apt(tmp_path / "bin", fail=False)
    lines = _run(tmp_path / "bin")
    assert lines == [f"browser: installed Debian's chromium with apt-get (Chromium 1.2.3 stand-in at "
                     f"{tmp_path / 'bin' / 'chromium'}) for the explorer browser tests"]
    calls = (tmp_path / "bin" / "calls.txt").read_text().splitlines()
    assert calls == ["update -qq frontend=noninteractive", "install -y -qq chromium frontend=noninteractive"]
    # Present now: the next run only names it.
    assert _run(tmp_path / "bin") == [f"browser: Chromium 1.2.3 stand-in at {tmp_path / 'bin' / 'chromium'} for "
                                      f"the explorer browser tests"]


@pytest.mark.skipif(os.geteuid() != 0, reason="installing with apt-get needs root")
def test_a_failed_install_says_the_browser_tests_will_fail(tmp_path):
    _fake_apt(tmp_path / "bin", fail=True)
    (line,) = _run(tmp_path / "bin")
    assert line.startswith("browser: chromium not found and apt-get could not install it (apt-get install -y -qq "
                           "chromium exited 100: E: Unable to locate package chromium)")
    assert line.endswith("the explorer browser tests will fail")


def test_without_apt_get_the_browser_tests_are_skipped_and_it_says_why(tmp_path):
    (tmp_path / "bin").mkdir()
    assert _run(tmp_path / "bin") == [
        "browser: chromium not found and it cannot be installed here (no apt-get on this machine): the explorer "
        "browser tests are skipped; install chromium to run them"]


def test_not_root_is_a_reason_not_to_install(monkeypatch, tmp_path):
    _fake_apt(tmp_path / "bin", fail=False)
    monkeypatch.setenv("PATH", str(tmp_path / "bin"))
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    assert browser_setup.cannot_install_reason() == "not root, and apt-get install needs root"
    monkeypatch.setattr(os, "geteuid", lambda: 0)
    assert browser_setup.cannot_install_reason() is None
    assert browser_setup.find_browser() is None
