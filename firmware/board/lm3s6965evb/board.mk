# Build options of the lm3s6965evb port (included by firmware/Makefile): none beyond the
# defaults of rig_device.h; the port's settings are in board_config (board.c).
#
#   HIL=1: hardware in the loop (firmware/hil/hil_hal.h): the plant on UART1, its steps the
#   board's clock, instead of the stand-in plant; for QEMU only (firmware/emulate --hil)
HIL ?= 0
BOARD_CFLAGS := -DBOARD_HIL=$(HIL)
ifeq ($(HIL),1)
BOARD_CFLAGS += -Ihil
EXTRA_PORT_SRC := $(wildcard hil/*.c)
endif
