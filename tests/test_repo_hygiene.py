# SPDX-License-Identifier: GPL-3.0-or-later
"""Guards for the test suite's own layout."""

from support import ROOT


def test_no_test_imports_from_conftest():
    """tests/ and tests/blender/ both have a conftest.py: ``from conftest import`` picks whichever pytest loaded
    first and breaks collection of the whole suite. Helpers live in support.py / blender_env.py."""
    bad = [str(p.relative_to(ROOT)) for p in (ROOT / "tests").rglob("*.py")
           if any(line.startswith(("from conftest import", "import conftest")) for line in p.read_text().splitlines())]
    assert not bad, bad


def test_test_file_names_are_unique():
    """Test folders have no __init__.py, so pytest imports test modules by base name: two files with the same name
    in tests/ and tests/blender/ break collection of the whole suite."""
    names = {}
    for p in (ROOT / "tests").rglob("test_*.py"):
        names.setdefault(p.name, []).append(str(p.relative_to(ROOT)))
    assert not {k: v for k, v in names.items() if len(v) > 1}


KEEP_UNTIL_THE_VENVS_ARE_REBUILT = ("requirements.txt",)
"""Tracked files allowed to keep the old citation for now: tools/env.sh rebuilds both shared virtualenvs when the
bytes of requirements.txt change (its hash is the venvs' stamp), so its comment changes with the next pin change."""


def _tracked_files() -> list:
    import subprocess

    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, timeout=60, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        import pytest

        pytest.skip("not a git checkout: the tracked files are unknown")
    return [ROOT / n for n in out.decode("utf-8").split("\0") if n]


def test_nothing_cites_notes_a_clone_does_not_have():
    """The Blender facts the code relies on are in docs/blender_notes.md; the team's notes outside the repository
    are not in a clone. Every tracked file (code, docs, tools, rigs, data) is read."""
    needle = ("BLENDER_" + "NOTES.md").encode()
    files = [p for p in _tracked_files() if p.relative_to(ROOT).as_posix() not in KEEP_UNTIL_THE_VENVS_ARE_REBUILT]
    assert len(files) > 100 and ROOT / "addon" / "cli.py" in files
    bad = [str(p.relative_to(ROOT)) for p in files if p.is_file() and needle in p.read_bytes()]
    assert not bad, bad


def test_doc_links_resolve():
    """Every relative link of README.md and docs/*.md points at a file of the repository."""
    import re

    bad = []
    for doc in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]:
        for target in re.findall(r"\]\(([^)#\s]+)\)", doc.read_text()):
            if "://" not in target and not (doc.parent / target).exists():
                bad.append(f"{doc.relative_to(ROOT)} -> {target}")
    assert not bad, bad
