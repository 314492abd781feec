/* HARDWARE IN THE LOOP behind a board's HAL (see hil_hal.h): not part of a real port. */
#include "hil_hal.h"

#include <string.h>

#include "rig_crc32.h"
#include "rig_frame.h"

static const rig_hal *board;

static struct {
    uint64_t time_us;
    rig_sensors sensors;
    uint8_t flags;
    int32_t drive_um_s;
    bool quick_stop, clamp, enable;
    uint8_t encoded[RIG_MAX_ENCODED];
    size_t length;
    bool skipping;
    uint32_t steps, bad_frames;
} hil;

static uint64_t now_us(void *ctx)
{
    (void)ctx;
    return hil.time_us;
}

static void read_sensors(void *ctx, rig_sensors *out)
{
    (void)ctx;
    *out = hil.sensors;
    out->time_us = hil.time_us;
}

static bool encoder_error(void *ctx) { (void)ctx; return (hil.flags & 1u) != 0u; }
static bool estop_pressed(void *ctx) { (void)ctx; return (hil.flags & 2u) != 0u; }
static bool end_switch_min(void *ctx) { (void)ctx; return (hil.flags & 4u) != 0u; }
static bool end_switch_max(void *ctx) { (void)ctx; return (hil.flags & 8u) != 0u; }
static bool drive_ready(void *ctx) { (void)ctx; return (hil.flags & 32u) == 0u; }

static bool set_drive_velocity(void *ctx, int32_t velocity_um_s)
{
    (void)ctx;
    bool done = board->set_drive_velocity(board->ctx, velocity_um_s);
    hil.drive_um_s = velocity_um_s;
    return done;
}

static bool set_quick_stop(void *ctx, bool stop)
{
    (void)ctx;
    bool done = board->set_quick_stop(board->ctx, stop);
    hil.quick_stop = stop;
    return done;
}

static bool set_clamp(void *ctx, bool clamped)
{
    (void)ctx;
    bool done = board->set_clamp(board->ctx, clamped);
    hil.clamp = clamped;
    return done;
}

static bool set_drive_enable(void *ctx, bool enabled)
{
    (void)ctx;
    bool done = board->set_drive_enable(board->ctx, enabled);
    hil.enable = enabled;
    return done;
}

void hil_hal(rig_hal *out, const rig_hal *board_hal)
{
    board = board_hal;
    *out = *board_hal;
    out->now_us = now_us;
    out->read_sensors = read_sensors;
    out->encoder_error = encoder_error;
    out->estop_pressed = estop_pressed;
    out->end_switch_min = end_switch_min;
    out->end_switch_max = end_switch_max;
    out->drive_ready = drive_ready;
    out->set_drive_velocity = set_drive_velocity;
    out->set_quick_stop = set_quick_stop;
    out->set_clamp = set_clamp;
    out->set_drive_enable = set_drive_enable;
}

void hil_config(rig_device_config *config)
{
    config->features |= RIG_FEATURE_STAND_IN | RIG_FEATURE_CART_VELOCITY | RIG_FEATURE_END_SWITCHES
                        | RIG_FEATURE_ESTOP_INPUT | RIG_FEATURE_ENCODER_ERROR_INPUT | RIG_FEATURE_DRIVE_READY;
}

static uint32_t u32_at(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static void put_u32(uint8_t *p, uint32_t v)
{
    for (unsigned i = 0; i < 4u; i++) {
        p[i] = (uint8_t)(v >> (8u * i));
    }
}

/* A decoded frame: its payload checked (CRC-32 over the payload, little-endian after it). */
static bool take_frame(const uint8_t *encoded, size_t length)
{
    uint8_t decoded[RIG_MAX_ENCODED];
    size_t n = rig_cobs_decode(encoded, length, decoded);
    if (n != 22u + 4u || decoded[0] != HIL_STEP_FRAME || rig_crc32(decoded, 22u) != u32_at(decoded + 22)) {
        return false;
    }
    hil.time_us = (uint64_t)u32_at(decoded + 1) | (uint64_t)u32_at(decoded + 5) << 32;
    hil.sensors.encoder_counts = (int32_t)u32_at(decoded + 9);
    hil.sensors.cart_position_um = (int32_t)u32_at(decoded + 13);
    hil.sensors.cart_velocity_um_s = (int32_t)u32_at(decoded + 17);
    hil.flags = decoded[21];
    return true;
}

bool hil_feed(uint8_t byte)
{
    if (byte != 0u) {
        if (hil.length < sizeof hil.encoded) {
            hil.encoded[hil.length++] = byte;
        } else {
            hil.skipping = true;
        }
        return false;
    }
    bool stepped = !hil.skipping && hil.length != 0u && take_frame(hil.encoded, hil.length);
    if (!stepped && (hil.length != 0u || hil.skipping)) {
        hil.bad_frames++;
    }
    hil.length = 0;
    hil.skipping = false;
    if (stepped) {
        hil.steps++;
    }
    return stepped;
}

uint64_t hil_now_us(void)
{
    return hil.time_us;
}

size_t hil_drive_frame(uint8_t *out, size_t size)
{
    uint8_t payload[14];
    payload[0] = HIL_DRIVE_FRAME;
    put_u32(payload + 1, (uint32_t)hil.time_us);
    put_u32(payload + 5, (uint32_t)(hil.time_us >> 32));
    put_u32(payload + 9, (uint32_t)hil.drive_um_s);
    payload[13] = (uint8_t)((hil.quick_stop ? 1u : 0u) | (hil.clamp ? 2u : 0u) | (hil.enable ? 4u : 0u));
    if (size < RIG_MAX_FRAME) {
        return 0;
    }
    return rig_frame_encode(payload, sizeof payload, out);
}

uint32_t hil_steps(void)
{
    return hil.steps;
}

uint32_t hil_bad_frames(void)
{
    return hil.bad_frames;
}
