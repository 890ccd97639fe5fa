# SPDX-License-Identifier: GPL-3.0-or-later
"""Security: the product code never evaluates or unpickles input, opens no network connection, starts
processes only where listed (with a reason), and the CLI writes only where it is told to."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from support import ROOT

PRODUCT = sorted([ROOT / "__init__.py", *(ROOT / "core").rglob("*.py"), *(ROOT / "addon").rglob("*.py")])

FORBIDDEN_CALLS = {"eval", "exec", "compile", "__import__", "breakpoint"}
"""Builtins that run text as code."""
FORBIDDEN_MODULES = {"pickle", "cPickle", "dill", "marshal", "shelve", "joblib",  # deserialise objects = run code
                     "socket", "ssl", "urllib", "urllib2", "urllib3", "http", "httplib", "requests", "ftplib",
                     "smtplib", "telnetlib", "xmlrpc", "socketserver", "asyncio", "websocket", "aiohttp",  # network
                     "subprocess", "multiprocessing", "pty"}                                              # processes
FORBIDDEN_ATTRS = {("os", "system"), ("os", "popen"), ("os", "execv"), ("os", "execvp"), ("os", "spawnv"),
                   ("os", "startfile")}

ALLOWED = {
    ("addon/cli.py", "import subprocess"):
        "the headless batch runs one Blender process per take (issue 5, Scale: use all local cores); the command "
        "is an argument list built from the user's own command line (never a shell string, shell=False)",
}
"""Every exception to the rules above: (file, finding) -> why it is safe. A stale entry fails the test too."""


def _rel(p: Path) -> str:
    return p.relative_to(ROOT).as_posix()


def findings(path: Path) -> list[str]:
    """What the rules forbid in one source file, as short texts (``"import pickle"``, ``"call eval"``, ...)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [f"import {a.name.split('.')[0]}" for a in node.names if a.name.split(".")[0] in FORBIDDEN_MODULES]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.split(".")[0] in FORBIDDEN_MODULES:
                out.append(f"import {node.module.split('.')[0]}")
        elif isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name) and f.id in FORBIDDEN_CALLS:
                out.append(f"call {f.id}")
            if isinstance(f, ast.Attribute):
                base = f.value.id if isinstance(f.value, ast.Name) else None
                if (base, f.attr) in FORBIDDEN_ATTRS:
                    out.append(f"call {base}.{f.attr}")
                if f.attr in ("load", "load_all", "unsafe_load", "full_load") and base == "yaml":
                    safe = any(k.arg == "Loader" and "Safe" in ast.unparse(k.value) for k in node.keywords) or any(
                        "Safe" in ast.unparse(a) for a in node.args[1:])
                    if not safe or f.attr in ("unsafe_load", "full_load"):
                        out.append(f"call yaml.{f.attr} without SafeLoader")
                if f.attr == "load" and base in ("np", "numpy") and any(
                        k.arg == "allow_pickle" and not (isinstance(k.value, ast.Constant) and k.value.value is False)
                        for k in node.keywords):
                    out.append("call np.load with allow_pickle")
            for k in node.keywords:
                if k.arg == "shell" and not (isinstance(k.value, ast.Constant) and k.value.value is False):
                    out.append("call with shell=True")
    return out


def test_scanner_finds_what_it_must(tmp_path):
    """The scanner itself: every forbidden form is found, harmless look-alikes are not."""
    bad = tmp_path / "bad.py"
    bad.write_text("import pickle\nfrom urllib.request import urlopen\nimport http.client\nimport socket as s\n"
                   "eval('1')\nexec('x=1')\nimport os\nos.system('ls')\nimport yaml\nyaml.load(t)\n"
                   "yaml.load(t, Loader=yaml.SafeLoader)\nimport numpy as np\nnp.load(f, allow_pickle=True)\n"
                   "import subprocess\nsubprocess.run('ls', shell=True)\n__import__('os')\n")
    got = findings(bad)
    assert got.count("call yaml.load without SafeLoader") == 1
    for want in ("import pickle", "import urllib", "import http", "import socket", "call eval", "call exec",
                 "call os.system", "call np.load with allow_pickle", "import subprocess", "call with shell=True",
                 "call __import__"):
        assert want in got, want
    ok = tmp_path / "ok.py"
    ok.write_text("REJECT = {'socket', 'pickle'}\n# eval(x)\nx = 'exec(1)'\ndef evaluate(a): return a\n"
                  "evaluate(1)\nimport json\njson.loads('1')\nnp.load(f)\n")
    assert findings(ok) == []


def test_product_code_has_no_eval_pickle_network_or_processes():
    assert len(PRODUCT) > 30, "the scan must see the product code"
    found = {(_rel(p), f) for p in PRODUCT for f in findings(p)}
    unexpected = sorted(found - set(ALLOWED))
    assert not unexpected, "forbidden in product code (add a reasoned ALLOWED entry only if it is safe): " + \
        "; ".join(f"{p}: {f}" for p, f in unexpected)
    stale = sorted(set(ALLOWED) - found)
    assert not stale, f"ALLOWED entries no longer needed: {stale}"


def test_text_grep_agrees():
    """A plain grep for the same words (comments and strings included), so nothing hides from the AST walk in
    unusual syntax; hits must be the allowed ones or words inside strings/comments this test lists."""
    pattern = re.compile(r"\b(eval|exec)\s*\(|\bpickle\b|\bmarshal\b|yaml\.load|^\s*(import|from)\s+"
                         r"(socket|urllib|http|requests|subprocess)\b", re.M)
    harmless = {("addon/retarget/bonemap.py", "socket")}  # "socket" is a bone-name word there, not a module
    hits = set()
    for p in PRODUCT:
        for m in pattern.finditer(p.read_text(encoding="utf-8")):
            hits.add((_rel(p), m.group(0).strip()))
    allowed_files = {f for f, _ in ALLOWED}
    bad = sorted(h for h in hits if h[0] not in allowed_files and h not in harmless)
    assert not bad, bad


# ---------------------------------------------------------------------------------------------- where the CLI writes
SKIP_DIRS = {".git", ".venv", ".venv313", "__pycache__", ".pytest_cache"}


def tree(root: Path) -> dict:
    """path -> (size, mtime_ns) of every file under root (virtualenvs, .git and bytecode caches left out)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS]
        for f in filenames:
            p = Path(dirpath) / f
            try:
                st = p.stat()
            except OSError:
                continue
            out[p] = (st.st_size, st.st_mtime_ns)
    return out


def _cli(args, cwd: Path, home: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"), XDG_CONFIG_HOME=str(home / ".config"),
               PYTHONPATH=str(ROOT), PYTHONDONTWRITEBYTECODE="1")
    return subprocess.run([sys.executable, "-m", "core", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


def test_cli_writes_only_where_asked(tmp_path):
    from core.data import Tracks3D
    from core.formats import write_tracks3d_csv
    from core.sample import make_motion

    inputs, cwd, home, out = (tmp_path / d for d in ("in", "cwd", "home", "out"))
    for d in (inputs, cwd, home):
        d.mkdir()
    t3 = make_motion(1.0, 30.0, 4)
    write_tracks3d_csv(Tracks3D(t3.frames, np.round(t3.points, 5), 30.0), inputs / "take.csv")
    (inputs / "take.csv").chmod(0o444)
    repo0, in0 = tree(ROOT), tree(inputs)

    r = _cli(["solve", "--tracks3d", str(inputs / "take.csv"), "--out", str(out / "deep" / "MOTION.json"),
              "--bvh", str(out / "take.bvh"), "--quiet"], cwd, home)
    assert r.returncode == 0, r.stderr
    r = _cli(["body", "--height", "1.8", "--out", str(out / "body.json")], cwd, home)
    assert r.returncode == 0, r.stderr
    r = _cli(["solve", "--tracks3d", str(inputs / "nope.csv"), "--out", str(out / "never.json")], cwd, home)
    assert r.returncode == 2 and "nope.csv" in r.stderr

    written = sorted(p.relative_to(out).as_posix() for p in tree(out))
    assert written == ["body.json", "deep/MOTION.json", "take.bvh"]
    assert list(cwd.iterdir()) == [], "nothing in the working directory"
    assert sorted(p.name for p in home.rglob("*")) == [], "nothing in the home folder (no caches, no config)"
    assert tree(inputs) == in0, "the inputs are not touched"
    repo1 = tree(ROOT)
    new = sorted(str(p.relative_to(ROOT)) for p in set(repo1) - set(repo0))
    changed = sorted(str(p.relative_to(ROOT)) for p in set(repo0) & set(repo1) if repo0[p] != repo1[p])
    assert not new and not changed, f"the CLI wrote into the repository: new {new}, changed {changed}"


def test_motion_json_is_data_only(tmp_path):
    """MOTION.json is read with json (no object hooks): a file asking for code is only data, or refused."""
    from core.errors import FormatError
    from core.motion import load_motion

    p = tmp_path / "MOTION.json"
    p.write_text('{"format": "effector_retarget.motion", "__reduce__": "os.system", "frame_count": "__import__(\'os\')"}')
    with pytest.raises(FormatError, match="frame_count: expected a whole number"):
        load_motion(p)
