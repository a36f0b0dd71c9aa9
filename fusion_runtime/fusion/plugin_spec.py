"""Naming a controller or a fusion method in the configuration: a built-in name, ``module:Class``
(imported with importlib) or the name of an entry point of the group ``p2dx_fusion.controllers``
/ ``p2dx_fusion.fusion_methods``. ``load_spec`` turns a name into the object it names."""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from importlib.metadata import entry_points

__all__ = ["CONTROLLER_GROUP", "METHOD_GROUP", "PluginError", "load_spec"]

CONTROLLER_GROUP = "p2dx_fusion.controllers"
METHOD_GROUP = "p2dx_fusion.fusion_methods"


class PluginError(ValueError):
    """A controller or fusion method name that names nothing usable; str says why."""


def load_spec(spec: str, group: str, builtins: Sequence[str]) -> object | None:
    """The object ``spec`` names: None for a built-in name, the attribute ``Class`` of the
    imported module for ``module:Class``, else the loaded entry point ``spec`` of ``group``.

    Raises PluginError naming the spec when the module does not import, has no such attribute,
    or no built-in or entry point has that name.
    """
    if spec in builtins:
        return None
    if ":" in spec:
        module_name, _, attr = spec.partition(":")
        if not module_name or not attr:
            raise PluginError(f"{spec!r}: expected 'module:Class'")
        try:
            module = importlib.import_module(module_name)
        except Exception as exc:  # a plugin's own import error, whatever it is, is the config's
            raise PluginError(f"cannot import {module_name!r}: {exc}") from exc
        obj: object = module
        for part in attr.split("."):
            try:
                obj = getattr(obj, part)
            except AttributeError:
                raise PluginError(f"module {module_name!r} has no attribute {attr!r}") from None
        return obj
    found = [ep for ep in entry_points(group=group) if ep.name == spec]
    if not found:
        raise PluginError(f"{spec!r} is no built-in ({', '.join(builtins)}), no 'module:Class' "
                          f"and no entry point of the group {group}")
    try:
        loaded: object = found[0].load()
    except Exception as exc:
        raise PluginError(f"entry point {spec!r} of {group}: cannot load "
                          f"{found[0].value!r}: {exc}") from exc
    return loaded
