/*
 * Reset and the vector table for the LM3S6965 (Cortex-M3). Written for this project from
 * the ARMv7-M architecture manual and the LM3S6965 data sheet (vector layout: 16 system
 * entries, then the device's interrupts; UART0 is interrupt 5, the watchdog 18, Timer0A
 * 19). No CMSIS.
 *
 * reset_handler's first call is board_safe_outputs (the drive disabled, the quick stop
 * on), before .data is copied and .bss zeroed; .noinit (the reset record) is left as the
 * reset found it. Every fault and every interrupt without a handler of its own enters
 * fault_entry: a fresh stack at the top of RAM (the old one may be what faulted), the
 * exception number from IPSR, then board_fault_stop (drive off first, note, wait for the
 * watchdog).
 */
#include <stdint.h>

#include "board.h"

extern uint32_t _data_start, _data_end, _data_load, _bss_start, _bss_end, _stack_top;

int main(void);
void reset_handler(void);
void fault_entry(void);

void reset_handler(void)
{
    board_safe_outputs();
    const uint32_t *from = &_data_load;
    for (uint32_t *to = &_data_start; to < &_data_end;) {
        *to++ = *from++;
    }
    for (uint32_t *to = &_bss_start; to < &_bss_end;) {
        *to++ = 0;
    }
    (void)main();
    board_fault_stop(0u); /* main never returns; if it did, stop as a fault would */
}

__attribute__((naked)) void fault_entry(void)
{
    __asm volatile("ldr r0, =_stack_top\n\t"
                   "mov sp, r0\n\t"
                   "mrs r0, ipsr\n\t"
                   "b board_fault_stop\n\t"
                   ".ltorg");
}

/* The wait after a fault: nothing but the watchdog (or a debugger) gets the CPU out. */
void board_wait_for_reset(void)
{
    for (;;) {
    }
}

typedef void (*vector)(void);

#define DEVICE_INTERRUPTS 28 /* interrupts 0-27; every one without a handler is a fault */

__attribute__((section(".vectors"), used)) static const vector vectors[16 + DEVICE_INTERRUPTS] = {
    (vector)(uintptr_t)&_stack_top, /* initial stack pointer */
    reset_handler,
    fault_entry, /* NMI */
    fault_entry, /* HardFault */
    fault_entry, /* MemManage */
    fault_entry, /* BusFault */
    fault_entry, /* UsageFault */
    0, 0, 0, 0,  /* reserved */
    fault_entry, /* SVCall */
    fault_entry, /* DebugMonitor */
    0,           /* reserved */
    fault_entry, /* PendSV */
    board_systick_handler,
    fault_entry, fault_entry, fault_entry, fault_entry, fault_entry, /* 0-4: GPIO A-E */
    board_uart0_handler,                                             /* 5: UART0, the protocol's */
    fault_entry, fault_entry, fault_entry, fault_entry,             /* 6-9 */
    fault_entry, fault_entry, fault_entry, fault_entry,             /* 10-13 */
    fault_entry, fault_entry, fault_entry, fault_entry,             /* 14-17 */
    board_watchdog_handler,                                          /* 18: the watchdog's first time-out */
    board_timer0a_handler,                                           /* 19: Timer0A, the 1 kHz wake-up */
    fault_entry, fault_entry, fault_entry, fault_entry,             /* 20-23 */
    fault_entry, fault_entry, fault_entry, fault_entry,             /* 24-27 */
};
