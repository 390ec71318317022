"""The ``cosim`` command line (Typer); imported by nothing but itself."""
