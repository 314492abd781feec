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
    /* a core without the balance loop must not announce one; the simulator's flag is the build's */
    if ((c->features & (RIG_FEATURE_CONTROLLER | RIG_FEATURE_SIMULATED)) != 0u) {
        return false;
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

static uint16_t features(const rig_device *d)
{
    return (uint16_t)(d->config.features | (RIG_FW_SIM ? RIG_FEATURE_SIMULATED : 0u));
}

/* -- outputs (PROTOCOL.md 5.8) ----------------------------------------------------- */

static int32_t effective_velocity(const rig_device_state *s)
{
    return (s->faults != 0u || s->clamped) ? 0 : s->requested_velocity_um_s;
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
#if RIG_FW_SIM
    if (d->hal.sim_status) {
        status |= (uint16_t)(d->hal.sim_status(d->hal.ctx) & RIG_STATUS_HELD);
    }
#endif
    return status;
}

/* Latch a fault: the quick stop follows in apply_outputs; no motion after it is cleared. */
static void latch(rig_device *d, uint16_t fault)
{
    d->state.faults |= fault;
    d->state.requested_velocity_um_s = 0;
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
        s->encoder_zero = read_sensors(d).encoder_counts;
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
    if ((!RIG_FW_SIM && rig_is_sim_command(m->type)) || rig_is_controller_command(m->type)) {
        /* known, not implemented here (no balance loop in this core): the length was
         * right, the fields are not looked at; a valid command (PROTOCOL.md 5.1 step 4) */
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
    uint8_t reason = carry_out(d, m, now);
    apply_outputs(d, false); /* the cart is stopped or clamped before the answer goes out */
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

uint64_t rig_device_poll(rig_device *d)
{
    rig_device_state *s = &d->state;
    const rig_hal *h = &d->hal;
    uint64_t now = h->now_us(h->ctx);
    uint64_t watchdog_us = (uint64_t)d->config.watchdog_ms * 1000u;

    if (s->watchdog_armed && now - s->last_command_us > watchdog_us) {
        latch(d, RIG_FAULT_WATCHDOG);
        s->watchdog_armed = false;
    }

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

    apply_outputs(d, s->output_pending); /* a failed write is written again */

    if (s->telemetry_rate_hz != 0u && now >= s->next_sample_us) {
        rig_sensors reading = read_sensors(d);
        uint64_t off = reading.time_us >= s->next_sample_us ? reading.time_us - s->next_sample_us
                                                             : s->next_sample_us - reading.time_us;
        if (off > d->config.sample_window_us) {
            s->late_samples++;
        }
        send_telemetry(d, &reading);
        /* the next grid point after the reading (or now, if the HAL latched it earlier):
         * missed ones are skipped, never caught up (5.7) */
        uint64_t read = reading.time_us > now ? reading.time_us : now;
        s->next_sample_us = (read / s->telemetry_period_us + 1u) * s->telemetry_period_us;
    }

    uint64_t next = now + RIG_INPUT_PERIOD_US;
    if (s->telemetry_rate_hz != 0u) {
        next = earlier(next, s->next_sample_us);
    }
    if (s->watchdog_armed) {
        next = earlier(next, s->last_command_us + watchdog_us + 1u);
    }
    if (!s->engaged && now < s->release_until_us) {
        next = earlier(next, s->release_until_us);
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
           && a->out_clamp == b->out_clamp && a->out_enable == b->out_enable;
}
