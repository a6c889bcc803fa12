"""robotd's built-in adapters (installed as the ``robotd_adapters`` package).

Each module registers entry points in pyproject.toml; core never imports them.
"""
