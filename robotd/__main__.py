"""`python -m robotd` — the same as the `robotd` command."""

from robotd.cli import main

main()
