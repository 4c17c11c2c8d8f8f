"""The documentation is part of the product: its Python quick start runs, its links resolve, and no tracked file
points outside the repository.

- The README's "Quick start: Python" block is executed as written (the shipped policy, a handful of envs and steps).
- Every relative link and image in README.md and docs/*.md names a file that exists, and a `#anchor` names a
  heading of that file (GitHub's heading ids).
- No file tracked by git names a path of the machine it was written on or a file outside the repository.
"""

from __future__ import annotations

import contextlib
import io
import re
import subprocess
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOC_FILES = [README, *sorted((ROOT / "docs").glob("*.md"))]

# --------------------------------------------------------------------------------------------------------------------
# Markdown helpers
# --------------------------------------------------------------------------------------------------------------------
FENCE = re.compile(r"^(```|~~~)")
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(([^()\s]+)(?:\s+\"[^\"]*\")?\)")
INLINE_CODE = re.compile(r"`[^`\n]*`")


def prose_lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) outside fenced code blocks, with inline code spans blanked out."""
    out, fenced = [], False
    for number, line in enumerate(text.splitlines(), start=1):
        if FENCE.match(line.strip()):
            fenced = not fenced
            continue
        if not fenced:
            out.append((number, INLINE_CODE.sub("``", line)))
    return out


def heading_ids(path: Path) -> set[str]:
    """The ids GitHub gives the headings of a Markdown file: the heading as written (a link's text, inline code's
    text), lower case, everything but letters, digits, `_`, `-` and spaces dropped, spaces to hyphens; a repeated id
    gets `-1`, `-2`, ..."""
    seen: Counter[str] = Counter()
    ids, fenced = set(), False
    for line in path.read_text(encoding="utf-8").splitlines():
        if FENCE.match(line.strip()):
            fenced = not fenced
            continue
        match = None if fenced else re.match(r"^(#{1,6})\s+(.*?)\s*#*\s*$", line)
        if not match:
            continue
        text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", match.group(2))
        slug = re.sub(r"[^\w\- ]", "", text.lower()).replace(" ", "-")
        ids.add(slug if seen[slug] == 0 else f"{slug}-{seen[slug]}")
        seen[slug] += 1
    return ids


def links(path: Path) -> list[tuple[int, str]]:
    """(line number, target) of every Markdown link and image outside code."""
    return [(number, m.group(1)) for number, line in prose_lines(path.read_text(encoding="utf-8"))
            for m in LINK.finditer(line)]


def python_quick_start() -> str:
    """The first ```python block under the README's "Quick start: Python" heading."""
    text = README.read_text(encoding="utf-8")
    section = re.search(r"^## Quick start: Python\s*$(.*?)(?=^## )", text, re.S | re.M)
    assert section, "README.md: no '## Quick start: Python' section"
    block = re.search(r"^```python\n(.*?)^```", section.group(1), re.S | re.M)
    assert block, "README.md: the Python quick start has no ```python block"
    return block.group(1)


# --------------------------------------------------------------------------------------------------------------------
# (a) the README's Python quick start runs
# --------------------------------------------------------------------------------------------------------------------
def test_readme_python_quick_start_runs():
    code = python_quick_start()
    namespace: dict = {"__name__": "__readme__"}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md (Quick start: Python)", "exec"), namespace)
    env, objectives, costs = namespace["env"], namespace["objectives"], namespace["costs"]
    assert objectives.shape == (env.num_envs, env.num_objectives) and np.all(np.isfinite(objectives))
    assert costs.shape == (env.num_envs, env.num_constraints) and np.all(np.isfinite(costs))
    assert "velocity_tracking" in out.getvalue()  # it prints what it promises


# --------------------------------------------------------------------------------------------------------------------
# (b) relative links resolve
# --------------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("doc", DOC_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_point_to_existing_files_and_headings(doc):
    broken = []
    for number, target in links(doc):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:, ...
            continue
        file_part, _, anchor = target.partition("#")
        where = (doc.parent / file_part).resolve() if file_part else doc
        if not where.exists():
            broken.append(f"{doc.relative_to(ROOT)}:{number}: {target} (no such file)")
            continue
        if not str(where).startswith(str(ROOT)):
            broken.append(f"{doc.relative_to(ROOT)}:{number}: {target} (outside the repository)")
            continue
        if anchor and where.suffix == ".md" and anchor not in heading_ids(where):
            broken.append(f"{doc.relative_to(ROOT)}:{number}: {target} (no heading #{anchor} in {where.name})")
    assert not broken, "broken links:\n" + "\n".join(broken)


@pytest.mark.parametrize("doc", DOC_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_docs_hold_no_control_characters(doc):
    """A tab or form feed in a doc is a formula mangled by an escape ("\\theta" written as a tab + "heta")."""
    bad = [(number, line) for number, line in enumerate(doc.read_text().split("\n"), 1)  # splitlines eats \f
           if any(ord(c) < 32 for c in line)]
    assert not bad, f"{doc.relative_to(ROOT)}: control characters on lines {[n for n, _ in bad]}"


def test_link_checker_finds_links_and_headings():
    """The checker itself: it sees the README's links and this repository's headings (guards against a regex that
    silently matches nothing)."""
    targets = [t for _, t in links(README)]
    assert "docs/results.md" in targets and any(t.endswith("front.png") for t in targets)
    assert "speed" in heading_ids(ROOT / "docs" / "results.md")
    assert "comoga-the-update" in heading_ids(ROOT / "docs" / "training.md")


# --------------------------------------------------------------------------------------------------------------------
# (c) nothing tracked names a path outside the repository
# --------------------------------------------------------------------------------------------------------------------
# Built from pieces so that this file does not match itself.
FORBIDDEN = ("/" + "work/", "/" + "home/", ".." + "/shared", "COMOGA" + ".md", "TASKS" + ".md",
             "ARCHITECTURE" + ".md")



def tracked_files() -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout (git ls-files failed)")
    return [name for name in out.decode().split("\0") if name]


def offences() -> set[tuple[str, str]]:
    """(path, forbidden string) for every tracked file, this one aside, that contains the string (bytes, so binary
    files such as checkpoints are scanned too)."""
    this = Path(__file__).resolve().relative_to(ROOT).as_posix()
    found = set()
    for name in tracked_files():
        path = ROOT / name
        if name == this or not path.is_file():
            continue
        data = path.read_bytes()
        found |= {(name, s) for s in FORBIDDEN if s.encode() in data}
    return found


def test_no_tracked_file_names_a_path_outside_the_repository():
    new = sorted(offences())
    assert not new, "tracked files naming a machine path or a file outside the repository:\n" + "\n".join(
        f"{path}: {s!r}" for path, s in new)


def test_no_doc_names_a_known_offender_pattern():
    """README.md and docs/ are held to the rule without exceptions."""
    docs = {p.relative_to(ROOT).as_posix() for p in DOC_FILES}
    assert not {o for o in offences() if o[0] in docs}
