/*
 * A fake register file for host tests of the board ports (built with -DRIG_MMIO_FAKE):
 * every rig_mmio_read/rig_mmio_write of a port lands here. Registers hold what was
 * written last (0 until then, as QEMU's stubs read), a test can preset them, and every
 * access is logged in order. A read hook can answer reads (a status bit that comes up
 * after a few reads, a counter that moves); a write hook sees each write as it happens.
 * Also the host stand-ins of rig_cpu.h (interrupt masking is counted, WFI does nothing).
 * Host only.
 */
#ifndef FAKE_MMIO_H
#define FAKE_MMIO_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define FAKE_MMIO_LOG 4096u

typedef struct {
    uint32_t address;
    uint32_t value;
    bool write;
} fake_mmio_access;

extern fake_mmio_access fake_mmio_log[FAKE_MMIO_LOG];
extern size_t fake_mmio_log_length;
extern unsigned fake_cpu_irq_depth; /* interrupts masked now (nesting) */
extern unsigned fake_cpu_wfi_calls;

/* Every register back to 0, the log empty, no hooks. */
void fake_mmio_reset(void);
void fake_mmio_set(uint32_t address, uint32_t value);
uint32_t fake_mmio_get(uint32_t address);
/* Forget the log and the access counts (the registers keep their values). */
void fake_mmio_clear_log(void);

/* A read hook returns true and sets *value to answer a read itself. */
typedef bool (*fake_mmio_read_hook)(uint32_t address, uint32_t *value);
typedef void (*fake_mmio_write_hook)(uint32_t address, uint32_t value);
void fake_mmio_hooks(fake_mmio_read_hook read, fake_mmio_write_hook write);

/* Index in the log of the n-th (0-based) write to `address`, or -1. */
long fake_mmio_find_write(uint32_t address, unsigned n);
/* How many times `address` was written / read since the reset or the last clear. */
unsigned fake_mmio_writes(uint32_t address);
unsigned fake_mmio_reads(uint32_t address);

#endif
