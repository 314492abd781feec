/*
 * The main loop of the STM32F4 port, as on the lm3s port: the cart's peripherals
 * serviced (the step ramp), the device's periodic work first, received bytes, the test
 * panel (emulated image), the transmit queue; the IWDG fed once the pass is complete;
 * then sleep until the device's next deadline (SysTick, one-shot) or a received byte.
 *
 * STANDIN=1 (board.mk; the default for `make target`, since the image is meant for
 * QEMU's netduinoplus2, which has no cart) puts the stand-in plant behind the HAL and
 * takes the test panel on USART2; STANDIN=0 builds the firmware for a cart. TEST_HOOKS=1
 * adds the panel's 'H' (hang) and 'F' (HardFault), never for a real rig.
 */
#include "board.h"
#include "rig_device.h"

#ifndef BOARD_STANDIN
#define BOARD_STANDIN 1
#endif
#ifndef BOARD_TEST_HOOKS
#define BOARD_TEST_HOOKS 0
#endif

#if BOARD_STANDIN
#include "standin_hal.h"
#include "standin_plant.h"
#endif

static rig_device device;
static rig_hal hal;
static rig_device_config config;

static void panel(int byte)
{
#if BOARD_STANDIN
    if (standin_panel(byte)) {
        return;
    }
#endif
#if BOARD_TEST_HOOKS
    if (byte == 'H') {
        for (;;) {
        }
    }
    if (byte == 'F') {
        __asm volatile("udf #0");
    }
#endif
    (void)byte;
}

int main(void)
{
    board_init();
    board_hal_init();
    config = board_config;
#if BOARD_STANDIN
    standin_hal(&hal, &board_hal);
    standin_config(&config);
#else
    hal = board_hal;
#endif
    if (!rig_device_init(&device, &config, &hal)) {
        board_fault_stop(0u);
    }
    for (;;) {
        board_pass_begin();
        uint64_t now = board_now_us();
        board_hal_service(now);
#if BOARD_STANDIN
        standin_advance(now);
#endif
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
