/*
 * The main loop of the LM3S6965 port: queued received bytes into the device, the
 * stand-in plant forward to now, the device's periodic work, the transmit queue into
 * the UART, then sleep until the next interrupt (Timer0A wakes it every millisecond, so
 * rig_device_poll runs at least once per millisecond; a received byte wakes it at once).
 */
#include "board.h"
#include "rig_device.h"
#include "standin_plant.h"

static rig_device device;

int main(void)
{
    board_init();
    if (!rig_device_init(&device, &board_config, &board_hal)) {
        for (;;) { /* a configuration the protocol cannot announce: never drive */
        }
    }
    for (;;) {
        uint8_t bytes[64];
        size_t count = 0;
        while (count < sizeof bytes && rig_ring_pop(&board_rx, &bytes[count])) {
            count++;
        }
        if (count != 0u) {
            rig_device_receive(&device, bytes, count);
        }
        for (int panel = board_panel_read(); panel >= 0; panel = board_panel_read()) {
            standin_panel(panel);
        }
        standin_advance(board_now_us());
        (void)rig_device_poll(&device);
        board_uart_service();
        if (count == 0u) {
            board_wait_for_interrupt();
        }
    }
}
