/*
 * The reset record (port/rig_reset.c): which cause each combination of the hardware's
 * reset flags and the record's note gives, the count of watchdog resets, a record that
 * is not valid. Host only.
 */
#include <string.h>

#include "rig_reset.h"
#include "test_util.h"

static rig_reset_record record;

static rig_board_diagnostics boot(uint8_t hardware)
{
    rig_board_diagnostics d;
    memset(&d, 0, sizeof d);
    rig_reset_boot(&record, hardware, &d);
    return d;
}

static void test_power_on(void)
{
    memset(&record, 0xA5, sizeof record); /* RAM after power-up: anything */
    rig_board_diagnostics d = boot(RIG_RESET_UNKNOWN);
    CHECK(d.reset_cause == RIG_RESET_POWER_ON && d.watchdog_resets == 0, "no flag, no valid record: power-on");
    CHECK(record.magic == RIG_RESET_MAGIC && record.note == RIG_RESET_NOTE_NONE, "the record is valid from now on");
    d = boot(RIG_RESET_UNKNOWN);
    CHECK(d.reset_cause == RIG_RESET_UNKNOWN, "no flag and a valid record: the hardware did not say");
    d = boot(RIG_RESET_PIN);
    CHECK(d.reset_cause == RIG_RESET_PIN && d.watchdog_resets == 0, "the reset pin");
}

static void test_watchdog_and_fault_resets_are_counted(void)
{
    memset(&record, 0, sizeof record);
    boot(RIG_RESET_POWER_ON);
    rig_reset_note_watchdog(&record);
    rig_board_diagnostics d = boot(RIG_RESET_UNKNOWN); /* QEMU: no flag; the warning's note says it */
    CHECK(d.reset_cause == RIG_RESET_MCU_WATCHDOG && d.watchdog_resets == 1, "the watchdog's note");
    d = boot(RIG_RESET_MCU_WATCHDOG); /* a hang with interrupts off: no note, the flag says it */
    CHECK(d.reset_cause == RIG_RESET_MCU_WATCHDOG && d.watchdog_resets == 2, "the hardware's flag");
    rig_reset_note_fault(&record, 3);
    rig_reset_note_watchdog(&record); /* the warning while the fault handler waits */
    d = boot(RIG_RESET_MCU_WATCHDOG);
    CHECK(d.reset_cause == RIG_RESET_FAULT_HANDLER && d.reset_exception == 3 && d.watchdog_resets == 3,
          "a fault handler's note beats the watchdog flag and the warning");
    d = boot(RIG_RESET_PIN);
    CHECK(d.reset_cause == RIG_RESET_PIN && d.reset_exception == 0 && d.watchdog_resets == 3,
          "the note is used once; the count stays");
    rig_reset_note_fault(&record, 300);
    d = boot(RIG_RESET_UNKNOWN);
    CHECK(d.reset_exception == 255, "an exception number beyond 255 is 255");
    d = boot(RIG_RESET_POWER_ON);
    CHECK(d.reset_cause == RIG_RESET_POWER_ON && d.watchdog_resets == 0, "power-on starts the count again");
    rig_reset_note_fault(&record, 4);
    d = boot(RIG_RESET_BROWN_OUT);
    CHECK(d.reset_cause == RIG_RESET_BROWN_OUT && d.watchdog_resets == 0, "a brown-out: the RAM is not trusted");
}

static void test_a_damaged_record_is_not_believed(void)
{
    memset(&record, 0, sizeof record);
    boot(RIG_RESET_POWER_ON);
    rig_reset_note_fault(&record, 3);
    record.exception = 5; /* a bit flipped in RAM */
    rig_board_diagnostics d = boot(RIG_RESET_UNKNOWN);
    CHECK(d.reset_cause == RIG_RESET_POWER_ON && d.reset_exception == 0, "the check fails: not a fault handler");
    rig_reset_note_watchdog(&record);
    record.watchdog_resets = 7;
    d = boot(RIG_RESET_MCU_WATCHDOG);
    CHECK(d.reset_cause == RIG_RESET_MCU_WATCHDOG && d.watchdog_resets == 1, "the flag still counts, from 0");
}

int main(void)
{
    test_power_on();
    test_watchdog_and_fault_resets_are_counted();
    test_a_damaged_record_is_not_believed();
    return test_summary("test_reset");
}
