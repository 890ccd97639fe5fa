#!/usr/bin/env python
# SPDX-License-Identifier: GPL-3.0-or-later
"""Build the extension zips, one per Python track and platform, with scipy and OpenCV wheels inside.

    python tools/build_extension.py                                   # this Python's track, linux-x64
    python tools/build_extension.py --platform all --track all --out out/dist    # all 8 zips

Each zip is built from a staged copy of the repository whose ``blender_manifest.toml`` gets, for that
zip only, ``platforms = [<platform>]``, the ``wheels`` list and the Blender version range of its track;
the source manifest stays free of them (the development install uses the virtualenv's scipy and cv2).
Blender's own ``blender_ext.py build`` (from the bpy wheel's scripts) writes the zip, applying the
manifest's ``paths_exclude_pattern``, and ``blender_ext.py validate`` checks it. The wheels are
downloaded unmodified from PyPI with ``pip download --only-binary=:all: --no-deps`` (pip checks them
against the index's hashes) and cached in ``out/wheels/<track>/<platform>/`` with their sha256 beside
them. numpy is never bundled: Blender ships it. See docs/packaging.md.

Exit codes: 0 built, 1 failed, 2 usage, 3 the wheels could not be downloaded (no network).
"""

from __future__ import annotations

import argparse
import hashlib
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = "blender_manifest.toml"
EXIT_NO_NETWORK = 3


@dataclass(frozen=True)
class Track:
    """One Python ABI of Blender: the versions it covers, the numpy they ship and the pins that fit it."""

    name: str                 # "cp311"
    python: str               # "3.11" (pip --python-version)
    blender_min: str          # manifest blender_version_min
    blender_max: str | None   # manifest blender_version_max (exclusive), None = open
    label: str                # in the zip's file name
    blender_numpy: tuple      # numpy versions the covered Blender releases ship (checked against the wheels)
    pins: tuple               # ((distribution, version), ...)
    platform_tags: tuple = ()  # ((platform, pip tags), ...) where this track differs from PLATFORMS

    def pip_platforms(self, platform: str) -> tuple:
        return dict(self.platform_tags).get(platform, PLATFORMS[platform])


# Blender 4.2-5.0 embed Python 3.11; 4.2 ships numpy 1.24.3 and 4.5/5.0 ship 1.26.4 (Blender's
# build_files/build_environment/cmake/versions.cmake). scipy >= 1.16 needs numpy >= 1.25.2, so this
# track bundles scipy 1.15.3 (numpy >= 1.23.5, < 2.5) and OpenCV 4.11.0.86 (numpy >= 1.23.5; 4.12+ needs 2.x).
# Blender 5.1+ embed Python 3.13 and numpy 2.x (2.3.4 in versions.cmake; the bpy 5.3 wheel wants >= 2.2):
# the same scipy and OpenCV as requirements.txt.
TRACKS = {
    "cp311": Track("cp311", "3.11", "4.2.0", "5.1.0", "blender4.2-5.0", ("1.24.3", "1.26.4"),
                   (("scipy", "1.15.3"), ("opencv-contrib-python-headless", "4.11.0.86"))),
    "cp313": Track("cp313", "3.13", "5.1.0", None, "blender5.1-up", ("2.2.0", "2.3.4"),
                   (("scipy", "1.17.1"), ("opencv-contrib-python-headless", "4.13.0.92")),
                   # OpenCV 4.13's Intel-Mac wheel needs macOS 14 (official Blender 5.x has no Intel-Mac build)
                   (("macos-x64", ("macosx_14_0_x86_64",)),)),
}

# Blender platform -> pip --platform tags (pip expands a macOS tag to the older macOS versions, not the
# manylinux ones). Blender 4.2+ on Linux needs glibc 2.28, so manylinux up to 2_28 is fine.
PLATFORMS = {
    "linux-x64": tuple(f"manylinux_2_{m}_x86_64" for m in range(28, 16, -1)) + ("manylinux2014_x86_64",),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_13_0_arm64",),  # OpenCV's wheels need macOS 13
    "macos-x64": ("macosx_13_0_x86_64",),
}
# (os, machine) in a wheel's platform tag -> Blender platform
_WHEEL_OS = (("manylinux", "linux"), ("musllinux", "linux"), ("linux", "linux"), ("macosx", "macos"),
             ("win", "windows"))
_WHEEL_ARCH = {"x86_64": "x64", "amd64": "x64", "arm64": "arm64", "aarch64": "arm64", "universal2": "x64+arm64"}

# What a zip must and must not contain (paths inside the zip).
REQUIRED = ("__init__.py", MANIFEST, "LICENSE", "core/__init__.py", "addon/__init__.py", "addon/common/__init__.py",
            "addon/retarget/__init__.py", "addon/capture_setup/__init__.py", "addon/cli.py", "addon/batch.py",
            "sample_rigs/mixamo_style.blend", "samples/studio_take/calibration.toml")
FORBIDDEN_PREFIXES = ("tests/", "tools/", "benchmarks/", "docs/", "out/", "build/", ".git/", ".ci/", ".venv",
                      ".pytest_cache/")
FORBIDDEN_PARTS = ("__pycache__",)


class BuildError(RuntimeError):
    """A build step failed; the message says which and why."""


class NetworkError(BuildError):
    """pip could not reach the package index."""


@dataclass
class BuildResult:
    zip_path: Path
    track: Track
    platform: str
    wheels: list = field(default_factory=list)     # wheel file names inside the zip
    manifest: dict = field(default_factory=dict)   # the zip's parsed manifest
    validated_with: list = field(default_factory=list)

    @property
    def size(self) -> int:
        return self.zip_path.stat().st_size


def current_track() -> str:
    return f"cp{sys.version_info.major}{sys.version_info.minor}"


def zip_name(manifest: dict, track: Track, platform: str) -> str:
    return f"{manifest['id']}-{manifest['version']}-{track.label}-{platform.replace('-', '_')}.zip"


def supported_blender(track: Track) -> str:
    return f"Blender {track.blender_min[:-2]} to {_previous_minor(track.blender_max)}" if track.blender_max \
        else f"Blender {track.blender_min[:-2]} and later"


def _previous_minor(version: str) -> str:
    major, minor = (int(x) for x in version.split(".")[:2])
    return f"{major - 1}.x" if minor == 0 else f"{major}.{minor - 1}"


# -- wheels ------------------------------------------------------------------------------------------

def wheel_platforms(filename: str) -> set[str]:
    """Blender platforms a wheel file is for, from its platform tag (``any`` = all)."""
    tags = filename[:-4].split("-")[-1].split(".")
    out: set[str] = set()
    for tag in tags:
        if tag == "any":
            return set(PLATFORMS)
        os_name = next((b for w, b in _WHEEL_OS if tag.startswith(w)), None)
        arch = next((a for k, a in _WHEEL_ARCH.items() if tag.endswith(k)), None)
        if os_name and arch:
            out.update(f"{os_name}-{a}" for a in arch.split("+"))
    return out


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def os_requirement(wheel_names: list) -> str:
    """The oldest OS the wheels all run on: ``macOS 13.0`` or ``glibc 2.28`` (empty for Windows)."""
    mac, glibc = [], []
    for name in wheel_names:
        tags = name[:-4].split("-")[-1].split(".")
        mac += [tuple(map(int, m.groups())) for t in tags if (m := re.match(r"macosx_(\d+)_(\d+)_", t))]
        lin = [int(m.group(1)) for t in tags if (m := re.match(r"manylinux_2_(\d+)_", t))]
        lin += [17 for t in tags if t.startswith("manylinux2014")]
        glibc += [min(lin)] if lin else []
    if mac:
        return "macOS {}.{}".format(*max(mac))
    return f"glibc 2.{max(glibc)}" if glibc else ""


def _cached(cache: Path, dist: str, version: str, log=print) -> Path | None:
    """The cached wheel, if it is still the file pip verified against the index's hash (the ``.sha256``
    written next to it at download); anything else is dropped and downloaded again."""
    stem = re.sub(r"[-_.]+", "_", dist).lower()
    hits = sorted(p for p in cache.glob("*.whl") if p.name.lower().startswith(f"{stem}-{version}-"))
    for p in hits:
        side = p.with_name(p.name + ".sha256")
        if len(hits) == 1 and side.exists() and side.read_text().split()[0] == sha256(p):
            return p
        log(f"dropping {p} from the cache (several candidates, or no/unequal .sha256)")
        p.unlink()
        side.unlink(missing_ok=True)
    return None


_NET_MARKERS = ("NewConnectionError", "Max retries exceeded", "Temporary failure in name resolution",
                "Failed to establish a new connection", "Network is unreachable", "ConnectTimeout",
                "ReadTimeoutError", "No route to host", "Name or service not known", "ProxyError")


def fetch_wheels(track: Track, platform: str, wheels_dir: Path, *, offline: bool = False, log=print) -> list:
    """The pinned wheels of ``track`` for ``platform``, from the cache or downloaded with pip (unmodified)."""
    cache = wheels_dir / track.name / platform
    cache.mkdir(parents=True, exist_ok=True)
    out = []
    for dist, version in track.pins:
        hit = _cached(cache, dist, version, log)
        if hit is None:
            if offline:
                raise BuildError(f"{dist}=={version} for {track.name}/{platform} is not in {cache} (--offline)")
            hit = _download(dist, version, track, platform, cache, log)
        out.append(hit)
    return out


def _download(dist: str, version: str, track: Track, platform: str, cache: Path, log) -> Path:
    cmd = [sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "--no-input",
           "--only-binary=:all:", "--no-deps", "--implementation", "cp", "--python-version", track.python]
    for tag in track.pip_platforms(platform):
        cmd += ["--platform", tag]
    log(f"downloading {dist}=={version} for Python {track.python} {platform}")
    with tempfile.TemporaryDirectory(prefix=".dl-", dir=cache) as tmp:  # atomic: no half file in the cache
        proc = subprocess.run(cmd + ["--dest", tmp, f"{dist}=={version}"], capture_output=True, text=True)
        text = proc.stdout + proc.stderr
        got = list(Path(tmp).glob("*.whl"))
        if proc.returncode != 0 or len(got) != 1:
            cls = NetworkError if any(m in text for m in _NET_MARKERS) else BuildError
            raise cls(f"pip download {dist}=={version} ({track.name}, {platform}) failed:\n{text.strip()[-2000:]}")
        dst = cache / got[0].name
        # pip checked the file against the hash the index publishes; remember it for later builds
        (cache / (dst.name + ".sha256")).write_text(f"{sha256(got[0])}  {dst.name}\n")
        got[0].replace(dst)
    return dst


def check_wheel(path: Path, track: Track, platform: str) -> None:
    """The wheel is for this platform and Python, its files match its RECORD, and it works with every
    numpy the track's Blender releases ship."""
    name = path.name
    if platform not in wheel_platforms(name):
        raise BuildError(f"{name} is not a {platform} wheel")
    py_tag, abi_tag = name[:-4].split("-")[-3:-1]
    if not ({track.name} & set(py_tag.split(".")) or abi_tag == "abi3"):
        raise BuildError(f"{name} is not for CPython {track.python}")
    if name.lower().startswith("numpy-"):
        raise BuildError("numpy must not be bundled: Blender ships it")
    with zipfile.ZipFile(path) as zf:
        dist_info = next(n.split("/")[0] for n in zf.namelist() if n.split("/")[0].endswith(".dist-info"))
        _check_record(zf, dist_info, name)
        metadata = zf.read(f"{dist_info}/METADATA").decode("utf-8", "replace")
    _check_numpy_requirement(metadata, track, platform, name)


def _check_record(zf: zipfile.ZipFile, dist_info: str, name: str) -> None:
    import base64
    import csv
    import io

    rows = list(csv.reader(io.StringIO(zf.read(f"{dist_info}/RECORD").decode("utf-8"))))
    listed = {r[0] for r in rows if r}
    for row in rows:
        # the payload only: some wheels on PyPI were re-tagged after RECORD was written (OpenCV 4.11's
        # macOS x86_64 WHEEL file), so *.dist-info/ is not compared
        if len(row) < 2 or not row[1] or row[0].split("/")[0].endswith(".dist-info"):
            continue
        algo, _, want = row[1].partition("=")
        h = hashlib.new(algo)
        with zf.open(row[0]) as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        if base64.urlsafe_b64encode(h.digest()).rstrip(b"=").decode() != want:
            raise BuildError(f"{name}: {row[0]} does not match its RECORD hash (modified wheel?)")
    extra = [n for n in zf.namelist() if not n.endswith("/") and n not in listed]
    if extra:
        raise BuildError(f"{name}: files not in RECORD: {extra[:5]}")


def _check_numpy_requirement(metadata: str, track: Track, platform: str, name: str) -> None:
    try:
        from pip._vendor.packaging.requirements import Requirement
        from pip._vendor.packaging.version import Version
    except ImportError:  # pragma: no cover - pip always vendors packaging
        return
    env = {"python_version": track.python, "python_full_version": track.python + ".0",
           "platform_system": {"linux": "Linux", "windows": "Windows", "macos": "Darwin"}[platform.split("-")[0]],
           "platform_machine": {"x64": "x86_64", "arm64": "arm64"}[platform.split("-")[1]],
           "sys_platform": {"linux": "linux", "windows": "win32", "macos": "darwin"}[platform.split("-")[0]],
           "implementation_name": "cpython", "platform_python_implementation": "CPython", "extra": ""}
    for line in metadata.splitlines():
        if not line.startswith("Requires-Dist:"):
            continue
        req = Requirement(line.split(":", 1)[1].strip())
        if req.name.lower() != "numpy" or (req.marker is not None and not req.marker.evaluate(env)):
            continue
        for v in track.blender_numpy:
            if not req.specifier.contains(Version(v), prereleases=True):
                raise BuildError(f"{name} requires numpy {req.specifier}, but Blender's numpy {v} "
                                 f"({supported_blender(track)}) does not satisfy it")


# -- staging and Blender's build/validate ---------------------------------------------------------------

def find_blender_ext() -> Path:
    """``bl_pkg/cli/blender_ext.py`` of the bpy module of this interpreter (found without importing bpy)."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("the bpy module is not installed for this Python; pass --blender-ext PATH "
                         "(Blender's scripts/addons_core/bl_pkg/cli/blender_ext.py)")
    for loc in spec.submodule_search_locations:
        hits = sorted(Path(loc).glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if hits:
            return hits[-1]
    raise BuildError(f"blender_ext.py not found under {list(spec.submodule_search_locations)}")


def read_source_manifest(root: Path = ROOT) -> tuple[str, dict]:
    text = (root / MANIFEST).read_text(encoding="utf-8")
    data = tomllib.loads(text)
    for key in ("wheels", "platforms", "blender_version_max"):
        if key in data:
            raise BuildError(f"{root / MANIFEST}: '{key}' is added per zip by the build; remove it from the source")
    return text, data


def built_manifest(text: str, track: Track, platform: str, wheel_names: list) -> str:
    """The source manifest with this zip's Blender range, platform and wheels (top-level keys, after
    ``blender_version_min``; everything else is kept as written)."""
    text = re.sub(r"^# No `wheels`.*\n(?:#.*\n)?", "", text, flags=re.M)  # the source's note about this
    m = re.search(r'^blender_version_min\s*=.*$', text, flags=re.M)
    first_table = re.search(r"^\s*\[", text, flags=re.M)
    if m is None or (first_table is not None and first_table.start() < m.start()):
        raise BuildError(f"{MANIFEST}: a top-level blender_version_min line is needed before the first [table]")
    lines = [f"# Generated by tools/build_extension.py: Python {track.python} track "
             f"({supported_blender(track)}), {platform}.",
             f'blender_version_min = "{track.blender_min}"']
    if track.blender_max:
        lines.append(f'blender_version_max = "{track.blender_max}"')
    lines.append(f'platforms = ["{platform}"]')
    lines.append("wheels = [")
    lines += [f'  "./wheels/{w}",' for w in wheel_names]
    lines.append("]")
    return text[:m.start()] + "\n".join(lines) + text[m.end():]


def _anchored_excludes(patterns: list) -> set:
    """Top-level names that the manifest's patterns exclude outright (``/name/`` or ``/name``): not copied."""
    return {p.strip("/") for p in patterns if p.startswith("/") and "*" not in p and p.count("/") <= 2}


def stage(stage_dir: Path, manifest_text: str, manifest: dict, wheels: list, root: Path = ROOT) -> None:
    """A copy of the repository for Blender's build: top-level dot entries and the manifest's anchored
    exclusions are skipped here (saves copying virtualenvs); Blender's build applies all the patterns."""
    if stage_dir.exists():
        shutil.rmtree(stage_dir)
    stage_dir.mkdir(parents=True)
    skip = _anchored_excludes(manifest.get("build", {}).get("paths_exclude_pattern", [])) | {MANIFEST, "wheels"}
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.blend1")
    for entry in sorted(root.iterdir()):
        if entry.name.startswith(".") or entry.name in skip:
            continue
        if entry.is_dir():
            shutil.copytree(entry, stage_dir / entry.name, ignore=ignore, symlinks=False)
        else:
            shutil.copy2(entry, stage_dir / entry.name)
    (stage_dir / "wheels").mkdir()
    for w in wheels:
        shutil.copy2(w, stage_dir / "wheels" / w.name)
    (stage_dir / MANIFEST).write_text(manifest_text, encoding="utf-8")


def _run_blender_ext(blender_ext: Path, *args) -> str:
    proc = subprocess.run([sys.executable, str(blender_ext), *map(str, args)], capture_output=True, text=True)
    text = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0 or (args[0] == "validate" and "success" not in text.lower()):
        raise BuildError(f"blender_ext.py {args[0]} failed ({blender_ext}):\n{text}")
    return text


def check_zip(zip_path: Path, platform: str, wheel_names: list) -> dict:
    """The zip holds the package at its root, the required files and the wheels, nothing excluded; returns
    its manifest."""
    with zipfile.ZipFile(zip_path) as zf:
        names = zf.namelist()
        manifest = tomllib.loads(zf.read(MANIFEST).decode("utf-8"))
    missing = [r for r in REQUIRED if r not in names]
    bad = [n for n in names if n.startswith(FORBIDDEN_PREFIXES) or any(p in n.split("/") for p in FORBIDDEN_PARTS)
           or n.endswith((".pyc", ".blend1"))]
    in_zip = sorted(n.split("/", 1)[1] for n in names if n.startswith("wheels/") and n.endswith(".whl"))
    if missing:
        raise BuildError(f"{zip_path.name} lacks {missing}")
    if bad:
        raise BuildError(f"{zip_path.name} contains excluded files: {bad[:10]}")
    if in_zip != sorted(wheel_names):
        raise BuildError(f"{zip_path.name}: wheels {in_zip}, expected {sorted(wheel_names)}")
    if manifest.get("platforms") != [platform]:
        raise BuildError(f"{zip_path.name}: platforms = {manifest.get('platforms')}, expected [{platform!r}]")
    return manifest


def build(track_name: str, platform: str, out_dir: Path, *, wheels_dir: Path | None = None,
          blender_ext: Path | None = None, validators: tuple = (), offline: bool = False,
          keep_stage: bool = False, root: Path = ROOT, log=print) -> BuildResult:
    """Build and validate one zip: ``<id>-<version>-<track label>-<platform>.zip`` in ``out_dir``."""
    track = TRACKS[track_name]
    if platform not in PLATFORMS:
        raise BuildError(f"unknown platform {platform!r}; one of {sorted(PLATFORMS)}")
    wheels_dir = Path(wheels_dir or root / "out" / "wheels")
    blender_ext = Path(blender_ext) if blender_ext else find_blender_ext()
    text, manifest = read_source_manifest(root)
    wheels = fetch_wheels(track, platform, wheels_dir, offline=offline, log=log)
    for w in wheels:
        check_wheel(w, track, platform)
    names = [w.name for w in wheels]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    zip_path = out_dir / zip_name(manifest, track, platform)
    stage_dir = out_dir / ".stage" / zip_path.stem
    try:
        stage(stage_dir, built_manifest(text, track, platform, names), manifest, wheels, root)
        if zip_path.exists():
            zip_path.unlink()
        _run_blender_ext(blender_ext, "build", "--source-dir", stage_dir, "--output-filepath", zip_path)
    finally:
        if not keep_stage:
            shutil.rmtree(stage_dir, ignore_errors=True)
            try:
                stage_dir.parent.rmdir()
            except OSError:
                pass
    result = BuildResult(zip_path, track, platform, names, check_zip(zip_path, platform, names))
    for v in (blender_ext, *validators):
        _run_blender_ext(Path(v), "validate", zip_path)
        result.validated_with.append(str(v))
    return result


# -- command line ------------------------------------------------------------------------------------

def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--platform", action="append", choices=[*PLATFORMS, "all"],
                   help="Blender platform (repeatable; default linux-x64)")
    p.add_argument("--track", action="append", choices=[*TRACKS, "all", "current"],
                   help="cp311 = Blender 4.2-5.0, cp313 = Blender 5.1+ (repeatable; default: this Python's)")
    p.add_argument("--out", type=Path, default=ROOT / "out" / "dist", help="output folder (default out/dist)")
    p.add_argument("--wheels-dir", type=Path, default=ROOT / "out" / "wheels",
                   help="wheel download cache (default out/wheels)")
    p.add_argument("--offline", action="store_true", help="use cached wheels only, never download")
    p.add_argument("--blender-ext", type=Path, help="Blender's blender_ext.py (default: the one in this "
                                                    "Python's bpy module)")
    p.add_argument("--validator", type=Path, action="append", default=[],
                   help="another blender_ext.py to validate every zip with (e.g. another Blender version's)")
    p.add_argument("--keep-stage", action="store_true", help="keep the staged source folders (debugging)")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    platforms = args.platform or ["linux-x64"]
    platforms = list(PLATFORMS) if "all" in platforms else list(dict.fromkeys(platforms))
    tracks = args.track or ["current"]
    tracks = list(TRACKS) if "all" in tracks else list(dict.fromkeys(
        current_track() if t == "current" else t for t in tracks))
    unknown = [t for t in tracks if t not in TRACKS]
    if unknown:
        print(f"error: no track for this Python ({unknown[0]}); choose --track {' or '.join(TRACKS)}",
              file=sys.stderr)
        return 2
    results = []
    try:
        for t in tracks:
            for plat in platforms:
                r = build(t, plat, args.out, wheels_dir=args.wheels_dir, blender_ext=args.blender_ext,
                          validators=tuple(args.validator), offline=args.offline, keep_stage=args.keep_stage)
                print(f"built {r.zip_path} ({r.size / 2**20:.1f} MiB), validated", flush=True)
                results.append(r)
    except NetworkError as e:
        print(f"error: could not download the wheels (no network?): {e}", file=sys.stderr)
        return EXIT_NO_NETWORK
    except BuildError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"\n{'zip':<58} {'MiB':>6}  supports")
    for r in results:
        need = os_requirement(r.wheels)
        print(f"{r.zip_path.name:<58} {r.size / 2**20:6.1f}  {supported_blender(r.track)}, {r.platform}"
              + (f" ({need}+)" if need else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
