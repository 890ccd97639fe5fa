# SPDX-License-Identifier: GPL-3.0-or-later
"""The extension zip, as users get it: built by tools/build_extension.py for this Python's track (linux-x64),
checked by Blender's own validator, installed with ``extensions.package_install_files`` into a fresh
user-resources folder (in a subprocess: bpy reads BLENDER_USER_RESOURCES once, at first import), enabled,
and the sample retarget run from the INSTALLED copy with the bundled scipy/OpenCV wheels.

The only network use is the two wheel downloads (cached in out/wheels); without network the install tests skip.
Run as a script (``python test_package.py --probe ZIP OUT``) this file is that subprocess.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BUILD_SCRIPT = ROOT / "tools" / "build_extension.py"
EXT_ID = "effector_retarget"
EXT_MODULE = f"bl_ext.user_default.{EXT_ID}"


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


# ---------------------------------------------------------------------------------------------------
# The subprocess: a Blender whose Python has numpy but not scipy/cv2, like a real Blender.
# ---------------------------------------------------------------------------------------------------

class _OnlyInstalledWheels:
    """Meta-path finder: ``scipy`` and ``cv2`` are importable only from the user-resources folder, where
    Blender puts the extension's wheels (the virtualenv's copies are hidden)."""

    def __init__(self, res: str):
        self.res = res

    def find_spec(self, name, path=None, target=None):
        if name not in ("scipy", "cv2"):
            return None
        import importlib.machinery

        spec = importlib.machinery.PathFinder.find_spec(name, [p for p in sys.path if p.startswith(self.res)])
        if spec is None:
            raise ModuleNotFoundError(f"No module named {name!r} (only the extension's wheels may provide it)",
                                      name=name)
        return spec


def _action_fcurves(action):
    if getattr(action, "layers", None) is not None and len(action.layers):  # slotted actions (4.4+)
        for layer in action.layers:
            for strip in layer.strips:
                for bag in strip.channelbags:
                    yield from bag.fcurves
    else:
        yield from action.fcurves


def probe(zip_path: str, out_dir: str) -> dict:
    """Install, enable, retarget the sample from the installed copy, disable; return what was seen."""
    res = os.environ["BLENDER_USER_RESOURCES"]
    sys.meta_path.insert(0, _OnlyInstalledWheels(res))
    import bpy
    import addon_utils

    seen: dict = {"res": res}
    try:
        import scipy  # noqa: F401
        seen["scipy_before_install"] = True
    except ModuleNotFoundError:
        seen["scipy_before_install"] = False
    bpy.ops.wm.read_homefile(use_empty=True)
    seen["install"] = sorted(bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True))
    seen["enabled"] = list(addon_utils.check(EXT_MODULE))
    pkg = sys.modules[EXT_MODULE]
    inst = Path(pkg.__file__).parent
    seen["package_file"] = pkg.__file__
    seen["installed_dir"] = str(inst)

    import cv2
    import numpy
    import scipy

    seen["scipy"] = [scipy.__version__, scipy.__file__]
    seen["cv2"] = [cv2.__version__, cv2.__file__]
    seen["numpy"] = [numpy.__version__, numpy.__file__]

    cli = __import__(f"{EXT_MODULE}.addon.cli", fromlist=["main"])
    take = inst / "samples" / "studio_take"
    report = Path(out_dir) / "report.json"
    seen["rc"] = cli.main(["retarget", "--rig", str(inst / "sample_rigs" / "mixamo_style.blend"),
                           "--take", str(take / "calibration.toml"), str(take / "tracks2d.csv"),
                           "--take-name", "studio_take", "--out-dir", out_dir, "--report", str(report)])
    seen["report"] = json.loads(report.read_text(encoding="utf-8"))
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    action = arm.animation_data.action
    seen["action"] = action.name
    seen["keys_in_action"] = sum(len(fc.keyframe_points) for fc in _action_fcurves(action))
    scene = bpy.context.scene
    hand = seen["report"]["results"][0]["mapping"]["LeftHand"]

    def hand_at(frame):
        scene.frame_set(frame)
        return list(arm.matrix_world @ arm.pose.bones[hand].head)

    lo, hi = seen["report"]["results"][0]["frame_range"]
    seen["hand_path"] = [hand_at(f) for f in range(lo, hi + 1, 20)]
    # every module of the extension that ran is a file of the installed copy
    seen["ext_module_files"] = sorted({m.__file__ for n, m in sys.modules.items()
                                       if n.startswith(EXT_MODULE) and getattr(m, "__file__", None)})
    seen["repo_module_files"] = sorted({m.__file__ for m in list(sys.modules.values())
                                        if str(getattr(m, "__file__", None) or "").startswith(
                                            (str(ROOT / "core"), str(ROOT / "addon"), str(ROOT / "__init__.py")))})
    addon_utils.disable(EXT_MODULE, default_set=True)
    seen["enabled_after_disable"] = list(addon_utils.check(EXT_MODULE))
    return seen


if __name__ == "__main__" and sys.argv[1:2] == ["--probe"]:
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
    _result = probe(sys.argv[2], sys.argv[3])
    Path(sys.argv[3], "probe.json").write_text(json.dumps(_result), encoding="utf-8")
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # bpy can hang or crash at interpreter exit (docs/blender_notes.md)


# ---------------------------------------------------------------------------------------------------
# The tests
# ---------------------------------------------------------------------------------------------------

import pytest  # noqa: E402

builder = _load("er_build_extension", BUILD_SCRIPT)
TRACK = builder.current_track()
SOURCE_TEXT = (ROOT / "blender_manifest.toml").read_text(encoding="utf-8")
SOURCE = tomllib.loads(SOURCE_TEXT)


@pytest.fixture(scope="module")
def blender_ext():
    """Blender's own extension tool (bl_pkg/cli/blender_ext.py of this Python's bpy), as a module."""
    try:
        path = builder.find_blender_ext()
    except builder.BuildError as e:
        pytest.skip(str(e))
    mod = _load("er_blender_ext", path)
    mod.er_tool_path = str(path)
    return mod


@pytest.fixture(scope="module")
def linux_zip(tmp_path_factory):
    """The linux-x64 zip of this Python's track, built by the script as a user runs it."""
    if TRACK not in builder.TRACKS:
        pytest.skip(f"no extension track for Python {TRACK}")
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run([sys.executable, str(BUILD_SCRIPT), "--platform", "linux-x64", "--track", TRACK,
                           "--out", str(out)], capture_output=True, text=True, timeout=900)
    if proc.returncode == builder.EXIT_NO_NETWORK:
        pytest.skip("the scipy/OpenCV wheels could not be downloaded from PyPI (no network): "
                    + proc.stderr.strip().splitlines()[0])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    zips = sorted(out.glob("*.zip"))
    assert [z.name for z in zips] == [builder.zip_name(SOURCE, builder.TRACKS[TRACK], "linux-x64")]
    assert "MiB" in proc.stdout and "linux-x64" in proc.stdout
    return zips[0]


# -- without network: the script's rules against Blender's own code ---------------------------------

def test_source_manifest_declares_no_wheels_and_tracks_cover_4_2_onwards():
    for key in ("wheels", "platforms", "blender_version_max"):
        assert key not in SOURCE
    t311, t313 = builder.TRACKS["cp311"], builder.TRACKS["cp313"]
    assert t311.blender_min == SOURCE["blender_version_min"] == "4.2.0"
    assert t311.blender_max == t313.blender_min == "5.1.0"  # max is exclusive: 4.2-5.0, then 5.1+
    assert t313.blender_max is None
    assert builder.supported_blender(t311) == "Blender 4.2 to 5.0"
    assert builder.supported_blender(t313) == "Blender 5.1 and later"
    # the 5.1+ track bundles exactly what requirements.txt pins for Python 3.13
    req = (ROOT / "requirements.txt").read_text(encoding="utf-8")
    for dist, version in t313.pins:
        assert f'{dist}=={version} ; python_version == "3.13"' in req
    assert all(dist != "numpy" for t in builder.TRACKS.values() for dist, _ in t.pins)


WHEEL_NAMES = [
    "scipy-1.15.3-cp311-cp311-manylinux_2_17_x86_64.manylinux2014_x86_64.whl",
    "scipy-1.17.1-cp313-cp313-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl",
    "scipy-1.15.3-cp311-cp311-win_amd64.whl",
    "scipy-1.15.3-cp311-cp311-macosx_12_0_arm64.whl",
    "scipy-1.15.3-cp311-cp311-macosx_10_13_x86_64.whl",
    "opencv_contrib_python_headless-4.11.0.86-cp37-abi3-macosx_13_0_arm64.whl",
    "pillow-10.3.0-cp311-cp311-macosx_10_10_universal2.whl",
    "jsmin-3.0.1-py3-none-any.whl",
]


@pytest.mark.parametrize("name", WHEEL_NAMES)
def test_wheel_platforms_agree_with_blender(blender_ext, name):
    tag = name[:-4].split("-")[-1]
    want = set(builder.PLATFORMS) if tag == "any" else set(blender_ext.blender_platforms_from_wheel_platform(tag))
    if "universal2" in tag:
        want &= {"macos-x64", "macos-arm64"}
    assert builder.wheel_platforms(name) == want


@pytest.mark.parametrize("track", sorted(builder.TRACKS))
@pytest.mark.parametrize("platform", sorted(builder.PLATFORMS))
def test_built_manifest_passes_blenders_validation(blender_ext, track, platform):
    t = builder.TRACKS[track]
    tag = builder.PLATFORMS[platform][0]
    wheels = [f"{d.replace('-', '_')}-{v}-{track}-{track}-{tag}.whl" for d, v in t.pins]
    text = builder.built_manifest(SOURCE_TEXT, t, platform, wheels)
    data = tomllib.loads(text)
    got = blender_ext.pkg_manifest_from_dict_and_validate_all_errros(data, from_repo=False, strict=True)
    assert not isinstance(got, list), got
    assert data["platforms"] == [platform]
    assert data["wheels"] == [f"./wheels/{w}" for w in wheels]
    assert data["blender_version_min"] == t.blender_min
    assert data.get("blender_version_max") == t.blender_max
    for key, value in SOURCE.items():  # everything else as written in the source
        if key != "blender_version_min":
            assert data[key] == value, key
    assert "No `wheels`" not in text


@pytest.mark.parametrize("track, line, ok", [
    ("cp311", "Requires-Dist: numpy<2.5,>=1.23.5", True),           # scipy 1.15.3
    ("cp311", "Requires-Dist: numpy<2.7,>=1.26.4", False),          # scipy 1.17.1: not Blender 4.2's 1.24.3
    ("cp311", 'Requires-Dist: numpy>=2; python_version >= "3.9"', False),  # OpenCV 4.12+
    ("cp311", 'Requires-Dist: numpy>=2; python_version >= "3.13"', True),  # marker for the TARGET Python
    ("cp313", 'Requires-Dist: numpy>=2; python_version >= "3.9"', True),
    ("cp313", "Requires-Dist: numpy<2.0", False),
    ("cp313", 'Requires-Dist: numpy<2; extra == "old"', True),
])
def test_numpy_requirement_checked_against_blenders_numpy(track, line, ok):
    check = builder._check_numpy_requirement
    if ok:
        check(line + "\n", builder.TRACKS[track], "linux-x64", "x.whl")
    else:
        with pytest.raises(builder.BuildError, match=r"requires numpy .* Blender's numpy \d"):
            check(line + "\n", builder.TRACKS[track], "linux-x64", "x.whl")


# -- the built zip -------------------------------------------------------------------------------------

def test_zip_contents_and_manifest(linux_zip):
    track = builder.TRACKS[TRACK]
    with zipfile.ZipFile(linux_zip) as zf:
        names = set(zf.namelist())
        manifest = tomllib.loads(zf.read("blender_manifest.toml").decode("utf-8"))
        licence = zf.read("LICENSE").decode("utf-8")
    for top in ("tests/", "tools/", "benchmarks/", "docs/", "out/", ".git/", ".venv", "requirements.txt"):
        assert not [n for n in names if n.startswith(top)], top
    assert not [n for n in names if "__pycache__" in n or n.endswith((".pyc", ".blend1", ".zip"))]
    # all the code, the sample rigs and the sample take are there
    for package in ("core", "addon"):
        py = {p.relative_to(ROOT).as_posix() for p in (ROOT / package).rglob("*.py") if "__pycache__" not in p.parts}
        assert py and py <= names, sorted(py - names)
    for p in [*(ROOT / "sample_rigs").glob("*.blend"), *(ROOT / "samples" / "studio_take").iterdir()]:
        assert p.relative_to(ROOT).as_posix() in names
    assert "GNU GENERAL PUBLIC LICENSE" in licence and "Version 3, 29 June 2007" in licence
    wheels = sorted(n for n in names if n.startswith("wheels/"))
    assert len(wheels) == 2 and not [w for w in wheels if "numpy" in w.lower()]
    pins = dict(track.pins)
    assert wheels[0].startswith(f"wheels/opencv_contrib_python_headless-{pins['opencv-contrib-python-headless']}-")
    assert wheels[1].startswith(f"wheels/scipy-{pins['scipy']}-{TRACK}-{TRACK}-manylinux")
    assert sorted(manifest["wheels"]) == sorted(f"./{w}" for w in wheels)
    assert manifest["platforms"] == ["linux-x64"]
    assert manifest["blender_version_min"] == track.blender_min
    assert manifest.get("blender_version_max") == track.blender_max
    for key in ("id", "version", "name", "tags", "permissions", "license", "build"):
        assert manifest[key] == SOURCE[key], key


def test_wheels_are_the_downloads_unmodified(linux_zip, blender_ext):
    cache = ROOT / "out" / "wheels" / TRACK / "linux-x64"
    with zipfile.ZipFile(linux_zip) as zf:
        for name in [n for n in zf.namelist() if n.startswith("wheels/")]:
            inner = hashlib.sha256(zf.read(name)).hexdigest()
            cached = cache / name.split("/", 1)[1]
            assert inner == hashlib.sha256(cached.read_bytes()).hexdigest(), name
            tag = name[:-4].split("-")[-1]
            assert "linux-x64" in blender_ext.blender_platforms_from_wheel_platform(tag)
    # the build's own integrity check (RECORD hashes, numpy requirement) holds for what was cached
    for w in cache.glob("*.whl"):
        builder.check_wheel(w, builder.TRACKS[TRACK], "linux-x64")


def test_blenders_validator_accepts_the_zip_and_rejects_a_broken_one(linux_zip, blender_ext, tmp_path):
    tool = blender_ext.er_tool_path

    def validate(path):
        return subprocess.run([sys.executable, tool, "validate", str(path)], capture_output=True, text=True)

    ok = validate(linux_zip)
    assert ok.returncode == 0 and "Success" in ok.stdout, ok.stdout + ok.stderr
    broken = tmp_path / "broken.zip"
    with zipfile.ZipFile(linux_zip) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "blender_manifest.toml":
                data = data.replace(b'platforms = ["linux-x64"]', b"platforms = []")
            if not item.filename.startswith("wheels/"):
                dst.writestr(item, data)
    bad = validate(broken)
    assert bad.returncode != 0 and "platforms" in (bad.stdout + bad.stderr)


def test_install_enable_and_retarget_from_the_installed_copy(linux_zip, tmp_path):
    res, out = tmp_path / "user_resources", tmp_path / "out"
    res.mkdir()
    out.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "BLENDER_USER_RESOURCES")}
    env.update(BLENDER_USER_RESOURCES=str(res), PYTHONDONTWRITEBYTECODE="1")
    proc = subprocess.run([sys.executable, __file__, "--probe", str(linux_zip), str(out)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    probe_file = out / "probe.json"
    assert proc.returncode == 0 and probe_file.exists(), proc.stdout[-3000:] + proc.stderr[-3000:]
    seen = json.loads(probe_file.read_text(encoding="utf-8"))
    inst = Path(seen["installed_dir"])
    local = res / "extensions" / ".local"

    assert seen["scipy_before_install"] is False  # scipy is not part of "Blender"
    assert seen["install"] == ["FINISHED"]
    assert seen["enabled"] == [True, True]
    assert inst == res / "extensions" / "user_default" / EXT_ID and inst.is_dir()
    assert Path(seen["package_file"]) == inst / "__init__.py"
    assert not inst.resolve().is_relative_to(ROOT) and not inst.is_symlink()
    # scipy and OpenCV come from the zip's wheels, numpy from "Blender"
    pins = dict(builder.TRACKS[TRACK].pins)
    assert seen["scipy"][0] == pins["scipy"] and Path(seen["scipy"][1]).is_relative_to(local)
    assert seen["cv2"][0] == pins["opencv-contrib-python-headless"].rsplit(".", 1)[0]
    assert Path(seen["cv2"][1]).is_relative_to(local)
    assert not Path(seen["numpy"][1]).is_relative_to(res)
    # the code that ran is the installed copy, never the repository's
    files = [Path(f) for f in seen["ext_module_files"]]
    assert any(f.name == "pipeline.py" for f in files) and any(f.name == "keyframes.py" for f in files)
    assert all(f.is_relative_to(inst) for f in files), [f for f in files if not f.is_relative_to(inst)]
    assert seen["repo_module_files"] == []
    # the sample retarget wrote keys that move the rig
    assert seen["rc"] == 0
    (entry,) = seen["report"]["results"]
    assert entry["ok"] and entry["frames"] == 480 and entry["action"] == seen["action"] == "studio_take"
    assert entry["keys_written"] > 0 and seen["keys_in_action"] == entry["keys_written"]
    assert Path(entry["output"]).is_file() and Path(entry["output"]).is_relative_to(out)
    path = [tuple(p) for p in seen["hand_path"]]
    span = max(max(c) - min(c) for c in zip(*path))
    assert len(path) >= 20 and span > 0.05, path  # the hand travels (metres, world space)
    assert seen["enabled_after_disable"] == [False, False]
