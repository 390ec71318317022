"""Hardware in the loop: the control loop paced to the wall clock against a real bus, and the ESC emulator."""
