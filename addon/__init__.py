# SPDX-License-Identifier: GPL-3.0-or-later
"""The Blender layer, by feature (docs/addon_architecture.md): Retarget and Capture Setup, each split into work,
props, ops and panels, on a shared addon/common; the headless CLI on top. bpy only inside register()."""

# Registered in this order, unregistered in reverse: PropertyGroups before what holds or uses them (Capture
# Setup's before Retarget's Scene.effector_retarget, which points to them), operators before panels, parent
# panels before their children (Capture Setup's sit inside Retarget's), the CLI last. Each module has
# register()/unregister().
_MODULES = ("capture_setup.props", "retarget.props", "retarget.ops", "capture_setup.ops", "retarget.panels",
            "capture_setup.panels", "cli")


def register():
    import importlib

    done = []
    try:
        for name in _MODULES:
            mod = importlib.import_module(f".{name}", __package__)
            mod.register()
            done.append(mod)
    except Exception:
        for mod in reversed(done):  # never leave a half-registered extension behind
            try:
                mod.unregister()
            except Exception:  # pragma: no cover - best effort while already failing
                pass
        raise


def unregister():
    import importlib

    for name in reversed(_MODULES):
        importlib.import_module(f".{name}", __package__).unregister()
