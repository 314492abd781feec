/* The reset record (see rig_reset.h). */
#include "rig_reset.h"

static uint32_t check_of(uint32_t magic, uint32_t note, uint32_t exception, uint32_t count)
{
    return ~(magic ^ note ^ exception ^ count);
}

static void store(volatile rig_reset_record *r, uint32_t note, uint32_t exception, uint32_t count)
{
    r->magic = RIG_RESET_MAGIC;
    r->note = note;
    r->exception = exception;
    r->watchdog_resets = count;
    r->check = check_of(RIG_RESET_MAGIC, note, exception, count);
}

static uint32_t kept_count(volatile rig_reset_record *r)
{
    return r->watchdog_resets;
}

void rig_reset_note_fault(volatile rig_reset_record *r, uint32_t exception)
{
    store(r, RIG_RESET_NOTE_FAULT, exception, kept_count(r));
}

void rig_reset_note_watchdog(volatile rig_reset_record *r)
{
    if (r->note == RIG_RESET_NOTE_FAULT) {
        return; /* a fault handler waiting for the reset: its note says more */
    }
    store(r, RIG_RESET_NOTE_WATCHDOG, 0u, kept_count(r));
}

void rig_reset_boot(volatile rig_reset_record *r, uint8_t hardware_cause, rig_board_diagnostics *out)
{
    uint32_t magic = r->magic, note = r->note, exception = r->exception, count = r->watchdog_resets;
    bool valid = magic == RIG_RESET_MAGIC && r->check == check_of(magic, note, exception, count);
    uint8_t cause;
    out->reset_exception = 0;
    if (hardware_cause == RIG_RESET_POWER_ON || hardware_cause == RIG_RESET_BROWN_OUT) {
        cause = hardware_cause;
        count = 0;
    } else if (valid && note == RIG_RESET_NOTE_FAULT) {
        cause = RIG_RESET_FAULT_HANDLER;
        out->reset_exception = (uint8_t)(exception <= 0xFFu ? exception : 0xFFu);
        count++;
    } else if (hardware_cause == RIG_RESET_MCU_WATCHDOG || (valid && note == RIG_RESET_NOTE_WATCHDOG)) {
        cause = RIG_RESET_MCU_WATCHDOG;
        count = valid ? count + 1u : 1u;
    } else if (!valid) {
        cause = hardware_cause == RIG_RESET_UNKNOWN ? (uint8_t)RIG_RESET_POWER_ON : hardware_cause;
        count = 0;
    } else {
        cause = hardware_cause;
    }
    out->reset_cause = cause;
    out->watchdog_resets = count;
    store(r, RIG_RESET_NOTE_NONE, 0u, count);
}
