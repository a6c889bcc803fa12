"""`python -m robotd.cli` — the same as the `robotd` command."""

from robotd.cli import main

main()
