"""The co-simulation: FMUs (over FMPy), the master that steps them, and the vehicle plant wiring."""
