/* The fake register file (see fake_mmio.h). */
#include "fake_mmio.h"

#include <stdio.h>
#include <stdlib.h>

#include "rig_cpu.h"
#include "rig_mmio.h"

#define REGISTERS 1024u

static struct {
    uint32_t address;
    uint32_t value;
    bool used;
    unsigned reads, writes;
} registers[REGISTERS];

fake_mmio_access fake_mmio_log[FAKE_MMIO_LOG];
size_t fake_mmio_log_length;
unsigned fake_cpu_irq_depth;
unsigned fake_cpu_wfi_calls;
static fake_mmio_read_hook read_hook;
static fake_mmio_write_hook write_hook;

static unsigned index_of(uint32_t address)
{
    for (unsigned i = 0; i < REGISTERS; i++) {
        if (registers[i].used && registers[i].address == address) {
            return i;
        }
    }
    for (unsigned i = 0; i < REGISTERS; i++) {
        if (!registers[i].used) {
            registers[i].used = true;
            registers[i].address = address;
            registers[i].value = 0;
            registers[i].reads = registers[i].writes = 0;
            return i;
        }
    }
    fprintf(stderr, "fake_mmio: more than %u registers\n", REGISTERS);
    abort();
}

static uint32_t *slot(uint32_t address)
{
    return &registers[index_of(address)].value;
}

static void log_access(uint32_t address, uint32_t value, bool write)
{
    if (fake_mmio_log_length < FAKE_MMIO_LOG) {
        fake_mmio_log[fake_mmio_log_length++] = (fake_mmio_access){address, value, write};
    }
}

void fake_mmio_reset(void)
{
    for (unsigned i = 0; i < REGISTERS; i++) {
        registers[i].used = false;
    }
    fake_mmio_log_length = 0;
    fake_cpu_irq_depth = 0;
    fake_cpu_wfi_calls = 0;
    read_hook = NULL;
    write_hook = NULL;
}

void fake_mmio_set(uint32_t address, uint32_t value)
{
    *slot(address) = value;
}

uint32_t fake_mmio_get(uint32_t address)
{
    return *slot(address);
}

void fake_mmio_clear_log(void)
{
    fake_mmio_log_length = 0;
    for (unsigned i = 0; i < REGISTERS; i++) {
        registers[i].reads = registers[i].writes = 0;
    }
}

void fake_mmio_hooks(fake_mmio_read_hook read, fake_mmio_write_hook write)
{
    read_hook = read;
    write_hook = write;
}

uint32_t rig_mmio_read(uint32_t address)
{
    uint32_t value;
    registers[index_of(address)].reads++;
    if (!(read_hook && read_hook(address, &value))) {
        value = *slot(address);
    }
    log_access(address, value, false);
    return value;
}

void rig_mmio_write(uint32_t address, uint32_t value)
{
    *slot(address) = value;
    registers[index_of(address)].writes++;
    log_access(address, value, true);
    if (write_hook) {
        write_hook(address, value);
    }
}

long fake_mmio_find_write(uint32_t address, unsigned n)
{
    for (size_t i = 0; i < fake_mmio_log_length; i++) {
        if (fake_mmio_log[i].write && fake_mmio_log[i].address == address && n-- == 0u) {
            return (long)i;
        }
    }
    return -1;
}

unsigned fake_mmio_writes(uint32_t address)
{
    return registers[index_of(address)].writes;
}

unsigned fake_mmio_reads(uint32_t address)
{
    return registers[index_of(address)].reads;
}

uint32_t rig_cpu_irq_save(void)
{
    return fake_cpu_irq_depth++ == 0u ? 0u : 1u;
}

void rig_cpu_irq_restore(uint32_t primask)
{
    (void)primask;
    fake_cpu_irq_depth--;
}

void rig_cpu_wait_for_interrupt(void)
{
    fake_cpu_wfi_calls++;
}
