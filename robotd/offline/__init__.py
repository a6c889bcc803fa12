"""Tools that run without a robot: simulation, world checks, replay, plots, world generation."""
