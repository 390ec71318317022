"""Modem emulation: link models and presets, and the event-driven network on the virtual clock."""
