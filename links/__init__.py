"""Underwater modem emulation, wire formats and thruster buses."""
