/*
 * The LM3S6965 evaluation board port (QEMU's lm3s6965evb): clock, UART, the rig HAL.
 *
 * board_init sets the clock to 50 MHz from the 8 MHz crystal through the PLL, the
 * microsecond clock (SysTick, see board.c), a 1 kHz wake-up timer, UART0 to
 * 1 Mbaud 8N1 with its FIFOs and a receive interrupt that queues bytes for the main
 * loop. board_hal is the rig_hal of this board: its sensors and actuators are the
 * stand-in plant (standin_plant.h), since the emulated board has no motor.
 */
#ifndef BOARD_H
#define BOARD_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rig_device.h"
#include "rig_ring.h"

#define BOARD_CPU_HZ 50000000u
#define BOARD_UART_BAUD 1000000u

void board_init(void);
uint64_t board_now_us(void);

/* Move queued transmit bytes into the UART; call from the main loop. */
void board_uart_service(void);

/* The received bytes, queued by board_uart0_handler. */
extern rig_ring board_rx;

/* Sleep until an interrupt unless `busy` (the main loop has queued work). */
void board_wait_for_interrupt(void);

/* The stand-in's test panel on UART1 (QEMU's second serial port): see standin_plant.h. */
int board_panel_read(void);

/* The rig HAL of this board and the device configuration it announces. */
extern const rig_hal board_hal;
extern const rig_device_config board_config;

void board_systick_handler(void);
void board_timer0a_handler(void);
void board_uart0_handler(void);

#endif
