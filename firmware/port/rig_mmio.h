/*
 * Register access for the board ports: every read and write of a peripheral register
 * goes through these, so that a port's register logic also runs on the host against a
 * fake register file (firmware/tests/fake_mmio.c, built with -DRIG_MMIO_FAKE): what QEMU
 * cannot run (RCC, GPIO, IWDG, DMA, encoder mode on the STM32F4) is tested there.
 *
 * On the target these are single volatile 32-bit accesses, nothing more.
 */
#ifndef RIG_MMIO_H
#define RIG_MMIO_H

#include <stdbool.h>
#include <stdint.h>

#ifdef RIG_MMIO_FAKE
uint32_t rig_mmio_read(uint32_t address);
void rig_mmio_write(uint32_t address, uint32_t value);
#else
static inline uint32_t rig_mmio_read(uint32_t address)
{
    return *(volatile uint32_t *)(uintptr_t)address;
}

static inline void rig_mmio_write(uint32_t address, uint32_t value)
{
    *(volatile uint32_t *)(uintptr_t)address = value;
}
#endif

static inline void rig_mmio_set(uint32_t address, uint32_t bits)
{
    rig_mmio_write(address, rig_mmio_read(address) | bits);
}

static inline void rig_mmio_clear(uint32_t address, uint32_t bits)
{
    rig_mmio_write(address, rig_mmio_read(address) & ~bits);
}

/* Replace the bits of `mask` with `value` (already shifted into place). */
static inline void rig_mmio_field(uint32_t address, uint32_t mask, uint32_t value)
{
    rig_mmio_write(address, (rig_mmio_read(address) & ~mask) | (value & mask));
}

/* Wait until (read(address) & mask) == want, at most `tries` reads; returns whether it
 * got there. Every hardware wait of a port is bounded by one of these: a peripheral
 * that never answers (a broken crystal, an emulator's stub that reads 0) must not hang
 * the firmware with the drive in an unknown state. */
static inline bool rig_mmio_wait(uint32_t address, uint32_t mask, uint32_t want, uint32_t tries)
{
    for (uint32_t i = 0; i < tries; i++) {
        if ((rig_mmio_read(address) & mask) == want) {
            return true;
        }
    }
    return false;
}

#endif
