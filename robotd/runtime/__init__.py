"""The daemon: the fixed-rate loop and its safety monitors, clocks, missions, the outlier gate,
the adapter Protocols and registry, assembling a run from a config, and `serve`."""
