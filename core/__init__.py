# SPDX-License-Identifier: GPL-3.0-or-later
"""Effector Retarget core: from a calibrated capture of five end effectors to 15 joint channels (bpy-free).

The API (``help(core)``; each name is imported on first use, so ``import core`` costs only the names and errors):

Read a capture
    ``load_capture(calibration=None, tracks2d=None, tracks3d=None, *, bodyparts=None) -> Capture``
    ``read_calibration(path) -> list[Camera]``, ``read_tracks2d(source, cameras=None, **options) -> Tracks2D``,
    ``read_tracks3d(path) -> Tracks3D``, ``discover_take(folder) -> TakeFiles`` (every format: core.formats.registry)
Solve it
    ``solve(capture, body, options=None, progress=None) -> Motion``; ``SolveOptions`` (every option, with its
    ``OptionSpec``: ``SolveOptions.specs()``, ``SolveOptions.from_mapping(values)``); ``JointLimits``
The character
    ``Body``, ``default_body(height)``, ``load_body(path)``, ``save_body(body, path)``
The result
    ``Motion`` (``.save(path)``), ``load_motion(path)``
Names and errors
    ``EFFECTORS``, ``CHANNELS``; ``RetargetError`` > ``InputError`` > ``FormatError``, ``CalibrationError``,
    ``CaptureError``, ``BodyError``; ``Cancelled`` (raise it from a progress callback to stop)

Layers (docs/architecture.md; tests/test_import_graph.py checks them): names, errors, fileio < data, cameras, body,
curve, motion < formats < solver < capture < sample < cli < this facade. Front ends: ``python -m core`` (core.cli)
and the Blender add-on (addon/).
"""

from .errors import BodyError, CalibrationError, Cancelled, CaptureError, FormatError, InputError, RetargetError
from .names import CHANNELS, EFFECTORS

__version__ = "0.1.0"

_LAZY = {
    "load_capture": "formats.registry", "read_calibration": "formats.registry", "read_tracks2d": "formats.registry",
    "read_tracks3d": "formats.registry", "discover_take": "formats.registry",
    "solve": "solver.pipeline", "SolveOptions": "solver.options", "OptionSpec": "solver.options",
    "JointLimits": "solver.kinematics",
    "Body": "body", "default_body": "body", "load_body": "body", "save_body": "body",
    "Motion": "motion", "load_motion": "motion",
    "Capture": "data", "Tracks2D": "data", "Tracks3D": "data", "Camera": "cameras",
}
"""Facade name -> the module (under core) that defines it, imported on first use (numpy, scipy, cv2 stay off
``import core``: the Blender add-on imports core.errors and core.names at register)."""

__all__ = sorted(["CHANNELS", "EFFECTORS", "BodyError", "CalibrationError", "Cancelled", "CaptureError",
                  "FormatError", "InputError", "RetargetError", "__version__", *_LAZY])


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'core' has no attribute {name!r}")
    from importlib import import_module

    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list:
    return sorted(set(globals()) | set(__all__))
