/*
 * The lm3s6965evb port's register logic against a fake register file (fake_mmio.h):
 * the order of the safety writes at reset and in the fault handler (the drive off before
 * anything else), the watchdog's early warning, a PLL that never locks (a bounded wait,
 * then the fault path), the reset cause from RESC, the UART's whole-frame drops, a full
 * receive queue leaving bytes in the FIFO, the one-shot wake-up. Board code built for the host with -DRIG_MMIO_FAKE. Host only.
 */
#include <setjmp.h>
#include <string.h>

#include "board.h"
#include "fake_mmio.h"
#include "test_util.h"

#define GPIOB_DATA(pins) (BOARD_GPIOB + ((pins) << 2))
#define GPIOB_DIR (BOARD_GPIOB + 0x400u)
#define GPIOB_DEN (BOARD_GPIOB + 0x51Cu)
#define RCGC2 0x400FE108u
#define RESC 0x400FE05Cu
#define RIS 0x400FE050u
#define WDT_CTL 0x40000008u
#define WDT_ICR 0x4000000Cu
#define WDT_LOAD 0x40000000u
#define AIRCR 0xE000ED0Cu
#define NVIC_ICER0 0xE000E180u
#define TIMER_TAILR 0x40030028u
#define TIMER_CTL 0x4003000Cu
#define SYST_CVR 0xE000E018u
#define ICSR 0xE000ED04u

static jmp_buf waiting;
static unsigned waits;

void board_wait_for_reset(void)
{
    waits++;
    longjmp(waiting, 1);
}

/* the record's note at the moment the drive-enable pin was written (must be before the note) */
static uint32_t note_at_enable_write;
static bool enable_written;

static void watch_enable(uint32_t address, uint32_t value)
{
    if (address == GPIOB_DATA(BOARD_PIN_ENABLE) && !enable_written) {
        enable_written = true;
        note_at_enable_write = board_reset_record.note;
        (void)value;
    }
}

static bool pll_locks(uint32_t address, uint32_t *value)
{
    if (address == RIS) {
        *value = 1u << 6;
        return true;
    }
    return false;
}

static void test_safe_outputs_at_reset(void)
{
    fake_mmio_reset();
    board_safe_outputs();
    long clock = fake_mmio_find_write(RCGC2, 0), den = fake_mmio_find_write(GPIOB_DEN, 0),
         dir = fake_mmio_find_write(GPIOB_DIR, 0), data = fake_mmio_find_write(GPIOB_DATA(BOARD_SAFETY_PINS), 0);
    CHECK(clock >= 0 && clock < den && den < dir && dir < data, "port clock, then the pins as outputs, then the data");
    CHECK((fake_mmio_get(GPIOB_DIR) & BOARD_SAFETY_PINS) == BOARD_SAFETY_PINS, "all three lines are outputs");
    CHECK(fake_mmio_get(GPIOB_DATA(BOARD_SAFETY_PINS)) == BOARD_PIN_QUICK_STOP, "enable low, quick stop high");
    for (size_t i = 0; i < fake_mmio_log_length; i++) {
        const fake_mmio_access *a = &fake_mmio_log[i];
        bool enable_pin = a->write && a->address >= BOARD_GPIOB && a->address < BOARD_GPIOB + 0x400u
                          && ((a->address - BOARD_GPIOB) >> 2) & BOARD_PIN_ENABLE;
        CHECK(!enable_pin || !(a->value & BOARD_PIN_ENABLE), "no write ever raises the enable");
    }
}

static void test_fault_stop_switches_the_drive_off_before_anything_else(void)
{
    fake_mmio_reset();
    fake_mmio_set(WDT_CTL, 3u); /* the watchdog runs */
    memset((void *)&board_reset_record, 0, sizeof board_reset_record);
    enable_written = false;
    fake_mmio_hooks(NULL, watch_enable);
    waits = 0;
    if (setjmp(waiting) == 0) {
        board_fault_stop(3);
    }
    CHECK(waits == 1, "then it waits for the watchdog");
    CHECK(fake_mmio_log_length >= 2 && fake_mmio_log[0].write && fake_mmio_log[0].address == GPIOB_DATA(BOARD_PIN_ENABLE)
              && fake_mmio_log[0].value == 0u,
          "the first access: the enable low");
    CHECK(fake_mmio_log[1].write && fake_mmio_log[1].address == GPIOB_DATA(BOARD_PIN_QUICK_STOP)
              && fake_mmio_log[1].value == BOARD_PIN_QUICK_STOP,
          "the second: the quick stop on");
    CHECK(enable_written && note_at_enable_write == RIG_RESET_NOTE_NONE, "both before the note");
    CHECK(board_reset_record.note == RIG_RESET_NOTE_FAULT && board_reset_record.exception == 3, "then the note");
    CHECK(fake_mmio_writes(AIRCR) == 0, "the watchdog runs: no software reset");
    CHECK(fake_mmio_writes(WDT_ICR) == 0, "and it is not fed");

    fake_mmio_reset();
    waits = 0;
    if (setjmp(waiting) == 0) {
        board_fault_stop(16 + 7);
    }
    CHECK(fake_mmio_get(AIRCR) == 0x05FA0004u && waits == 1, "no watchdog yet: a system reset request instead");
    CHECK(board_reset_record.exception == 23, "an interrupt without a handler: 16 + n");
}

static void test_the_watchdog_warning_stops_the_drive_and_notes_it(void)
{
    fake_mmio_reset();
    memset((void *)&board_reset_record, 0, sizeof board_reset_record);
    enable_written = false;
    fake_mmio_hooks(NULL, watch_enable);
    board_watchdog_handler();
    CHECK(fake_mmio_log[0].address == GPIOB_DATA(BOARD_PIN_ENABLE) && fake_mmio_log[0].value == 0u, "enable off first");
    CHECK(note_at_enable_write == RIG_RESET_NOTE_NONE && board_reset_record.note == RIG_RESET_NOTE_WATCHDOG,
          "then the note");
    CHECK(fake_mmio_get(NVIC_ICER0) == 1u << 18, "and its interrupt masked (it would stay pending until the reset)");
    CHECK(fake_mmio_writes(WDT_ICR) == 0, "not fed: the reset follows");
}

static void test_a_pll_that_never_locks(void)
{
    fake_mmio_reset(); /* RIS reads 0: the lock bit never comes */
    memset((void *)&board_reset_record, 0, sizeof board_reset_record);
    waits = 0;
    if (setjmp(waiting) == 0) {
        board_init();
    }
    CHECK(waits == 1 && fake_mmio_reads(RIS) == BOARD_PLL_LOCK_TRIES, "a bounded wait, then the fault path");
    CHECK(board_reset_record.note == RIG_RESET_NOTE_FAULT && board_reset_record.exception == RIG_RESET_EXCEPTION_WAIT,
          "noted as a wait that timed out");
    CHECK(fake_mmio_get(GPIOB_DATA(BOARD_PIN_ENABLE)) == 0u && fake_mmio_get(AIRCR) == 0x05FA0004u,
          "the drive off, a reset requested (no watchdog yet)");
}

static rig_board_diagnostics booted_with(uint32_t resc)
{
    fake_mmio_reset();
    fake_mmio_set(RESC, resc);
    fake_mmio_hooks(pll_locks, NULL);
    waits = 0;
    if (setjmp(waiting) == 0) {
        board_init();
    }
    rig_board_diagnostics d;
    board_hal.board_diagnostics(NULL, &d);
    return d;
}

static void test_reset_cause_from_resc(void)
{
    memset((void *)&board_reset_record, 0, sizeof board_reset_record);
    rig_board_diagnostics d = booted_with(1u << 1);
    CHECK(waits == 0 && d.reset_cause == RIG_RESET_POWER_ON, "POR");
    CHECK(fake_mmio_find_write(RESC, 0) >= 0 && fake_mmio_get(RESC) == 0u, "RESC cleared for the next reset");
    CHECK(fake_mmio_get(WDT_CTL) == 3u && fake_mmio_get(WDT_LOAD) == BOARD_CPU_HZ / 1000u * BOARD_WATCHDOG_WARN_MS,
          "the watchdog started: interrupt and reset, 50 ms");
    d = booted_with(1u << 3);
    CHECK(d.reset_cause == RIG_RESET_MCU_WATCHDOG && d.watchdog_resets == 1, "WDT");
    d = booted_with(1u << 4);
    CHECK(d.reset_cause == RIG_RESET_SOFTWARE && d.watchdog_resets == 1, "SW");
    d = booted_with(1u << 0);
    CHECK(d.reset_cause == RIG_RESET_PIN, "EXT");
    d = booted_with(1u << 2);
    CHECK(d.reset_cause == RIG_RESET_BROWN_OUT && d.watchdog_resets == 0, "BOR");
}

static void test_a_pass_feeds_the_watchdog(void)
{
    booted_with(1u << 1);
    fake_mmio_clear_log();
    board_pass_begin();
    board_pass_end();
    CHECK(fake_mmio_writes(WDT_ICR) == 1, "once per complete pass");
}

static void test_uart_drops_whole_frames(void)
{
    booted_with(1u << 1);
    fake_mmio_set(0x4000C018u, 1u << 5); /* the FIFO is full: nothing drains */
    uint8_t frame[RIG_MAX_FRAME];
    memset(frame, 0x55, sizeof frame);
    frame[RIG_MAX_FRAME - 1] = 0;
    unsigned taken = 0;
    for (int i = 0; i < 20; i++) {
        taken += board_hal.uart_write(NULL, frame, sizeof frame);
    }
    CHECK(taken == 1024u / RIG_MAX_FRAME, "as many whole frames as the 1 KiB queue holds, then false");
}

#define UART0_DR 0x4000C000u
#define UART0_FR 0x4000C018u
#define UART0_IM 0x4000C038u
#define UART_RX_INTERRUPTS ((1u << 4) | (1u << 6)) /* RXIM, RTIM */

static unsigned fifo_left; /* bytes the fake FIFO still holds: the first flagged overrun, the second framing */

static bool fifo(uint32_t address, uint32_t *value)
{
    if (address == UART0_FR) {
        *value = fifo_left == 0u ? 1u << 4 : 0u; /* RXFE */
        return true;
    }
    if (address == UART0_DR) {
        *value = fifo_left == 0u ? 0u : 0x30u + fifo_left;
        *value |= fifo_left == 3u ? 1u << 11 : fifo_left == 2u ? 1u << 8 : 0u; /* OE, FE */
        if (fifo_left != 0u) {
            fifo_left--;
        }
        return true;
    }
    return false;
}

static void test_a_full_receive_queue_leaves_bytes_in_the_fifo(void)
{
    booted_with(1u << 1);
    uint8_t byte;
    while (rig_ring_pop(&board_rx, &byte)) {
    }
    CHECK((fake_mmio_get(UART0_IM) & UART_RX_INTERRUPTS) == UART_RX_INTERRUPTS, "receive interrupts on at start");
    while (!rig_ring_full(&board_rx)) {
        rig_ring_push(&board_rx, 0xEE);
    }
    fake_mmio_hooks(fifo, NULL);
    fifo_left = 3;
    fake_mmio_clear_log();
    board_uart0_handler();
    CHECK(fake_mmio_reads(UART0_DR) == 0 && fifo_left == 3u, "the queue full: no byte taken out of the FIFO");
    CHECK((fake_mmio_get(UART0_IM) & UART_RX_INTERRUPTS) == 0u, "and the receive interrupts masked");
    rig_board_diagnostics d;
    board_hal.board_diagnostics(NULL, &d);
    CHECK(d.rx_overruns == 0u, "nothing lost yet");
    for (int i = 0; i < 10; i++) {
        rig_ring_pop(&board_rx, &byte);
    }
    board_uart_service();
    CHECK(fifo_left == 0u && (fake_mmio_get(UART0_IM) & UART_RX_INTERRUPTS) == UART_RX_INTERRUPTS,
          "the main loop made room: the FIFO drained, the interrupts back on");
    unsigned queued = 0;
    uint8_t last = 0;
    while (rig_ring_pop(&board_rx, &byte)) {
        queued++;
        last = byte;
    }
    CHECK(queued == RIG_RING_SIZE - 1u - 10u + 3u && last == 0x31u, "the queue's bytes then the FIFO's, in order");
    board_hal.board_diagnostics(NULL, &d);
    CHECK(d.rx_overruns == 1u && d.uart_errors == 1u, "the hardware's overrun in rx_overruns, framing in uart_errors");
}

static void test_wake_up_at_the_deadline(void)
{
    booted_with(1u << 1);
    fake_mmio_set(SYST_CVR, (1u << 18) * 50u - 1u); /* just after a wrap: now = 0 us */
    board_wake_at(250);
    CHECK(fake_mmio_get(TIMER_TAILR) == 250u * 50u && fake_mmio_get(TIMER_CTL) == 1u, "armed for the deadline");
    board_wake_at(5000);
    CHECK(fake_mmio_get(TIMER_TAILR) == RIG_INPUT_PERIOD_US * 50u, "at most the input period");
    board_wake_at(0);
    CHECK(fake_mmio_get(TIMER_TAILR) == 50u, "a passed deadline: at once (1 us)");
}

static bool pending_wrap(uint32_t address, uint32_t *value)
{
    if (address == ICSR) {
        *value = 1u << 26;
        return true;
    }
    return false;
}

static void test_the_clock_counts_a_wrap_not_yet_taken(void)
{
    fake_mmio_reset();
    fake_mmio_set(SYST_CVR, 100u);
    uint64_t before = board_cycles();
    fake_mmio_hooks(pending_wrap, NULL);
    uint64_t after = board_cycles();
    CHECK(after - before == (1u << 18) * 50u, "a pending SysTick wrap counts as one");
}

int main(void)
{
    test_safe_outputs_at_reset();
    test_fault_stop_switches_the_drive_off_before_anything_else();
    test_the_watchdog_warning_stops_the_drive_and_notes_it();
    test_a_pll_that_never_locks();
    test_reset_cause_from_resc();
    test_a_pass_feeds_the_watchdog();
    test_uart_drops_whole_frames();
    test_a_full_receive_queue_leaves_bytes_in_the_fifo();
    test_wake_up_at_the_deadline();
    test_the_clock_counts_a_wrap_not_yet_taken();
    return test_summary("test_port_lm3s");
}
