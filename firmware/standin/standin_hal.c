/* STAND-IN behind a board's HAL (see standin_hal.h): not part of a real port. */
#include "standin_hal.h"

#include "standin_plant.h"

static const rig_hal *board;

static void read_sensors(void *ctx, rig_sensors *out)
{
    (void)ctx;
    out->time_us = board->now_us(board->ctx);
    out->encoder_counts = STANDIN_ENCODER_COUNTS;
    out->cart_position_um = (int32_t)(standin.position_nm / 1000);
    out->cart_velocity_um_s = (int32_t)(standin.velocity_nm_s / 1000);
}

static bool encoder_error(void *ctx)
{
    (void)ctx;
    return standin.encoder_error;
}

static bool estop_pressed(void *ctx)
{
    (void)ctx;
    return standin.estop;
}

static bool end_switch_min(void *ctx)
{
    (void)ctx;
    return standin.position_nm <= -(int64_t)STANDIN_SWITCH_UM * 1000;
}

static bool end_switch_max(void *ctx)
{
    (void)ctx;
    return standin.position_nm >= (int64_t)STANDIN_SWITCH_UM * 1000;
}

static bool drive_ready(void *ctx)
{
    (void)ctx;
    return !standin.drive_fault;
}

static bool set_drive_velocity(void *ctx, int32_t velocity_um_s)
{
    (void)ctx;
    bool done = board->set_drive_velocity(board->ctx, velocity_um_s);
    standin.command_um_s = velocity_um_s;
    return done;
}

static bool set_quick_stop(void *ctx, bool stop)
{
    (void)ctx;
    bool done = board->set_quick_stop(board->ctx, stop);
    standin.quick_stop = stop;
    if (stop) {
        standin.velocity_nm_s = 0; /* the drive's quick stop, at once */
    }
    return done;
}

static bool set_clamp(void *ctx, bool clamped)
{
    (void)ctx;
    bool done = board->set_clamp(board->ctx, clamped);
    standin.clamped = clamped;
    if (clamped) {
        standin.velocity_nm_s = 0;
    }
    return done;
}

static bool set_drive_enable(void *ctx, bool enabled)
{
    (void)ctx;
    bool done = board->set_drive_enable(board->ctx, enabled);
    standin.enabled = enabled;
    if (!enabled) {
        standin.velocity_nm_s = 0;
    }
    return done;
}

void standin_hal(rig_hal *out, const rig_hal *board_hal)
{
    board = board_hal;
    *out = *board_hal;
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

void standin_config(rig_device_config *config)
{
    config->features |= RIG_FEATURE_STAND_IN | RIG_FEATURE_CART_VELOCITY | RIG_FEATURE_END_SWITCHES
                        | RIG_FEATURE_ESTOP_INPUT | RIG_FEATURE_ENCODER_ERROR_INPUT | RIG_FEATURE_DRIVE_READY;
}
