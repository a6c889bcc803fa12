"""Config reading: YAML → a validated :class:`Config` (``loader``) through the typed reader that
names every bad field by its path (``schema``).

``from robotd import config; config.load(path)`` is the public entry; the names of ``loader`` are
resolved lazily so that adapters can import ``robotd.config.schema`` without pulling in the whole
config model (which itself imports the runtime's parameter classes).
"""

import importlib

from robotd.config.schema import ConfigError, Node

__all__ = ["ConfigError", "Node", "load", "Config"]


def __getattr__(name: str):
    if name == "loader":  # a submodule not imported yet: import it, do not recurse
        raise AttributeError(name)
    loader = importlib.import_module("robotd.config.loader")
    try:
        return getattr(loader, name)
    except AttributeError:
        raise AttributeError(f"module 'robotd.config' has no attribute {name!r}") from None
