/*
 * Reset and the vector table for the LM3S6965 (Cortex-M3): copy .data from flash, zero
 * .bss, run main. Written for this project from the ARMv7-M architecture manual and the
 * LM3S6965 data sheet (vector layout: 16 system entries, then the device's interrupts;
 * UART0 is interrupt 5, Timer0A 19). No CMSIS.
 */
#include <stdint.h>

#include "board.h"

extern uint32_t _data_start, _data_end, _data_load, _bss_start, _bss_end, _stack_top;

int main(void);
void reset_handler(void);
void default_handler(void);

void reset_handler(void)
{
    const uint32_t *from = &_data_load;
    for (uint32_t *to = &_data_start; to < &_data_end;) {
        *to++ = *from++;
    }
    for (uint32_t *to = &_bss_start; to < &_bss_end;) {
        *to++ = 0;
    }
    (void)main();
    for (;;) {
    }
}

/* Unexpected exceptions and interrupts stop here, with the drive left as it was told
 * last; the board's hardware watchdog (not used under QEMU) would reset it. */
void default_handler(void)
{
    for (;;) {
    }
}

typedef void (*vector)(void);

#define DEVICE_INTERRUPTS 20 /* interrupts 0-19, up to Timer0A; the others are never enabled */

__attribute__((section(".vectors"), used)) static const vector vectors[16 + DEVICE_INTERRUPTS] = {
    (vector)(uintptr_t)&_stack_top, /* initial stack pointer */
    reset_handler,
    default_handler, /* NMI */
    default_handler, /* HardFault */
    default_handler, /* MemManage */
    default_handler, /* BusFault */
    default_handler, /* UsageFault */
    0, 0, 0, 0,      /* reserved */
    default_handler, /* SVCall */
    default_handler, /* DebugMonitor */
    0,               /* reserved */
    default_handler, /* PendSV */
    board_systick_handler,
    default_handler, /* 0: GPIO A */
    default_handler, /* 1: GPIO B */
    default_handler, /* 2: GPIO C */
    default_handler, /* 3: GPIO D */
    default_handler, /* 4: GPIO E */
    board_uart0_handler, /* 5: UART0, the protocol's */
    default_handler, default_handler, default_handler, default_handler, /* 6-9 */
    default_handler, default_handler, default_handler, default_handler, /* 10-13 */
    default_handler, default_handler, default_handler, default_handler, /* 14-17 */
    default_handler,     /* 18: watchdog */
    board_timer0a_handler, /* 19: Timer0A, the main loop's 1 kHz wake-up */
};
