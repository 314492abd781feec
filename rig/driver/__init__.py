"""The protocol driver and its transports (serial port, pty)."""
