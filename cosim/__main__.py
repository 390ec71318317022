"""``python -m cosim``: the ``cosim`` command."""

from cosim.cli.app import main

main()
