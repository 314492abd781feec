/* The simulator's board for the firmware core (see rig_sim.h). */
#include "rig_sim.h"

#include <string.h>

#include "rig_device.h"

#if !RIG_FW_SIM
#error "rig_sim.c is the simulator's board: build it and the core with -DRIG_FW_SIM=1"
#endif

typedef struct {
    rig_device device;
    uint64_t now_us;
    int32_t encoder_counts;
    int32_t position_um;
    int32_t velocity_um_s;
    uint32_t flags;
    rig_sim_output_fn output;
    rig_sim_write_fn write;
    rig_sim_command_fn command;
} rig_sim;

static uint64_t now_us(void *ctx) { return ((rig_sim *)ctx)->now_us; }
static bool flag(void *ctx, uint32_t bit) { return (((rig_sim *)ctx)->flags & bit) != 0u; }

/* The simulated sensors are sampled once per physics step, at its time (rig/sim/board.py). */
static void read_sensors(void *ctx, rig_sensors *out)
{
    const rig_sim *sim = ctx;
    out->time_us = sim->now_us;
    out->encoder_counts = sim->encoder_counts;
    out->cart_position_um = sim->position_um;
    out->cart_velocity_um_s = sim->velocity_um_s;
}

static bool drive_ready(void *ctx) { return !flag(ctx, RIG_SIM_IN_DRIVE_NOT_READY); }
static bool encoder_error(void *ctx) { return flag(ctx, RIG_SIM_IN_ENCODER_ERROR); }
static bool estop_pressed(void *ctx) { return flag(ctx, RIG_SIM_IN_ESTOP); }
static bool end_switch_min(void *ctx) { return flag(ctx, RIG_SIM_IN_SWITCH_MIN); }
static bool end_switch_max(void *ctx) { return flag(ctx, RIG_SIM_IN_SWITCH_MAX); }
static uint16_t sim_status(void *ctx) { return flag(ctx, RIG_SIM_IN_HELD) ? RIG_STATUS_HELD : 0u; }

static bool set_drive_velocity(void *ctx, int32_t v) { return ((rig_sim *)ctx)->output(RIG_SIM_OUT_VELOCITY, v); }
static bool set_quick_stop(void *ctx, bool on) { return ((rig_sim *)ctx)->output(RIG_SIM_OUT_QUICK_STOP, on ? 1 : 0); }
static bool set_clamp(void *ctx, bool on) { return ((rig_sim *)ctx)->output(RIG_SIM_OUT_CLAMP, on ? 1 : 0); }
static bool set_drive_enable(void *ctx, bool on) { return ((rig_sim *)ctx)->output(RIG_SIM_OUT_ENABLE, on ? 1 : 0); }

static bool uart_write(void *ctx, const uint8_t *frame, size_t length)
{
    return ((rig_sim *)ctx)->write(frame, (uint32_t)length);
}

static void board_diagnostics(void *ctx, rig_board_diagnostics *out)
{
    (void)ctx;
    out->reset_cause = RIG_RESET_POWER_ON;
}

static void sim_command(void *ctx, const rig_message *m)
{
    rig_sim *sim = ctx;
    int32_t a = 0;
    int32_t b = 0;
    if (m->type == RIG_SIM_HOLD) {
        a = m->body.sim_hold.angle_urad;
    } else if (m->type == RIG_SIM_FAULT) {
        a = m->body.sim_fault.kind;
        b = m->body.sim_fault.value_micro;
    }
    sim->command(m->type, a, b, rig_device_encoder_zero(&sim->device));
}

size_t rig_sim_size(void)
{
    return sizeof(rig_sim);
}

bool rig_sim_init(void *memory, const char *firmware_id, uint32_t counts_per_turn, int32_t travel_min_um,
                  int32_t travel_max_um, int32_t max_velocity_um_s, uint16_t watchdog_ms, uint8_t rate_count,
                  const uint16_t *rates_hz, const rig_sim_settings *settings, rig_sim_output_fn output,
                  rig_sim_write_fn write, rig_sim_command_fn command)
{
    rig_sim *sim = memory;
    memset(sim, 0, sizeof *sim);
    if (!settings || !output || !write || !command || rate_count > RIG_MAX_TELEMETRY_RATES) {
        return false;
    }
    sim->output = output;
    sim->write = write;
    sim->command = command;
    rig_device_config config;
    memset(&config, 0, sizeof config);
    memcpy(config.firmware_id, firmware_id, RIG_FIRMWARE_ID_SIZE);
    config.counts_per_turn = counts_per_turn;
    config.travel_min_um = travel_min_um;
    config.travel_max_um = travel_max_um;
    config.max_velocity_um_s = max_velocity_um_s;
    config.watchdog_ms = watchdog_ms;
    config.rate_count = rate_count;
    memcpy(config.rates_hz, rates_hz, rate_count * sizeof rates_hz[0]);
    config.features = settings->features;
    config.stop_hold_ms = settings->stop_hold_ms;
    config.sample_window_us = settings->sample_window_us;
    config.output_refresh_ms = settings->output_refresh_ms;
    if (settings->loop_rate_count > RIG_MAX_LOOP_RATES) {
        return false;
    }
    config.loop_rate_count = settings->loop_rate_count;
    memcpy(config.loop_rates_hz, settings->loop_rates_hz, sizeof config.loop_rates_hz);
    config.max_link_grace_ms = settings->max_link_grace_ms;
    rig_hal hal = {
        .ctx = sim,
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
    return rig_device_init(&sim->device, &config, &hal);
}

void rig_sim_inputs(void *memory, uint64_t now, int32_t counts, int32_t position, int32_t velocity, uint32_t flags)
{
    rig_sim *sim = memory;
    sim->now_us = now;
    sim->encoder_counts = counts;
    sim->position_um = position;
    sim->velocity_um_s = velocity;
    sim->flags = flags;
}

void rig_sim_receive(void *memory, const uint8_t *data, size_t length)
{
    rig_device_receive(&((rig_sim *)memory)->device, data, length);
}

uint64_t rig_sim_poll(void *memory, uint64_t now, int32_t counts, int32_t position, int32_t velocity, uint32_t flags)
{
    rig_sim_inputs(memory, now, counts, position, velocity, flags);
    return rig_device_poll(&((rig_sim *)memory)->device);
}

void rig_sim_observe(const void *memory, int64_t out[RIG_SIM_OBSERVED])
{
    const rig_device *d = &((const rig_sim *)memory)->device;
    out[0] = rig_device_faults(d);
    out[1] = rig_device_status(d);
    out[2] = rig_device_commanded_velocity_um_s(d);
    out[3] = rig_device_telemetry_rate_hz(d);
    out[4] = rig_device_encoder_zero(d);
    out[5] = d->state.tx_seq;
    out[6] = d->state.clamped ? 1 : 0;
    out[7] = rig_device_drive_enabled(d) ? 1 : 0;
    out[8] = d->state.late_samples;
    out[9] = d->state.output_failures;
    out[10] = d->state.tx_frames_dropped;
}

void rig_sim_observe_loop(const void *memory, int64_t out[RIG_SIM_LOOP_OBSERVED])
{
    const rig_device *d = &((const rig_sim *)memory)->device;
    const rig_loop *l = &d->state.loop;
    const int64_t values[RIG_SIM_LOOP_OBSERVED] = {
        l->loaded, l->rate_hz, l->phase, l->flags, l->mode, l->attempt, l->stop_reason, l->starting ? 1 : 0, l->tick,
        l->overruns, l->missed_in_a_row, l->phase_ticks, l->settled_ticks, l->tracked, l->u1, l->u2, l->applied_um_s,
        l->last_x, l->last_alpha, 0, 0, l->setpoint_q, l->link_grace_ms, l->encoder_sign,
        (int64_t)d->state.next_tick_us, d->state.report_due ? 1 : 0,
    };
    memcpy(out, values, sizeof values);
}

void rig_sim_estimates(const void *memory, int32_t out[8])
{
    const rig_loop *l = &((const rig_sim *)memory)->device.state.loop;
    memcpy(out, l->estimate, sizeof l->estimate);
    memcpy(out + 4, l->tracking, sizeof l->tracking);
}

void rig_sim_counters(const void *memory, uint32_t out[13])
{
    const rig_counters *c = rig_device_counters(&((const rig_sim *)memory)->device);
    const uint32_t values[13] = {
        c->frames_ok, c->crc_errors, c->cobs_errors, c->oversized, c->too_short, c->bytes_discarded, c->resyncs,
        c->messages_ok, c->unknown_type, c->bad_length, c->bad_value, c->sequence_gaps, c->sequence_restarts,
    };
    memcpy(out, values, sizeof values);
}
