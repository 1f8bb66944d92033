"""Shared kernel of the UAV swarm simulator: scenario, channel model, messages, Zenoh helpers,
CLI, launcher."""

__version__ = "0.1.0"
