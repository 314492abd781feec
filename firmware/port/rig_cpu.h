/*
 * The few Cortex-M instructions a port needs (interrupt masking, sleep, barriers), and
 * host stand-ins for them so that the port's logic builds into host tests
 * (-DRIG_MMIO_FAKE). ARMv7-M Architecture Reference Manual: CPSID/CPSIE, MRS PRIMASK,
 * WFI, DSB/ISB, UDF.
 */
#ifndef RIG_CPU_H
#define RIG_CPU_H

#include <stdint.h>

#ifdef RIG_MMIO_FAKE
uint32_t rig_cpu_irq_save(void);
void rig_cpu_irq_restore(uint32_t primask);
void rig_cpu_wait_for_interrupt(void);
static inline void rig_cpu_barrier(void) {}
#else
/* Interrupts off; returns the previous PRIMASK for rig_cpu_irq_restore. */
static inline uint32_t rig_cpu_irq_save(void)
{
    uint32_t primask;
    __asm volatile("mrs %0, primask\n\tcpsid i" : "=r"(primask)::"memory");
    return primask;
}

static inline void rig_cpu_irq_restore(uint32_t primask)
{
    __asm volatile("msr primask, %0" ::"r"(primask) : "memory");
}

static inline void rig_cpu_wait_for_interrupt(void)
{
    __asm volatile("dsb\n\twfi" ::: "memory");
}

/* Complete every memory access before the next instruction (a register write that must
 * have happened, e.g. the drive disabled, before anything else). */
static inline void rig_cpu_barrier(void)
{
    __asm volatile("dsb\n\tisb" ::: "memory");
}
#endif

#endif
