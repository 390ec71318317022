"""Modem emulation: link models and presets, the event-driven network on the virtual clock, and its event log."""
