/*
 * The main loop of the LM3S6965 port: the stand-in plant forward to now, the device's
 * periodic work (first: a telemetry sample due now is read at once), received bytes
 * into the device, the test panel, the transmit queue into the UART;
 * then, once the pass is complete, the watchdog is fed (the only place it is: a main
 * loop that hangs anywhere is reset, PROTOCOL.md 5.9), and the loop sleeps until the
 * next interrupt (Timer0A wakes it at every millisecond of the device clock, in phase
 * with the telemetry grid; a received byte wakes it at once) unless the device wants
 * to run again already.
 *
 * The image always runs the stand-in plant: this board has no drive or encoder wired.
 * A test build (make TEST_HOOKS=1) also takes two bytes on the test panel that a real
 * firmware must never have: 'H' hangs the main loop (interrupts still on: the watchdog
 * must reset it) and 'F' executes an undefined instruction (a HardFault).
 */
#include "board.h"
#include "rig_cpu.h"
#include "rig_device.h"
#include "standin_hal.h"
#if BOARD_HIL
#include "hil_hal.h"
#endif
#include "standin_plant.h"

#ifndef BOARD_TEST_HOOKS
#define BOARD_TEST_HOOKS 0
#endif

static rig_device device;
static rig_hal hal;
static rig_device_config config;

static void panel(int byte)
{
    if (standin_panel(byte)) {
        return;
    }
#if BOARD_TEST_HOOKS
    if (byte == 'H') {
        for (;;) { /* a hung main loop: nothing feeds the watchdog any more */
        }
    }
    if (byte == 'F') {
        __asm volatile("udf #0"); /* an undefined instruction: UsageFault, escalated to HardFault */
    }
#endif
}

#if BOARD_HIL
/* Hardware in the loop (hil_hal.h): each step frame from the plant sets the clock, one poll
 * runs (a tick when the step is on the loop's grid), the drive frame answers it; the
 * host's bytes are handled between steps, at the last step's time. Never sleeps: the
 * plant's next frame is the only clock. */
static void hil_main(void)
{
    hil_hal(&hal, &board_hal);
    config = board_config;
    hil_config(&config);
    if (!rig_device_init(&device, &config, &hal)) {
        board_fault_stop(0u);
    }
    for (;;) {
        board_pass_begin();
        for (int byte = board_panel_read(); byte >= 0; byte = board_panel_read()) {
            if (hil_feed((uint8_t)byte)) {
                (void)rig_device_poll(&device);
                if (rig_device_ticked(&device)) {
                    board_pass_ticked();
                }
                uint8_t frame[RIG_MAX_FRAME];
                size_t n = hil_drive_frame(frame, sizeof frame);
                board_panel_write(frame, n);
                break;
            }
        }
        uint8_t bytes[64];
        size_t count = 0;
        while (count < sizeof bytes && rig_ring_pop(&board_rx, &bytes[count])) {
            count++;
        }
        if (count != 0u) {
            rig_device_receive(&device, bytes, count);
        }
        board_uart_service();
        board_pass_end();
    }
}
#endif

int main(void)
{
    board_init();
#if BOARD_HIL
    hil_main();
#endif
    standin_hal(&hal, &board_hal);
    config = board_config;
    standin_config(&config);
    if (!rig_device_init(&device, &config, &hal)) {
        board_fault_stop(0u); /* a configuration the protocol cannot announce: never drive */
    }
    for (;;) {
        board_pass_begin();
        /* the periodic work first, so that a sample due at this wake-up is read at once */
        standin_advance(board_now_us());
        uint64_t next = rig_device_poll(&device);
        if (rig_device_ticked(&device)) {
            board_pass_ticked();
        }
        uint8_t bytes[64];
        size_t count = 0;
        while (count < sizeof bytes && rig_ring_pop(&board_rx, &bytes[count])) {
            count++;
        }
        if (count != 0u) {
            rig_device_receive(&device, bytes, count);
        }
        for (int byte = board_panel_read(); byte >= 0; byte = board_panel_read()) {
            panel(byte);
        }
        board_uart_service();
        board_pass_end();
        if (count == 0u && next > board_now_us()) {
            board_wake_at(next);
            board_wait_for_interrupt();
        }
    }
}
