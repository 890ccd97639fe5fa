# SPDX-License-Identifier: GPL-3.0-or-later
"""The Blender layer: properties, operators, panels, the headless CLI; bpy only inside register()."""

# Registered in this order, unregistered in reverse: PropertyGroups before the operators and panels
# that use them, the CLI last. Each module has register()/unregister().
_MODULES = ("retarget.props", "retarget.ops", "retarget.panels", "capture_setup.work", "cli")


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
