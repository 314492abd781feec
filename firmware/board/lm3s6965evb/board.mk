# Build options of the lm3s6965evb port (included by firmware/Makefile): none beyond the
# defaults of rig_device.h; the port's settings are in board_config (board.c).
BOARD_CFLAGS :=
