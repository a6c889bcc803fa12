"""Compatibility alias: the adapter Protocols and registry live in :mod:`robotd.runtime.adapters`.

Third-party adapters written against ``robotd.adapters`` keep working (see CHANGELOG.md)."""

from robotd.runtime.adapters import *  # noqa: F403
from robotd.runtime.adapters import __all__  # noqa: F401
