"""Telemetry: every stage of the loop published on Zenoh under ``robotd/<robot_id>/…``
(JSON, one JSON Schema per stream) and recorded to MCAP from the bus."""
