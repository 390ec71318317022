"""DroneCAN over python-can: the bus, transfers, and the ESC command and status messages."""
