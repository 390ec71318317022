"""``cosim bench``: measurements kept out of the runtime package, reported as ratios from one run."""
