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


def test_nothing_cites_notes_a_clone_does_not_have():
    """The Blender facts the code relies on are in docs/blender_notes.md; the team's notes outside the repository
    are not in a clone. (addon/ and tests/blender/ are the add-on branch's to mend: issue 8.)"""
    needle = "BLENDER_" + "NOTES.md"
    files = [ROOT / "README.md", *(ROOT / "core").rglob("*.py"), *(ROOT / "docs").rglob("*.md"),
             *(ROOT / "tools").rglob("*"), *(ROOT / "benchmarks").rglob("*.*"),
             *(p for p in (ROOT / "tests").rglob("*.py") if "blender" not in p.relative_to(ROOT / "tests").parts)]
    bad = [str(p.relative_to(ROOT)) for p in files if p.is_file() and needle in p.read_text(errors="replace")]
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
