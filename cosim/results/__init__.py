"""What a run leaves behind: atomic files, the docking metrics, the figures."""
