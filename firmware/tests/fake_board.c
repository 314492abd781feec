/* A board for host tests (see fake_board.h). */
#include "fake_board.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static uint64_t now_us(void *ctx) { return ((fake_board *)ctx)->now_us; }
static bool encoder_error(void *ctx) { return ((fake_board *)ctx)->encoder_error; }
static bool estop_pressed(void *ctx) { return ((fake_board *)ctx)->estop; }
static bool end_switch_min(void *ctx) { return ((fake_board *)ctx)->switch_min; }
static bool end_switch_max(void *ctx) { return ((fake_board *)ctx)->switch_max; }
static bool drive_ready(void *ctx) { return !((fake_board *)ctx)->drive_not_ready; }

static void read_sensors(void *ctx, rig_sensors *out)
{
    fake_board *b = ctx;
    b->sensor_reads++;
    out->time_us = b->now_us + b->reading_delay_us;
    out->encoder_counts = b->encoder_counts;
    out->cart_position_um = b->position_um;
    out->cart_velocity_um_s = b->velocity_um_s;
}

static void board_diagnostics(void *ctx, rig_board_diagnostics *out)
{
    *out = ((fake_board *)ctx)->diagnostics;
}

static void log_output(fake_board *b, char what, bool failed)
{
    if (b->output_log_length == sizeof b->output_log - 1u) {
        memmove(b->output_log, b->output_log + 1, sizeof b->output_log - 2u);
        b->output_log_length--;
    }
    b->output_log[b->output_log_length++] = failed ? 'x' : what;
    b->output_log[b->output_log_length] = 0;
    b->output_calls++;
}

static bool set_drive_velocity(void *ctx, int32_t v)
{
    fake_board *b = ctx;
    log_output(b, 'V', b->fail_velocity);
    if (b->fail_velocity) {
        return false;
    }
    b->drive_velocity_um_s = v;
    return true;
}

static bool set_quick_stop(void *ctx, bool stop)
{
    fake_board *b = ctx;
    log_output(b, stop ? 'Q' : 'q', b->fail_quick_stop);
    if (b->fail_quick_stop) {
        return false;
    }
    b->quick_stop = stop;
    return true;
}

static bool set_clamp(void *ctx, bool clamped)
{
    fake_board *b = ctx;
    log_output(b, clamped ? 'C' : 'c', b->fail_clamp);
    if (b->fail_clamp) {
        return false;
    }
    b->clamp = clamped;
    return true;
}

static bool set_drive_enable(void *ctx, bool enabled)
{
    fake_board *b = ctx;
    log_output(b, enabled ? 'E' : 'e', b->fail_enable);
    if (b->fail_enable) {
        return false;
    }
    b->enable = enabled;
    return true;
}

static bool uart_write(void *ctx, const uint8_t *frame, size_t length)
{
    fake_board *b = ctx;
    if (length == 0 || length > RIG_MAX_FRAME || frame[length - 1] != 0) {
        fprintf(stderr, "uart_write got a bad frame of %zu bytes\n", length);
        abort();
    }
    b->clamp_at_last_write = b->clamp;
    b->quick_stop_at_last_write = b->quick_stop;
    if (b->tx_drops) {
        return false;
    }
    if (b->tx_length + length > FAKE_TX_CAPACITY) {
        fprintf(stderr, "fake board: transmit buffer full (take the frames)\n");
        abort();
    }
    memcpy(b->tx + b->tx_length, frame, length);
    b->tx_length += length;
    b->frames_written++;
    return true;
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
    b->diagnostics.reset_cause = RIG_RESET_POWER_ON;
    *hal = (rig_hal){
        .ctx = b,
        .now_us = now_us,
        .read_sensors = read_sensors,
        .encoder_error = encoder_error,
        .estop_pressed = estop_pressed,
        .end_switch_min = end_switch_min,
        .end_switch_max = end_switch_max,
        .drive_ready = drive_ready,
        .set_drive_velocity = set_drive_velocity,
        .set_quick_stop = set_quick_stop,
        .set_clamp = set_clamp,
        .set_drive_enable = set_drive_enable,
        .uart_write = uart_write,
        .board_diagnostics = board_diagnostics,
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
    if (b->quick_stop || b->clamp || !b->enable) {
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
    c.features = RIG_FEATURE_CART_VELOCITY | RIG_FEATURE_DRIVE_ENABLE | RIG_FEATURE_DRIVE_READY
                 | RIG_FEATURE_ESTOP_INPUT | RIG_FEATURE_ENCODER_ERROR_INPUT | RIG_FEATURE_CLAMP;
    c.stop_hold_ms = RIG_DEFAULT_STOP_HOLD_MS;
    c.sample_window_us = RIG_DEFAULT_SAMPLE_WINDOW_US;
    return c;
}
