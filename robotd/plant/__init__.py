"""Models of the hardware the controller drives: the unicycle, the simulated robot behind the
sim adapters, the mock firmware and the demo. Imports the control maths, never the daemon's loop,
adapters, telemetry or CLI."""
