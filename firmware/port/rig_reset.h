/*
 * Why the device last started (PROTOCOL.md 5.9): a record in RAM that a reset keeps (a
 * ".noinit" section the startup code neither copies nor zeroes), written by the fault
 * handlers and the watchdog's early-warning interrupt just before the reset, read once
 * at boot together with the microcontroller's own reset flags.
 *
 * Rules (rig_reset_boot): power-on or brown-out flags: the RAM was not kept, the count
 * of watchdog resets starts at 0. Otherwise a fault handler's note gives FAULT_HANDLER
 * (with its exception number), the hardware's watchdog flag or the warning's note
 * MCU_WATCHDOG; both count a watchdog reset. No flag and a record that is not valid (its
 * RAM lost its content, as after power-up on a board whose reset flags say nothing, like
 * QEMU's): POWER_ON. Otherwise what the flags say (PIN, SOFTWARE, UNKNOWN).
 *
 * The note functions are plain stores (no stack, no calls beyond themselves), safe in a
 * fault handler.
 */
#ifndef RIG_RESET_H
#define RIG_RESET_H

#include <stdint.h>

#include "rig_hal.h"

#define RIG_RESET_MAGIC 0x52494752u /* "RIGR" */

enum { RIG_RESET_NOTE_NONE = 0, RIG_RESET_NOTE_FAULT = 1, RIG_RESET_NOTE_WATCHDOG = 2 };

/* The exception number a board notes when a hardware wait timed out at start-up. */
#define RIG_RESET_EXCEPTION_WAIT 255u

typedef struct {
    uint32_t magic;
    uint32_t note;            /* RIG_RESET_NOTE_* */
    uint32_t exception;       /* the noting fault handler's exception number */
    uint32_t watchdog_resets; /* MCU watchdog and fault-handler resets since power-on */
    uint32_t check;           /* ~(magic ^ note ^ exception ^ watchdog_resets) */
} rig_reset_record;

/* In a fault handler, before waiting for the watchdog. */
void rig_reset_note_fault(volatile rig_reset_record *record, uint32_t exception);

/* In the watchdog's early-warning interrupt, before the reset. */
void rig_reset_note_watchdog(volatile rig_reset_record *record);

/* Once at boot: the reset cause from the record and `hardware_cause` (the RIG_RESET_* the
 * reset flags give, RIG_RESET_UNKNOWN if none), into out->reset_cause, reset_exception
 * and watchdog_resets; the record is then made valid again with its note cleared. */
void rig_reset_boot(volatile rig_reset_record *record, uint8_t hardware_cause, rig_board_diagnostics *out);

#endif
