"""The simulated rig: firmware + physics (device), in-process link, pty server."""
