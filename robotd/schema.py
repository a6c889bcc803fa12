"""Compatibility alias: the typed config reader lives in :mod:`robotd.config.schema`
(``ConfigError``, ``Node``, used by adapters to validate their options; see CHANGELOG.md)."""

from robotd.config.schema import *  # noqa: F403
from robotd.config.schema import __all__  # noqa: F401
