/*
 * The LM3S6965 evaluation board port (QEMU's lm3s6965evb): the minimal port. Clock,
 * UART, the MCU watchdog, the safety lines and the rig HAL's outputs; the board has no
 * encoder or drive wired, so its image runs the stand-in plant (firmware/standin/) and
 * says so on the wire (Status.STAND_IN). firmware/board/stm32f4/ is the worked example
 * with every peripheral of a real cart; firmware/docs/ explains both.
 *
 * board_init sets the clock to 50 MHz from the 8 MHz crystal through the PLL (bounded
 * wait), the microsecond clock (SysTick, see board.c), a one-shot wake-up timer for the
 * main loop (board_wake_at), UART0 at 1 Mbaud 8N1 with its FIFOs and a receive interrupt that queues bytes
 * for the main loop, UART1 for the stand-in's test panel, and the watchdog (an
 * interrupt at 50 ms that stops the drive, a reset at 100 ms unless the main loop feeds
 * it).
 *
 * Safety lines (GPIO port B): PB0 drive enable (high = enabled; the hardware must pull it
 * low while the MCU is in reset), PB1 quick stop (high = stop), PB2 clamp (high =
 * engaged). board_safe_outputs is the first thing reset_handler does.
 */
#ifndef BOARD_H
#define BOARD_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rig_device.h"
#include "rig_reset.h"
#include "rig_ring.h"

#define BOARD_CPU_HZ 50000000u
#define BOARD_CRYSTAL_HZ 8000000u
#define BOARD_UART_BAUD 1000000u
#if BOARD_HIL
/* hardware in the loop under QEMU: the plant's steps are the clock, and the emulator is
   descheduled for 100 ms and more on a busy host, which a 50 ms watchdog takes for a hang */
#define BOARD_WATCHDOG_WARN_MS 1000u
#else
#define BOARD_WATCHDOG_WARN_MS 50u    /* the watchdog interrupts (drive off) after this ... */
#endif
#define BOARD_PLL_LOCK_TRIES 100000u  /* ... and resets after twice it; a PLL that does not lock */

/* GPIO port B (APB), the safety lines. */
#define BOARD_GPIOB 0x40005000u
#define BOARD_PIN_ENABLE (1u << 0)
#define BOARD_PIN_QUICK_STOP (1u << 1)
#define BOARD_PIN_CLAMP (1u << 2)
#define BOARD_SAFETY_PINS (BOARD_PIN_ENABLE | BOARD_PIN_QUICK_STOP | BOARD_PIN_CLAMP)

/* The reset record (a .noinit section: kept across resets). */
extern volatile rig_reset_record board_reset_record;

/* The first instructions after reset: the safety lines as outputs, the drive disabled,
 * the quick stop on (before .data and .bss exist: registers only). */
void board_safe_outputs(void);

/* A fault handler's work (startup.c's entry calls it with the exception number): drive
 * off, quick stop on, note the reset cause, then wait for the watchdog (board_wait_for_reset). */
void board_fault_stop(uint32_t exception);
void board_wait_for_reset(void);

void board_init(void);
uint64_t board_now_us(void);
uint64_t board_cycles(void);

/* Move queued transmit bytes into the UART; call from the main loop. */
void board_uart_service(void);

/* The received bytes, queued by board_uart0_handler. */
extern rig_ring board_rx;

/* Arm the wake-up for `deadline_us` (at most RIG_INPUT_PERIOD_US from now, at once if it
 * has passed), then sleep until an interrupt unless bytes are waiting (interrupts off
 * while deciding). */
void board_wake_at(uint64_t deadline_us);
void board_wait_for_interrupt(void);

/* A byte from the stand-in's test panel on UART1 (QEMU's second serial port), or -1. */
int board_panel_read(void);
/* Write to the test panel's UART (the HIL plant's line in a HIL=1 build). */
void board_panel_write(const uint8_t *bytes, size_t length);

/* The main loop's healthy path, once per complete pass: feed the watchdog, and keep the
 * pass's time for Diagnostics' worst_loop_*. */
void board_pass_begin(void);
void board_pass_end(void);
/* This pass ran a balance-loop tick (rig_device_ticked): its time counts for worst_tick_*. */
void board_pass_ticked(void);

/* The rig HAL of this board (its outputs; no sensors wired) and its configuration. */
extern const rig_hal board_hal;
extern const rig_device_config board_config;

void board_systick_handler(void);
void board_timer0a_handler(void);
void board_uart0_handler(void);
void board_watchdog_handler(void);

#endif
