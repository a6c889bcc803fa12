"""The control maths: navigation functions, the star-world map, the dipole reference field,
the eq. 5/6 controller and the speed limits. Pure functions of their inputs — no I/O, no clock;
nothing here imports the runtime, adapters, telemetry, config or CLI (tests/test_architecture.py)."""
