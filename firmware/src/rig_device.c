/* The device state machine of PROTOCOL.md section 5 (see rig_device.h). */
#include "rig_device.h"

#include <string.h>

#define US_PER_S 1000000u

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
        if (c->rates_hz[i] == 0u || US_PER_S % c->rates_hz[i] != 0u) {
            return false;
        }
    }
    return c->travel_min_um < c->travel_max_um && c->max_velocity_um_s > 0 && c->watchdog_ms > 0u;
}

static bool complete_hal(const rig_hal *h)
{
    return h->now_us && h->encoder_counts && h->encoder_error && h->cart_position_um
           && h->cart_velocity_um_s && h->estop_pressed && h->end_switch_min && h->end_switch_max
           && h->set_drive_velocity && h->set_quick_stop && h->set_clamp && h->uart_write;
}

/* -- outputs --------------------------------------------------------------------- */

static int32_t effective_velocity(const rig_device_state *s)
{
    return (s->faults != 0u || s->clamped) ? 0 : s->requested_velocity_um_s;
}

/* Tell the HAL what changed: quick stop and clamp before a new velocity. */
static void apply_outputs(rig_device *d, bool force)
{
    rig_device_state *s = &d->state;
    bool quick_stop = s->faults != 0u;
    int32_t velocity = effective_velocity(s);
    if (force || quick_stop != s->out_quick_stop) {
        s->out_quick_stop = quick_stop;
        d->hal.set_quick_stop(d->hal.ctx, quick_stop);
    }
    if (force || s->clamped != s->out_clamp) {
        s->out_clamp = s->clamped;
        d->hal.set_clamp(d->hal.ctx, s->clamped);
    }
    if (force || velocity != s->out_velocity_um_s) {
        s->out_velocity_um_s = velocity;
        d->hal.set_drive_velocity(d->hal.ctx, velocity);
    }
}

static void send(rig_device *d, rig_message *m)
{
    uint8_t payload[RIG_MAX_PAYLOAD];
    uint8_t frame[RIG_MAX_FRAME];
    m->seq = d->state.tx_seq;
    d->state.tx_seq = (uint16_t)(d->state.tx_seq + 1u);
    size_t length = rig_encode_payload(m, payload);
    size_t size = rig_frame_encode(payload, length, frame);
    if (size != 0u) {
        d->hal.uart_write(d->hal.ctx, frame, size);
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

/* -- state ----------------------------------------------------------------------- */

static int32_t encoder_reading(const rig_device *d)
{
    /* raw - zero in int32 arithmetic that wraps (no signed overflow) */
    uint32_t diff = (uint32_t)d->hal.encoder_counts(d->hal.ctx) - (uint32_t)d->state.encoder_zero;
    return diff <= 0x7FFFFFFFu ? (int32_t)diff : -(int32_t)(diff ^ 0xFFFFFFFFu) - 1;
}

uint16_t rig_device_status(const rig_device *d)
{
    uint16_t status = RIG_FW_SIM ? RIG_STATUS_SIMULATED : 0u;
    if (d->state.clamped) {
        status |= RIG_STATUS_CLAMPED;
    }
    if (d->state.telemetry_rate_hz != 0u) {
        status |= RIG_STATUS_TELEMETRY_ON;
    }
    if (d->state.faults == 0u) {
        status |= RIG_STATUS_DRIVE_ENABLED;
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
    int32_t x = d->hal.cart_position_um(d->hal.ctx);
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
    uint16_t cause = 0;
    if (d->hal.estop_pressed(d->hal.ctx)) {
        cause |= RIG_FAULT_ESTOP;
    }
    if (d->hal.encoder_error(d->hal.ctx)) {
        cause |= RIG_FAULT_ENCODER;
    }
    d->state.faults &= cause;
    return d->state.faults != 0u ? RIG_NACK_CAUSE_PRESENT : 0u;
}


#define NO_ANSWER 0xFFu

/* A valid command other than Hello (and other than the simulator's): carry it out.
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
        s->encoder_zero = d->hal.encoder_counts(d->hal.ctx);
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
    if (!RIG_FW_SIM && rig_is_sim_command(m->type)) {
        /* real firmware: the length was right, the fields are not looked at; valid */
        d->state.watchdog_armed = true;
        d->state.last_command_us = now;
        answer(d, m, RIG_NACK_UNSUPPORTED);
        return;
    }
    if (status != RIG_DECODE_OK) {
        answer(d, m, RIG_NACK_OUT_OF_RANGE);
        return;
    }
    if (m->type == RIG_HELLO) {
        d->state.watchdog_armed = false;
        send_hello_reply(d);
        return;
    }
    d->state.watchdog_armed = true;
    d->state.last_command_us = now;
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

static void send_telemetry(rig_device *d, uint64_t sample_us)
{
    rig_message m;
    memset(&m, 0, sizeof m);
    m.type = RIG_TELEMETRY;
    rig_telemetry *t = &m.body.telemetry;
    t->device_time_us = sample_us;
    t->encoder_counts = encoder_reading(d);
    t->cart_position_um = d->hal.cart_position_um(d->hal.ctx);
    t->cart_velocity_um_s = d->hal.cart_velocity_um_s(d->hal.ctx);
    t->commanded_velocity_um_s = effective_velocity(&d->state);
    t->status = rig_device_status(d);
    t->faults = d->state.faults;
    send(d, &m);
}

bool rig_device_poll(rig_device *d)
{
    rig_device_state *s = &d->state;
    uint64_t now = d->hal.now_us(d->hal.ctx);

    if (s->watchdog_armed && now - s->last_command_us > (uint64_t)d->config.watchdog_ms * 1000u) {
        latch(d, RIG_FAULT_WATCHDOG);
        s->watchdog_armed = false;
    }

    /* the press acts like EStop; while held, ClearFaults keeps ESTOP (the cause check) */
    bool pressed = d->hal.estop_pressed(d->hal.ctx);
    if (pressed && !s->estop_was_pressed) {
        estop(d);
    }
    s->estop_was_pressed = pressed;
    if (d->hal.encoder_error(d->hal.ctx)) {
        latch(d, RIG_FAULT_ENCODER);
    }

    int32_t x = d->hal.cart_position_um(d->hal.ctx);
    bool at_limit = at_min(d, x) || at_max(d, x);
    if (at_limit && s->inside_travel) {
        latch(d, RIG_FAULT_TRAVEL_LIMIT);
    }
    s->inside_travel = !at_limit;

    apply_outputs(d, false);

    if (s->telemetry_rate_hz != 0u && now >= s->next_sample_us) {
        if (now - s->next_sample_us >= RIG_TELEMETRY_MAX_LAG_US) {
            s->next_sample_us = now - now % s->telemetry_period_us;
        }
        send_telemetry(d, s->next_sample_us);
        s->next_sample_us += s->telemetry_period_us;
    }
    return s->telemetry_rate_hz != 0u && now >= s->next_sample_us;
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

bool rig_device_state_equal(const rig_device_state *a, const rig_device_state *b)
{
    return a->tx_seq == b->tx_seq && a->faults == b->faults && a->clamped == b->clamped
           && a->watchdog_armed == b->watchdog_armed && a->inside_travel == b->inside_travel
           && a->estop_was_pressed == b->estop_was_pressed
           && a->requested_velocity_um_s == b->requested_velocity_um_s
           && a->encoder_zero == b->encoder_zero && a->telemetry_rate_hz == b->telemetry_rate_hz
           && a->telemetry_period_us == b->telemetry_period_us
           && a->next_sample_us == b->next_sample_us && a->last_command_us == b->last_command_us
           && a->out_velocity_um_s == b->out_velocity_um_s && a->out_quick_stop == b->out_quick_stop
           && a->out_clamp == b->out_clamp;
}
