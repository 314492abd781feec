/* The device state machine of PROTOCOL.md section 5 (see rig_device.h). */
#include "rig_device.h"

#include <string.h>

#define US_PER_S 1000000u
#define MAX_STOP_HOLD_MS 10000u

/* -- configuration --------------------------------------------------------------- */

static bool valid_config(const rig_device_config *c)
{
    bool ended = false;
    for (unsigned i = 0; i < RIG_FIRMWARE_ID_SIZE; i++) {
        unsigned char ch = (unsigned char)c->firmware_id[i];
        if (ch == 0u) {
            ended = true;
        } else if (ended || ch > 0x7Fu) {
            return false;
        }
    }
    if (c->rate_count == 0u || c->rate_count > RIG_MAX_TELEMETRY_RATES) {
        return false;
    }
    for (unsigned i = 0; i < c->rate_count; i++) {
        if (c->rates_hz[i] == 0u || US_PER_S % c->rates_hz[i] != 0u
            || c->sample_window_us >= US_PER_S / c->rates_hz[i]) {
            return false;
        }
    }
    /* the loop's flag comes from its rates, the simulator's from the build */
    if ((c->features & (RIG_FEATURE_CONTROLLER | RIG_FEATURE_SIMULATED)) != 0u || c->loop_rate_count > RIG_MAX_LOOP_RATES) {
        return false;
    }
    for (unsigned i = 0; i < c->loop_rate_count; i++) {
        if (c->loop_rates_hz[i] == 0u || US_PER_S % c->loop_rates_hz[i] != 0u) {
            return false;
        }
    }
    return c->travel_min_um < c->travel_max_um && c->max_velocity_um_s > 0 && c->watchdog_ms > 0u
           && c->stop_hold_ms <= MAX_STOP_HOLD_MS;
}

static bool complete_hal(const rig_hal *h)
{
    return h->now_us && h->read_sensors && h->encoder_error && h->estop_pressed && h->end_switch_min
           && h->end_switch_max && h->drive_ready && h->set_drive_velocity && h->set_quick_stop
           && h->set_clamp && h->set_drive_enable && h->uart_write;
}

static bool has_loop(const rig_device *d)
{
    return d->config.loop_rate_count != 0u;
}

static uint16_t features(const rig_device *d)
{
    return (uint16_t)(d->config.features | (RIG_FW_SIM ? RIG_FEATURE_SIMULATED : 0u)
                      | (has_loop(d) ? RIG_FEATURE_CONTROLLER : 0u));
}

static bool loop_running(const rig_device *d)
{
    return d->state.loop.phase != RIG_PHASE_IDLE;
}

/* -- outputs (PROTOCOL.md 5.8) ----------------------------------------------------- */

static int32_t effective_velocity(const rig_device_state *s)
{
    if (s->faults != 0u || s->clamped) {
        return 0;
    }
    return s->loop.phase != RIG_PHASE_IDLE ? s->loop.applied_um_s : s->requested_velocity_um_s;
}

/* One output write; a failure is counted here and latched by the caller. */
static bool written(rig_device *d, bool ok)
{
    if (!ok) {
        d->state.output_failures++;
    }
    return ok;
}

/* Write what changed, the safe side first: an enable that goes off and a quick stop that
 * goes on before the clamp and the velocity, an enable that goes on last. Returns false
 * if a write failed (what failed stays as it was in out_*, so it is written again). */
static bool output_pass(rig_device *d, bool force)
{
    rig_device_state *s = &d->state;
    const rig_hal *h = &d->hal;
    uint64_t now = h->now_us(h->ctx);
    bool engaged = s->watchdog_armed && s->faults == 0u;
    if (s->engaged && !engaged) {
        s->release_until_us = now + (uint64_t)d->config.stop_hold_ms * 1000u;
    }
    s->engaged = engaged;
    bool releasing = !engaged && now < s->release_until_us;
    bool enable = (s->faults & RIG_FAULT_DRIVE) == 0u && (engaged || releasing);
    bool quick_stop = s->faults != 0u || releasing;
    int32_t velocity = effective_velocity(s);
    if (d->config.output_refresh_ms != 0u
        && now - s->last_refresh_us >= (uint64_t)d->config.output_refresh_ms * 1000u) {
        s->last_refresh_us = now;
        force = true;
    }
    bool ok = true;
    if (!enable && (force || s->out_enable)) {
        if (written(d, h->set_drive_enable(h->ctx, false))) {
            s->out_enable = false;
        } else {
            ok = false;
        }
    }
    if (quick_stop && (force || !s->out_quick_stop)) {
        if (written(d, h->set_quick_stop(h->ctx, true))) {
            s->out_quick_stop = true;
        } else {
            ok = false;
        }
    }
    if (force || s->clamped != s->out_clamp) {
        if (written(d, h->set_clamp(h->ctx, s->clamped))) {
            s->out_clamp = s->clamped;
        } else {
            ok = false;
        }
    }
    if (!quick_stop && (force || s->out_quick_stop)) {
        if (written(d, h->set_quick_stop(h->ctx, false))) {
            s->out_quick_stop = false;
        } else {
            ok = false;
        }
    }
    if (force || velocity != s->out_velocity_um_s) {
        if (written(d, h->set_drive_velocity(h->ctx, velocity))) {
            s->out_velocity_um_s = velocity;
        } else {
            ok = false;
        }
    }
    if (enable && (force || !s->out_enable)) {
        if (written(d, h->set_drive_enable(h->ctx, true))) {
            s->out_enable = true;
        } else {
            ok = false;
        }
    }
    return ok;
}

static void latch(rig_device *d, uint16_t fault);

/* Tell the HAL what changed. A failed write latches DRIVE_FAULT and the outputs are
 * written once more at once (enable off, quick stop on); what still fails is retried at
 * the next poll. */
static void apply_outputs(rig_device *d, bool force)
{
    bool ok = output_pass(d, force);
    if (!ok) {
        latch(d, RIG_FAULT_DRIVE);
        ok = output_pass(d, force);
    }
    d->state.output_pending = !ok;
}

static void send(rig_device *d, rig_message *m)
{
    uint8_t payload[RIG_MAX_PAYLOAD];
    uint8_t frame[RIG_MAX_FRAME];
    m->seq = d->state.tx_seq;
    d->state.tx_seq = (uint16_t)(d->state.tx_seq + 1u);
    size_t length = rig_encode_payload(m, payload);
    size_t size = rig_frame_encode(payload, length, frame);
    if (size != 0u && !d->hal.uart_write(d->hal.ctx, frame, size)) {
        d->state.tx_frames_dropped++;
    }
}

static void answer(rig_device *d, const rig_message *command, uint8_t nack_reason)
{
    rig_message m;
    memset(&m, 0, sizeof m);
    if (nack_reason == 0u) {
        m.type = RIG_ACK;
        m.body.ack.acked_seq = command->seq;
        m.body.ack.acked_type = command->type;
    } else {
        m.type = RIG_NACK;
        m.body.nack.acked_seq = command->seq;
        m.body.nack.acked_type = command->type;
        m.body.nack.reason = nack_reason;
    }
    send(d, &m);
}

static void send_hello_reply(rig_device *d)
{
    rig_message m;
    memset(&m, 0, sizeof m);
    m.type = RIG_HELLO_REPLY;
    rig_hello_reply *r = &m.body.hello_reply;
    const rig_device_config *c = &d->config;
    r->protocol_version = RIG_PROTOCOL_VERSION;
    memcpy(r->firmware_id, c->firmware_id, RIG_FIRMWARE_ID_SIZE);
    r->counts_per_turn = c->counts_per_turn;
    r->travel_min_um = c->travel_min_um;
    r->travel_max_um = c->travel_max_um;
    r->max_velocity_um_s = c->max_velocity_um_s;
    r->watchdog_ms = c->watchdog_ms;
    r->rate_count = c->rate_count;
    memcpy(r->rates_hz, c->rates_hz, sizeof r->rates_hz);
    send(d, &m);
}

static void send_capabilities(rig_device *d, uint16_t acked_seq)
{
    rig_message m;
    memset(&m, 0, sizeof m);
    m.type = RIG_CAPABILITIES;
    m.body.capabilities.acked_seq = acked_seq;
    m.body.capabilities.features = features(d);
    m.body.capabilities.max_link_grace_ms = has_loop(d) ? d->config.max_link_grace_ms : 0u;
    m.body.capabilities.rate_count = d->config.loop_rate_count;
    memcpy(m.body.capabilities.rates_hz, d->config.loop_rates_hz, sizeof m.body.capabilities.rates_hz);
    send(d, &m);
}

static void board_diagnostics(const rig_device *d, rig_board_diagnostics *b)
{
    memset(b, 0, sizeof *b);
    if (d->hal.board_diagnostics) {
        d->hal.board_diagnostics(d->hal.ctx, b);
    }
}

void rig_device_diagnostics(const rig_device *d, rig_diagnostics *g)
{
    rig_board_diagnostics b;
    board_diagnostics(d, &b);
    const rig_counters *c = &d->rx.counters;
    memset(g, 0, sizeof *g);
    g->reset_cause = b.reset_cause <= RIG_RESET_FAULT_HANDLER ? b.reset_cause : (uint8_t)RIG_RESET_UNKNOWN;
    g->reset_exception = b.reset_exception;
    g->counter[RIG_DIAG_WATCHDOG_RESETS] = b.watchdog_resets;
    g->counter[RIG_DIAG_UART_ERRORS] = b.uart_errors;
    g->counter[RIG_DIAG_RX_OVERRUNS] = b.rx_overruns;
    g->counter[RIG_DIAG_RX_FRAME_ERRORS] = c->oversized + c->cobs_errors + c->too_short + c->crc_errors;
    g->counter[RIG_DIAG_TX_FRAMES_DROPPED] = d->state.tx_frames_dropped;
    g->counter[RIG_DIAG_LATE_SAMPLES] = d->state.late_samples;
    g->counter[RIG_DIAG_OUTPUT_FAILURES] = d->state.output_failures;
    g->counter[RIG_DIAG_WORST_LOOP_US] = b.worst_loop_us;
    g->counter[RIG_DIAG_WORST_LOOP_CYCLES] = b.worst_loop_cycles;
    g->counter[RIG_DIAG_WORST_TICK_US] = b.worst_tick_us;
    g->counter[RIG_DIAG_WORST_TICK_CYCLES] = b.worst_tick_cycles;
}

static void send_diagnostics(rig_device *d, uint16_t acked_seq)
{
    rig_message m;
    memset(&m, 0, sizeof m);
    m.type = RIG_DIAGNOSTICS;
    rig_device_diagnostics(d, &m.body.diagnostics);
    m.body.diagnostics.acked_seq = acked_seq;
    send(d, &m);
}

/* -- state ----------------------------------------------------------------------- */

static rig_sensors read_sensors(const rig_device *d)
{
    rig_sensors s;
    memset(&s, 0, sizeof s);
    d->hal.read_sensors(d->hal.ctx, &s);
    return s;
}

static int32_t encoder_reading(const rig_device *d, int32_t raw)
{
    /* raw - zero in int32 arithmetic that wraps (no signed overflow) */
    uint32_t diff = (uint32_t)raw - (uint32_t)d->state.encoder_zero;
    return diff <= 0x7FFFFFFFu ? (int32_t)diff : -(int32_t)(diff ^ 0xFFFFFFFFu) - 1;
}

uint16_t rig_device_status(const rig_device *d)
{
    uint16_t status = RIG_FW_SIM ? RIG_STATUS_SIMULATED : 0u;
    if ((d->config.features & RIG_FEATURE_STAND_IN) != 0u) {
        status |= RIG_STATUS_STAND_IN;
    }
    if (d->state.clamped) {
        status |= RIG_STATUS_CLAMPED;
    }
    if (d->state.telemetry_rate_hz != 0u) {
        status |= RIG_STATUS_TELEMETRY_ON;
    }
    if (d->state.out_enable) {
        status |= RIG_STATUS_DRIVE_ENABLED;
    }
    if (d->hal.drive_ready(d->hal.ctx)) {
        status |= RIG_STATUS_DRIVE_READY;
    }
    if (loop_running(d)) {
        status |= RIG_STATUS_LOOP_RUNNING;
    }
#if RIG_FW_SIM
    if (d->hal.sim_status) {
        status |= (uint16_t)(d->hal.sim_status(d->hal.ctx) & RIG_STATUS_HELD);
    }
#endif
    return status;
}

/* The fault bits and no motion after they are cleared (latch, without the loop). */
static void set_fault(rig_device *d, uint16_t fault)
{
    d->state.faults |= fault;
    d->state.requested_velocity_um_s = 0;
}

static void stop_loop(rig_device *d, uint8_t reason);

/* Latch a fault: the quick stop follows in apply_outputs; no motion after it is cleared.
 * A running balance loop stops with it (LoopStop.FAULT). */
static void latch(rig_device *d, uint16_t fault)
{
    set_fault(d, fault);
    if (loop_running(d)) {
        stop_loop(d, RIG_STOP_FAULT);
    }
}

/* The loop stops (PROTOCOL.md 5.10): velocity zero; its own stops latch LOOP_STOPPED
 * (a quick stop that does not wait for the host), a lost link WATCHDOG (the session
 * ends); one LoopReport is owed. */
static void stop_loop(rig_device *d, uint8_t reason)
{
    rig_loop_stop(&d->state.loop, reason);
    d->state.report_due = true;
    d->state.requested_velocity_um_s = 0;
    switch (reason) {
    case RIG_STOP_ANGLE: case RIG_STOP_TRAVEL: case RIG_STOP_ESTIMATOR: case RIG_STOP_OVERRUN:
    case RIG_STOP_NOT_CAUGHT: case RIG_STOP_ENERGY:
        set_fault(d, RIG_FAULT_LOOP_STOPPED);
        break;
    case RIG_STOP_LINK_LOST:
        set_fault(d, RIG_FAULT_WATCHDOG);
        d->state.watchdog_armed = false;
        break;
    default: /* DISARM, LET_DOWN, CLAMP, FAULT */
        break;
    }
}

/* EStop, by command or by the button's press: quick stop, clamp, ESTOP latched. */
static void estop(rig_device *d)
{
    latch(d, RIG_FAULT_ESTOP);
    d->state.clamped = true;
}

static bool at_min(const rig_device *d, int32_t x)
{
    return x <= d->config.travel_min_um || d->hal.end_switch_min(d->hal.ctx);
}

static bool at_max(const rig_device *d, int32_t x)
{
    return x >= d->config.travel_max_um || d->hal.end_switch_max(d->hal.ctx);
}

static bool offered(const rig_device *d, uint16_t rate_hz)
{
    for (unsigned i = 0; i < d->config.rate_count; i++) {
        if (d->config.rates_hz[i] == rate_hz) {
            return true;
        }
    }
    return false;
}

/* -- commands (PROTOCOL.md 5.1-5.7) ----------------------------------------------- */

static uint8_t set_velocity(rig_device *d, int32_t v)
{
    rig_device_state *s = &d->state;
    if (s->faults != 0u) {
        s->requested_velocity_um_s = 0;
        return RIG_NACK_FAULTED;
    }
    if (loop_running(d)) {
        return RIG_NACK_BUSY; /* the loop commands the drive; nothing changes */
    }
    int32_t max = d->config.max_velocity_um_s;
    if (v > max || v < -max) {
        s->requested_velocity_um_s = 0;
        return RIG_NACK_OUT_OF_RANGE;
    }
    int32_t x = read_sensors(d).cart_position_um;
    if ((v < 0 && at_min(d, x)) || (v > 0 && at_max(d, x))) {
        s->requested_velocity_um_s = 0;
        return RIG_NACK_OUT_OF_RANGE;
    }
    s->requested_velocity_um_s = v;
    return 0;
}

static uint8_t start_telemetry(rig_device *d, uint16_t rate_hz, uint64_t now)
{
    rig_device_state *s = &d->state;
    if (!offered(d, rate_hz)) {
        return RIG_NACK_OUT_OF_RANGE;
    }
    if (rate_hz != s->telemetry_rate_hz) {
        s->telemetry_rate_hz = rate_hz;
        s->telemetry_period_us = US_PER_S / rate_hz;
        /* the first grid point of the new rate after now (PROTOCOL.md 5.7) */
        s->next_sample_us = (now / s->telemetry_period_us + 1u) * s->telemetry_period_us;
    }
    return 0;
}

static uint8_t clear_faults(rig_device *d)
{
    const rig_hal *h = &d->hal;
    uint16_t cause = 0;
    if (h->estop_pressed(h->ctx)) {
        cause |= RIG_FAULT_ESTOP;
    }
    if (h->encoder_error(h->ctx)) {
        cause |= RIG_FAULT_ENCODER;
    }
    if (!h->drive_ready(h->ctx) || d->state.output_pending) {
        cause |= RIG_FAULT_DRIVE;
    }
    d->state.faults &= cause;
    return d->state.faults != 0u ? RIG_NACK_CAUSE_PRESENT : 0u;
}


#define NO_ANSWER 0xFFu

static bool offered_loop_rate(const rig_device *d, uint16_t rate_hz)
{
    for (unsigned i = 0; i < d->config.loop_rate_count; i++) {
        if (d->config.loop_rates_hz[i] == rate_hz) {
            return true;
        }
    }
    return false;
}

static bool loop_loaded(const rig_loop *loop)
{
    return (loop->loaded & (RIG_LOADED_GAIN | RIG_LOADED_LIMITS)) == (RIG_LOADED_GAIN | RIG_LOADED_LIMITS);
}

static uint8_t load_gain(rig_device *d, uint16_t rate_hz, const uint32_t *gain_bits, uint64_t now)
{
    rig_loop *loop = &d->state.loop;
    if (!offered_loop_rate(d, rate_hz)) {
        return RIG_NACK_OUT_OF_RANGE;
    }
    if (loop_running(d) && rate_hz != loop->rate_hz) {
        return RIG_NACK_BUSY; /* new gains while running, yes (from the next tick); a new rate, no */
    }
    uint8_t reason = rig_loop_load_gain(loop, gain_bits);
    if (reason == 0u && rate_hz != loop->rate_hz) {
        loop->rate_hz = rate_hz;
        loop->period_us = US_PER_S / rate_hz;
        loop->tracked = 0;
        d->state.next_tick_us = (now / loop->period_us + 1u) * loop->period_us; /* the first grid point after now */
    }
    return reason;
}

static uint8_t arm(rig_device *d, uint8_t mode)
{
    rig_loop *loop = &d->state.loop;
    if (loop_running(d)) {
        return 0; /* nothing changes */
    }
    uint8_t needed = RIG_LOADED_GAIN | RIG_LOADED_ROWS | RIG_LOADED_LIMITS
                     | (mode == RIG_ARM_SWING_UP ? RIG_LOADED_SWING_UP : 0u);
    if ((loop->loaded & needed) != needed || loop->tracked < 2u) {
        return RIG_NACK_INCOMPLETE;
    }
    if (d->state.faults != 0u) {
        return RIG_NACK_FAULTED;
    }
    rig_sensors now = read_sensors(d);
    rig_loop_input in;
    rig_loop_measure(loop, encoder_reading(d, now.encoder_counts), now.cart_position_um, now.cart_velocity_um_s, &in);
    if (d->state.clamped || now.cart_position_um < loop->low_um || now.cart_position_um > loop->high_um
        || (mode == RIG_ARM_BALANCE && (in.alpha > loop->angle_limit_q || in.alpha < -loop->angle_limit_q))) {
        return RIG_NACK_OUT_OF_RANGE;
    }
    rig_loop_start(loop, mode, effective_velocity(&d->state));
    return 0;
}

static uint8_t disarm(rig_device *d, uint8_t mode)
{
    rig_loop *loop = &d->state.loop;
    if (mode == RIG_DISARM_LET_DOWN) {
        uint8_t needed = RIG_LOADED_SWING_UP | RIG_LOADED_LET_DOWN;
        if ((loop->loaded & needed) != needed) {
            return RIG_NACK_INCOMPLETE;
        }
        if (loop->phase == RIG_PHASE_BALANCING || loop->phase == RIG_PHASE_SWINGING) {
            rig_loop_let_down(loop);
            d->state.report_due = true;
        }
        return 0;
    }
    if (loop_running(d)) {
        stop_loop(d, RIG_STOP_DISARM);
    }
    return 0;
}

/* A valid controller command on a device with the loop (PROTOCOL.md 5.10). */
static uint8_t carry_out_loop(rig_device *d, const rig_message *m, uint64_t now)
{
    rig_loop *loop = &d->state.loop;
    bool running = loop_running(d);
    switch (m->type) {
    case RIG_LOAD_GAIN:
        return load_gain(d, m->body.load_gain.rate_hz, m->body.load_gain.gain_bits, now);
    case RIG_LOAD_ESTIMATOR:
        return running ? (uint8_t)RIG_NACK_BUSY
                       : rig_loop_load_estimator(loop, m->body.load_estimator.row, m->body.load_estimator.transition_bits,
                                                 m->body.load_estimator.input_gain_bits,
                                                 m->body.load_estimator.correction_bits);
    case RIG_LOAD_LIMITS:
        return running ? (uint8_t)RIG_NACK_BUSY : rig_loop_load_limits(loop, &m->body.load_limits);
    case RIG_LOAD_SWING_UP:
        return rig_loop_load_swing_up(loop, &m->body.load_swing_up);
    case RIG_LOAD_LET_DOWN:
        return rig_loop_load_let_down(loop, &m->body.load_let_down);
    case RIG_ARM:
        return arm(d, m->body.arm.mode);
    default:
        return disarm(d, m->body.disarm.mode);
    }
}

static void send_loop_report(rig_device *d)
{
    rig_message m;
    memset(&m, 0, sizeof m);
    m.type = RIG_LOOP_REPORT;
    rig_loop_fill_report(&d->state.loop, &m.body.loop_report);
    m.body.loop_report.device_time_us = d->state.tick_reading.time_us;
    send(d, &m);
    d->state.report_due = false;
}

/* A valid command other than Hello, the queries and the simulator's: carry it out.
 * Returns the answer, 0 for Ack, a RIG_NACK_* reason, or NO_ANSWER. */
static uint8_t carry_out(rig_device *d, const rig_message *m, uint64_t now)
{
    rig_device_state *s = &d->state;
    switch (m->type) {
    case RIG_SET_VELOCITY: {
        uint8_t reason = set_velocity(d, m->body.set_velocity.velocity_um_s);
        return reason != 0u ? reason : NO_ANSWER; /* an accepted SetVelocity is not answered */
    }
    case RIG_CLAMP:
        if (loop_running(d)) {
            if (!m->body.clamp.clamped) {
                return RIG_NACK_BUSY;
            }
            stop_loop(d, RIG_STOP_CLAMP);
        }
        s->clamped = m->body.clamp.clamped;
        s->requested_velocity_um_s = 0;
#if RIG_FW_SIM
        if (!s->clamped && d->hal.sim_command) {
            /* every Clamp(false) ends a SimHold, clamped before or not (PROTOCOL.md 4) */
            d->hal.sim_command(d->hal.ctx, m);
        }
#endif
        return 0;
    case RIG_START_TELEMETRY:
        return start_telemetry(d, m->body.start_telemetry.rate_hz, now);
    case RIG_STOP_TELEMETRY:
        s->telemetry_rate_hz = 0;
        return 0;
    case RIG_ZERO_ENCODER:
        if (loop_running(d)) {
            return RIG_NACK_BUSY;
        }
        s->encoder_zero = read_sensors(d).encoder_counts;
        s->loop.tracked = 0; /* the angle jumps: the tracking estimate starts afresh */
        return 0;
    case RIG_CLEAR_FAULTS:
        return clear_faults(d);
    case RIG_ESTOP:
        estop(d);
        return 0;
    case RIG_PING:
    default:
        return 0;
    }
}

#if RIG_FW_SIM
/* SimHold, SimRelease, SimFault on the simulator's device: checked, acked, then handed
 * to the simulator (after the Ack: a LINK_DOWN starts once its Ack is on its way). */
static void carry_out_sim(rig_device *d, const rig_message *m)
{
    if (m->type == RIG_SIM_FAULT && m->body.sim_fault.kind != RIG_SIM_PUSH
        && m->body.sim_fault.value_micro < 0) {
        answer(d, m, RIG_NACK_OUT_OF_RANGE); /* a negative duration */
        return;
    }
    answer(d, m, 0);
    if (d->hal.sim_command) {
        d->hal.sim_command(d->hal.ctx, m);
    }
}
#endif

static void arm_watchdog(rig_device *d, uint64_t now)
{
    d->state.watchdog_armed = true;
    d->state.last_command_us = now;
}

static void handle(rig_device *d, rig_decode_status status, const rig_message *m)
{
    if (status == RIG_DECODE_NO_HEADER) {
        return; /* no seq to answer with */
    }
    if (!rig_is_command(m->type)) {
        answer(d, m, RIG_NACK_UNKNOWN_TYPE);
        return;
    }
    if (status == RIG_DECODE_BAD_LENGTH) {
        answer(d, m, RIG_NACK_BAD_LENGTH);
        return;
    }
    uint64_t now = d->hal.now_us(d->hal.ctx);
    if ((!RIG_FW_SIM && rig_is_sim_command(m->type)) || (rig_is_controller_command(m->type) && !has_loop(d))) {
        /* known, not implemented here (real firmware; a board without the balance loop):
         * the length was right, the fields are not looked at; a valid command (PROTOCOL.md
         * 5.1 step 4) */
        arm_watchdog(d, now);
        answer(d, m, RIG_NACK_UNSUPPORTED);
        return;
    }
    if (status != RIG_DECODE_OK) {
        answer(d, m, RIG_NACK_OUT_OF_RANGE);
        return;
    }
    switch (m->type) {
    case RIG_HELLO:
        if (loop_running(d)) {
            stop_loop(d, RIG_STOP_DISARM);
            send_loop_report(d);
        }
        d->state.watchdog_armed = false;
        d->state.requested_velocity_um_s = 0; /* the session ends (PROTOCOL.md 5.3) */
        send_hello_reply(d);
        return;
    case RIG_GET_CAPABILITIES: /* a query: the watchdog is left as it is */
        send_capabilities(d, m->seq);
        return;
    case RIG_GET_DIAGNOSTICS:
        send_diagnostics(d, m->seq);
        return;
    default:
        break;
    }
    arm_watchdog(d, now);
#if RIG_FW_SIM
    if (rig_is_sim_command(m->type)) {
        carry_out_sim(d, m);
        return;
    }
#endif
    uint8_t reason = rig_is_controller_command(m->type) ? carry_out_loop(d, m, now) : carry_out(d, m, now);
    apply_outputs(d, false); /* the cart is stopped or clamped before the answer goes out */
    if (d->state.report_due) {
        send_loop_report(d); /* the loop stopped, or began letting down: said before the answer */
    }
    if (reason != NO_ANSWER) {
        answer(d, m, reason);
    }
}

/* -- entry points ---------------------------------------------------------------- */

bool rig_device_init(rig_device *d, const rig_device_config *config, const rig_hal *hal)
{
    memset(d, 0, sizeof *d);
    if (!valid_config(config) || !complete_hal(hal)) {
        return false;
    }
    if (config->loop_rate_count != 0u
        && !rig_loop_init(&d->state.loop, config->counts_per_turn, config->travel_min_um, config->travel_max_um,
                          config->max_velocity_um_s, config->max_link_grace_ms)) {
        memset(d, 0, sizeof *d);
        return false; /* a loop cannot run on this travel (beyond +-2 m) */
    }
    d->hal = *hal;
    d->config = *config;
    rig_receiver_init(&d->rx);
    d->state.inside_travel = true;
    rig_board_diagnostics b;
    board_diagnostics(d, &b);
    if (b.reset_cause == RIG_RESET_MCU_WATCHDOG || b.reset_cause == RIG_RESET_FAULT_HANDLER) {
        d->state.faults = RIG_FAULT_DEVICE_RESET; /* the drive stays off until a host clears it */
    }
    apply_outputs(d, true);
    return true;
}

void rig_device_receive(rig_device *d, const uint8_t *data, size_t length)
{
    rig_decode_status status = RIG_DECODE_OK;
    rig_message m;
    for (size_t i = 0; i < length; i++) {
        if (rig_receiver_push(&d->rx, data[i], &status, &m) == RIG_RX_PAYLOAD) {
            handle(d, status, &m);
            apply_outputs(d, false);
        }
    }
}

static void send_telemetry(rig_device *d, const rig_sensors *reading)
{
    rig_message m;
    memset(&m, 0, sizeof m);
    m.type = RIG_TELEMETRY;
    rig_telemetry *t = &m.body.telemetry;
    t->device_time_us = reading->time_us;
    t->encoder_counts = encoder_reading(d, reading->encoder_counts);
    t->cart_position_um = reading->cart_position_um;
    t->cart_velocity_um_s = reading->cart_velocity_um_s;
    t->commanded_velocity_um_s = effective_velocity(&d->state);
    t->status = rig_device_status(d);
    t->faults = d->state.faults;
    send(d, &m);
}

static uint64_t earlier(uint64_t a, uint64_t b)
{
    return a < b ? a : b;
}

/* The watchdog (PROTOCOL.md 5.3): a trip, or while the balance loop runs its link grace. */
static void check_watchdog(rig_device *d, uint64_t now)
{
    rig_device_state *s = &d->state;
    rig_loop *loop = &s->loop;
    uint64_t watchdog_us = (uint64_t)d->config.watchdog_ms * 1000u;
    bool expired = s->watchdog_armed && now - s->last_command_us > watchdog_us;
    if (!loop_running(d)) {
        if (expired) {
            latch(d, RIG_FAULT_WATCHDOG);
            s->watchdog_armed = false;
        }
        return;
    }
    if (!expired) {
        loop->flags &= (uint8_t)~RIG_LOOP_FLAG_GRACE; /* a command came: the link is back */
        return;
    }
    if ((loop->flags & RIG_LOOP_FLAG_LINK_LOST) != 0u) {
        return; /* letting down on its own: the let-down ends the session */
    }
    loop->flags |= RIG_LOOP_FLAG_GRACE;
    if (now - s->last_command_us <= watchdog_us + (uint64_t)loop->link_grace_ms * 1000u) {
        return;
    }
    uint8_t needed = RIG_LOADED_SWING_UP | RIG_LOADED_LET_DOWN;
    if ((loop->loaded & needed) == needed && loop->phase != RIG_PHASE_LETTING_DOWN) {
        loop->flags |= RIG_LOOP_FLAG_LINK_LOST; /* the grace is over: a controlled stop */
        rig_loop_let_down(loop);
        s->report_due = true;
    } else if (loop->phase == RIG_PHASE_LETTING_DOWN && (loop->loaded & needed) == needed) {
        loop->flags |= RIG_LOOP_FLAG_LINK_LOST; /* letting down already: it goes on, then stops */
    } else {
        stop_loop(d, RIG_STOP_LINK_LOST);
    }
}

/* One tick of the balance loop at the grid point due (PROTOCOL.md 5.10): apply the
 * command computed at the last tick, read, track, supervise, estimate, compute. */
static void tick(rig_device *d, uint64_t now)
{
    rig_device_state *s = &d->state;
    rig_loop *loop = &s->loop;
    uint64_t late = now - s->next_tick_us;
    uint32_t spans = 1u;
    if (late >= loop->period_us) {
        uint64_t missed = late / loop->period_us;
        spans = missed >= RIG_LOOP_MAX_MISSED ? RIG_LOOP_MAX_MISSED + 1u : (uint32_t)missed + 1u;
        s->next_tick_us += missed * loop->period_us;
    }
    s->next_tick_us += loop->period_us;
    bool running = loop_running(d);
    if (running) {
        loop->applied_um_s = rig_loop_um_s(loop->u1);
        apply_outputs(d, false);
    }
    rig_sensors reading = read_sensors(d);
    s->tick_reading = reading;
    s->ticked = true;
    rig_loop_input in;
    rig_loop_measure(loop, encoder_reading(d, reading.encoder_counts), reading.cart_position_um,
                     reading.cart_velocity_um_s, &in);
    rig_loop_track(loop, &in, spans);
    if (!running) {
        return;
    }
    s->tick_reported = true;
    uint32_t missed = spans - 1u;
    loop->tick += spans;
    loop->overruns = (uint16_t)(loop->overruns + missed > 0xFFFFu ? 0xFFFFu : loop->overruns + missed);
    loop->missed_in_a_row = missed == 0u ? 0u : loop->missed_in_a_row + missed;
    uint8_t stop = RIG_STOP_NONE;
    bool changed = false;
    if (s->faults != 0u) {
        stop = RIG_STOP_FAULT;
    } else if (loop->missed_in_a_row >= RIG_LOOP_MAX_MISSED) {
        stop = RIG_STOP_OVERRUN;
    } else if (reading.cart_position_um < loop->low_um || reading.cart_position_um > loop->high_um) {
        stop = RIG_STOP_TRAVEL;
    } else {
        stop = rig_loop_step(loop, &in, spans, at_min(d, reading.cart_position_um), at_max(d, reading.cart_position_um),
                             &changed);
    }
    if (stop != RIG_STOP_NONE) {
        stop_loop(d, stop);
    } else if (changed) {
        s->report_due = true;
    }
}

uint64_t rig_device_poll(rig_device *d)
{
    rig_device_state *s = &d->state;
    const rig_hal *h = &d->hal;
    uint64_t now = h->now_us(h->ctx);
    uint64_t watchdog_us = (uint64_t)d->config.watchdog_ms * 1000u;
    s->ticked = false;
    s->tick_reported = false;

    check_watchdog(d, now);

    /* the press acts like EStop; while held, ClearFaults keeps ESTOP (the cause check) */
    bool pressed = h->estop_pressed(h->ctx);
    if (pressed && !s->estop_was_pressed) {
        estop(d);
    }
    s->estop_was_pressed = pressed;
    if (h->encoder_error(h->ctx)) {
        latch(d, RIG_FAULT_ENCODER);
    }
    if (!h->drive_ready(h->ctx)) {
        latch(d, RIG_FAULT_DRIVE);
    }

    int32_t x = read_sensors(d).cart_position_um;
    bool at_limit = at_min(d, x) || at_max(d, x);
    if (at_limit && s->inside_travel) {
        latch(d, RIG_FAULT_TRAVEL_LIMIT);
    }
    s->inside_travel = !at_limit;

    bool loaded = has_loop(d) && loop_loaded(&s->loop);
    if (loaded && now >= s->next_tick_us) {
        tick(d, now);
    }

    apply_outputs(d, s->output_pending); /* a failed write is written again */

    if (s->telemetry_rate_hz != 0u && now >= s->next_sample_us) {
        rig_sensors reading = s->ticked ? s->tick_reading : read_sensors(d);
        uint64_t off = reading.time_us >= s->next_sample_us ? reading.time_us - s->next_sample_us
                                                             : s->next_sample_us - reading.time_us;
        if (off > d->config.sample_window_us) {
            s->late_samples++;
        }
        send_telemetry(d, &reading);
        if (s->tick_reported) {
            send_loop_report(d); /* the tick whose sensors the sample carries */
        }
        /* the next grid point after the reading (or now, if the HAL latched it earlier):
         * missed ones are skipped, never caught up (5.7) */
        uint64_t read = reading.time_us > now ? reading.time_us : now;
        s->next_sample_us = (read / s->telemetry_period_us + 1u) * s->telemetry_period_us;
    }
    if (s->report_due) {
        send_loop_report(d);
    }

    uint64_t next = now + RIG_INPUT_PERIOD_US;
    if (s->telemetry_rate_hz != 0u) {
        next = earlier(next, s->next_sample_us);
    }
    if (s->watchdog_armed) {
        uint64_t grace_us = loop_running(d) ? (uint64_t)s->loop.link_grace_ms * 1000u : 0u;
        next = earlier(next, s->last_command_us + watchdog_us + 1u);
        if (grace_us != 0u && now > s->last_command_us + watchdog_us) {
            next = earlier(next, s->last_command_us + watchdog_us + grace_us + 1u);
        }
    }
    if (!s->engaged && now < s->release_until_us) {
        next = earlier(next, s->release_until_us);
    }
    if (loaded) {
        next = earlier(next, s->next_tick_us);
    }
    return next;
}

size_t rig_device_size(void)
{
    return sizeof(rig_device);
}

uint16_t rig_device_faults(const rig_device *d)
{
    return d->state.faults;
}

int32_t rig_device_commanded_velocity_um_s(const rig_device *d)
{
    return effective_velocity(&d->state);
}

uint16_t rig_device_telemetry_rate_hz(const rig_device *d)
{
    return d->state.telemetry_rate_hz;
}

int32_t rig_device_encoder_zero(const rig_device *d)
{
    return d->state.encoder_zero;
}

const rig_counters *rig_device_counters(const rig_device *d)
{
    return &d->rx.counters;
}

bool rig_device_drive_enabled(const rig_device *d)
{
    return d->state.out_enable;
}

bool rig_device_ticked(const rig_device *d)
{
    return d->state.ticked;
}

uint8_t rig_device_loop_phase(const rig_device *d)
{
    return d->state.loop.phase;
}

static bool loop_equal(const rig_loop *a, const rig_loop *b)
{
    return a->loaded == b->loaded && a->rate_hz == b->rate_hz && a->phase == b->phase && a->flags == b->flags
           && a->mode == b->mode && a->attempt == b->attempt && a->stop_reason == b->stop_reason
           && a->starting == b->starting && a->tick == b->tick && a->overruns == b->overruns
           && a->missed_in_a_row == b->missed_in_a_row && a->phase_ticks == b->phase_ticks
           && a->settled_ticks == b->settled_ticks && a->tracked == b->tracked && a->u1 == b->u1 && a->u2 == b->u2
           && a->applied_um_s == b->applied_um_s && a->last_x == b->last_x && a->last_alpha == b->last_alpha
           && memcmp(a->estimate, b->estimate, sizeof a->estimate) == 0
           && memcmp(a->tracking, b->tracking, sizeof a->tracking) == 0 && a->setpoint_q == b->setpoint_q
           && a->link_grace_ms == b->link_grace_ms && a->encoder_sign == b->encoder_sign;
}

bool rig_device_state_equal(const rig_device_state *a, const rig_device_state *b)
{
    return a->tx_seq == b->tx_seq && a->faults == b->faults && a->clamped == b->clamped
           && a->watchdog_armed == b->watchdog_armed && a->inside_travel == b->inside_travel
           && a->estop_was_pressed == b->estop_was_pressed
           && a->requested_velocity_um_s == b->requested_velocity_um_s
           && a->encoder_zero == b->encoder_zero && a->telemetry_rate_hz == b->telemetry_rate_hz
           && a->telemetry_period_us == b->telemetry_period_us
           && a->next_sample_us == b->next_sample_us && a->last_command_us == b->last_command_us
           && a->engaged == b->engaged && a->release_until_us == b->release_until_us
           && a->output_pending == b->output_pending && a->last_refresh_us == b->last_refresh_us
           && a->late_samples == b->late_samples && a->output_failures == b->output_failures
           && a->tx_frames_dropped == b->tx_frames_dropped
           && a->out_velocity_um_s == b->out_velocity_um_s && a->out_quick_stop == b->out_quick_stop
           && a->out_clamp == b->out_clamp && a->out_enable == b->out_enable && loop_equal(&a->loop, &b->loop)
           && a->next_tick_us == b->next_tick_us && a->report_due == b->report_due;
}
