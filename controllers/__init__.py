"""Distributed MPC for cooperative docking (Nielsen, Johansen, Blanke, ECC 2018)."""
