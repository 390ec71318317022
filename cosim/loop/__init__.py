"""The one control loop: controllers, negotiation transports, thruster command paths, recorder."""
