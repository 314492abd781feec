/*
 * Reset and the vector table of the STM32F4 (Cortex-M4), from the ARMv7-M architecture
 * manual and RM0090's vector table (table 61: USART1 is interrupt 37, EXTI0/1 6/7,
 * EXTI15_10 40). No CMSIS.
 *
 * As on the lm3s port: board_safe_outputs first (the drive disabled, the quick stop on),
 * then .data and .bss; every fault and every interrupt without a handler enters
 * fault_entry (a fresh stack, the exception number, board_fault_stop: drive off first,
 * note, wait for the IWDG).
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
    board_fault_stop(0u);
}

__attribute__((naked)) void fault_entry(void)
{
    __asm volatile("ldr r0, =_stack_top\n\t"
                   "mov sp, r0\n\t"
                   "mrs r0, ipsr\n\t"
                   "b board_fault_stop\n\t"
                   ".ltorg");
}

void board_wait_for_reset(void)
{
    for (;;) {
    }
}

typedef void (*vector)(void);

#define DEVICE_INTERRUPTS 82 /* interrupts 0-81 of the STM32F405/407 */

#define F fault_entry
__attribute__((section(".vectors"), used)) static const vector vectors[16 + DEVICE_INTERRUPTS] = {
    (vector)(uintptr_t)&_stack_top,
    reset_handler,
    F, F, F, F, F, /* NMI, HardFault, MemManage, BusFault, UsageFault */
    0, 0, 0, 0,    /* reserved */
    F, F, 0, F,    /* SVCall, DebugMonitor, reserved, PendSV */
    board_systick_handler,
    /* 0-9 */ F, F, F, F, F, F, board_exti_handler, board_exti_handler, F, F,
    /* 10-19 */ F, F, F, F, F, F, F, F, F, F,
    /* 20-29 */ F, F, F, F, F, F, F, F, F, F,
    /* 30-39 */ F, F, F, F, F, F, F, board_usart1_handler, F, F,
    /* 40-49 */ board_exti_handler, F, F, F, F, F, F, F, F, F,
    /* 50-59 */ F, F, F, F, F, F, F, F, F, F,
    /* 60-69 */ F, F, F, F, F, F, F, F, F, F,
    /* 70-81 */ F, F, F, F, F, F, F, F, F, F, F, F,
};
#undef F
