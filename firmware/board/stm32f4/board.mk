# Build options of the STM32F4 port (included by firmware/Makefile).
#
#   DRIVE=stepdir (default) or DRIVE=analog: the cart's drive (board.h, hal.c)
#   STANDIN=1 (default): the stand-in plant behind the HAL, for QEMU's netduinoplus2;
#   STANDIN=0: the firmware for a cart
ARM_CPU := cortex-m4
DRIVE ?= stepdir
STANDIN ?= 1
BOARD_CFLAGS := -DBOARD_DRIVE_ANALOG=$(if $(filter analog,$(DRIVE)),1,0) -DBOARD_STANDIN=$(STANDIN)
ifeq ($(STANDIN),0)
PORT_SRC_EXCLUDE := standin/%
endif
