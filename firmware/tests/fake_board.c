/* A board for host tests (see fake_board.h). */
#include "fake_board.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static uint64_t now_us(void *ctx) { return ((fake_board *)ctx)->now_us; }
static int32_t encoder_counts(void *ctx) { return ((fake_board *)ctx)->encoder_counts; }
static bool encoder_error(void *ctx) { return ((fake_board *)ctx)->encoder_error; }
static int32_t cart_position_um(void *ctx) { return ((fake_board *)ctx)->position_um; }
static int32_t cart_velocity_um_s(void *ctx) { return ((fake_board *)ctx)->velocity_um_s; }
static bool estop_pressed(void *ctx) { return ((fake_board *)ctx)->estop; }
static bool end_switch_min(void *ctx) { return ((fake_board *)ctx)->switch_min; }
static bool end_switch_max(void *ctx) { return ((fake_board *)ctx)->switch_max; }

static void set_drive_velocity(void *ctx, int32_t v)
{
    fake_board *b = ctx;
    b->drive_velocity_um_s = v;
    b->output_calls++;
}

static void set_quick_stop(void *ctx, bool stop)
{
    fake_board *b = ctx;
    b->quick_stop = stop;
    b->output_calls++;
}

static void set_clamp(void *ctx, bool clamped)
{
    fake_board *b = ctx;
    b->clamp = clamped;
    b->output_calls++;
}

static void uart_write(void *ctx, const uint8_t *frame, size_t length)
{
    fake_board *b = ctx;
    if (length == 0 || length > RIG_MAX_FRAME || frame[length - 1] != 0) {
        fprintf(stderr, "uart_write got a bad frame of %zu bytes\n", length);
        abort();
    }
    b->clamp_at_last_write = b->clamp;
    b->quick_stop_at_last_write = b->quick_stop;
    if (b->tx_drops) {
        return;
    }
    if (b->tx_length + length > FAKE_TX_CAPACITY) {
        fprintf(stderr, "fake board: transmit buffer full (take the frames)\n");
        abort();
    }
    memcpy(b->tx + b->tx_length, frame, length);
    b->tx_length += length;
    b->frames_written++;
}

static void sim_command(void *ctx, const rig_message *m)
{
    fake_board *b = ctx;
    b->sim_commands++;
    b->last_sim_command = *m;
}

static uint16_t sim_status(void *ctx) { return ((fake_board *)ctx)->sim_status_bits; }

void fake_board_init(fake_board *b, rig_hal *hal)
{
    memset(b, 0, sizeof *b);
    b->tx = malloc(FAKE_TX_CAPACITY);
    if (!b->tx) {
        abort();
    }
    *hal = (rig_hal){
        .ctx = b,
        .now_us = now_us,
        .encoder_counts = encoder_counts,
        .encoder_error = encoder_error,
        .cart_position_um = cart_position_um,
        .cart_velocity_um_s = cart_velocity_um_s,
        .estop_pressed = estop_pressed,
        .end_switch_min = end_switch_min,
        .end_switch_max = end_switch_max,
        .set_drive_velocity = set_drive_velocity,
        .set_quick_stop = set_quick_stop,
        .set_clamp = set_clamp,
        .uart_write = uart_write,
        .sim_command = sim_command,
        .sim_status = sim_status,
    };
}

void fake_board_free(fake_board *b)
{
    free(b->tx);
    b->tx = NULL;
}

#define DRIVE_PER_S 20 /* eq. (1)'s a */

static void plant_step(fake_board *b, uint64_t dt_us)
{
    if (b->quick_stop || b->clamp) {
        b->plant_velocity_nm_s = 0;
    } else {
        int64_t target = (int64_t)b->drive_velocity_um_s * 1000;
        b->plant_velocity_nm_s += (target - b->plant_velocity_nm_s) * DRIVE_PER_S * (int64_t)dt_us / 1000000;
    }
    b->plant_position_nm += b->plant_velocity_nm_s * (int64_t)dt_us / 1000000;
    b->position_um = (int32_t)(b->plant_position_nm / 1000);
    b->velocity_um_s = (int32_t)(b->plant_velocity_nm_s / 1000);
}

void fake_board_advance(fake_board *b, rig_device *device, uint64_t t_us, uint64_t step_us)
{
    while (b->now_us < t_us) {
        uint64_t next = b->now_us + step_us < t_us ? b->now_us + step_us : t_us;
        if (b->plant) {
            plant_step(b, next - b->now_us);
        }
        b->now_us = next;
        rig_device_poll(device);
    }
}

size_t fake_board_take(fake_board *b, rig_message *out, size_t max)
{
    rig_receiver rx;
    rig_receiver_init(&rx);
    size_t count = 0;
    for (size_t i = 0; i < b->tx_length; i++) {
        rig_decode_status status;
        rig_message m;
        if (rig_receiver_push(&rx, b->tx[i], &status, &m) == RIG_RX_PAYLOAD) {
            if (status != RIG_DECODE_OK) {
                fprintf(stderr, "the device sent a frame that does not decode (%d)\n", (int)status);
                abort();
            }
            if (count < max) {
                out[count] = m;
            }
            count++;
        }
    }
    if (rx.length != 0 || rx.counters.frames_ok != rx.counters.messages_ok || rx.counters.resyncs != 0) {
        fprintf(stderr, "the device sent bytes that are not whole good frames\n");
        abort();
    }
    b->tx_length = 0;
    return count < max ? count : max;
}

rig_device_config fake_board_vector_config(void)
{
    rig_device_config c;
    memset(&c, 0, sizeof c);
    memcpy(c.firmware_id, "rig-fw test", 11);
    c.counts_per_turn = 16384;
    c.travel_min_um = -400000;
    c.travel_max_um = 400000;
    c.max_velocity_um_s = 1500000;
    c.watchdog_ms = 100;
    c.rate_count = 4;
    c.rates_hz[0] = 100;
    c.rates_hz[1] = 200;
    c.rates_hz[2] = 500;
    c.rates_hz[3] = 1000;
    return c;
}
