"""``python -m cosim.cli`` (how the HIL runtime starts its ESC emulator child)."""

from cosim.cli.app import main

main()
