/* Message codec: rig_message <-> payload bytes, little-endian fixed point (see rig_protocol.h). */
#include "rig_protocol.h"

#include <string.h>

/* -- little-endian helpers ------------------------------------------------------- */

static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *p, uint32_t v)
{
    for (unsigned i = 0; i < 4u; i++) {
        p[i] = (uint8_t)(v >> (8u * i));
    }
}

static void put_u64(uint8_t *p, uint64_t v)
{
    for (unsigned i = 0; i < 8u; i++) {
        p[i] = (uint8_t)(v >> (8u * i));
    }
}

/* two's complement without implementation-defined conversions */
static void put_i32(uint8_t *p, int32_t v)
{
    put_u32(p, v < 0 ? (uint32_t)(-(v + 1)) ^ 0xFFFFFFFFu : (uint32_t)v);
}

static uint16_t get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | p[1] << 8);
}

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static uint64_t get_u64(const uint8_t *p)
{
    return (uint64_t)get_u32(p) | (uint64_t)get_u32(p + 4) << 32;
}

static int32_t get_i32(const uint8_t *p)
{
    uint32_t u = get_u32(p);
    return u <= 0x7FFFFFFFu ? (int32_t)u : -(int32_t)(u ^ 0xFFFFFFFFu) - 1;
}

/* -- type table ------------------------------------------------------------------ */

bool rig_is_command(uint8_t type)
{
    switch (type) {
    case RIG_HELLO: case RIG_PING: case RIG_GET_CAPABILITIES: case RIG_GET_DIAGNOSTICS:
    case RIG_SET_VELOCITY: case RIG_CLAMP: case RIG_START_TELEMETRY: case RIG_STOP_TELEMETRY:
    case RIG_ZERO_ENCODER: case RIG_CLEAR_FAULTS: case RIG_ESTOP: case RIG_SIM_HOLD:
    case RIG_SIM_RELEASE: case RIG_SIM_FAULT:
        return true;
    default:
        return rig_is_controller_command(type);
    }
}

bool rig_is_controller_command(uint8_t type)
{
    return type >= RIG_LOAD_GAIN && type <= RIG_LOAD_LET_DOWN;
}

bool rig_f32_finite(uint32_t bits)
{
    return (bits & 0x7F800000u) != 0x7F800000u;
}

bool rig_is_sim_command(uint8_t type)
{
    return type == RIG_SIM_HOLD || type == RIG_SIM_RELEASE || type == RIG_SIM_FAULT;
}

#define HELLO_REPLY_FIXED 40u
#define CAPABILITIES_FIXED 10u

/* The payload length of each fixed-size type; 0 for HelloReply and Capabilities (variable)
 * and unknown codes. */
static size_t fixed_length(uint8_t type)
{
    switch (type) {
    case RIG_PING: case RIG_STOP_TELEMETRY: case RIG_ZERO_ENCODER: case RIG_CLEAR_FAULTS:
    case RIG_ESTOP: case RIG_SIM_RELEASE: case RIG_GET_CAPABILITIES: case RIG_GET_DIAGNOSTICS:
        return 3;
    case RIG_LOAD_GAIN: return 25;
    case RIG_LOAD_ESTIMATOR: return 36;
    case RIG_LOAD_LIMITS: return 30;
    case RIG_LOAD_SWING_UP: return 62;
    case RIG_LOAD_LET_DOWN: return 27;
    case RIG_DIAGNOSTICS: return 51;
    case RIG_LOOP_REPORT: return 41;
    case RIG_CLAMP: case RIG_ARM: case RIG_DISARM: return 4;
    case RIG_HELLO: case RIG_START_TELEMETRY: return 5;
    case RIG_SET_VELOCITY: case RIG_SIM_HOLD: return 7;
    case RIG_SIM_FAULT: return 8;
    case RIG_TELEMETRY: return 31;
    case RIG_ACK: return 6;
    case RIG_NACK: return 7;
    default: return 0;
    }
}

static bool known_type(uint8_t type)
{
    return rig_is_command(type) || (type >= RIG_HELLO_REPLY && type <= RIG_LOOP_REPORT);
}

static bool valid_reason(uint8_t reason)
{
    return reason >= RIG_NACK_UNKNOWN_TYPE && reason <= RIG_NACK_INCOMPLETE;
}

static bool valid_sim_fault_kind(uint8_t kind)
{
    return kind >= RIG_SIM_LINK_DOWN && kind <= RIG_SIM_DRIVE_FAULT;
}

static bool valid_loop_report(uint8_t phase, uint8_t flags, uint8_t stop_reason)
{
    return phase <= RIG_PHASE_LETTING_DOWN && (flags & ~(RIG_LOOP_FLAG_GRACE | RIG_LOOP_FLAG_LINK_LOST)) == 0u
           && stop_reason <= RIG_STOP_LET_DOWN;
}

static bool finite_all(const uint32_t *bits, unsigned count)
{
    for (unsigned i = 0; i < count; i++) {
        if (!rig_f32_finite(bits[i])) {
            return false;
        }
    }
    return true;
}

/* The f32 words of a payload at `offset`, `count` of them, all finite? */
static bool finite_at(const uint8_t *p, unsigned offset, unsigned count)
{
    for (unsigned i = 0; i < count; i++) {
        if (!rig_f32_finite(get_u32(p + offset + 4u * i))) {
            return false;
        }
    }
    return true;
}

/* ASCII 0x01-0x7F, then only NULs. */
static bool valid_firmware_id(const uint8_t *id)
{
    bool ended = false;
    for (unsigned i = 0; i < RIG_FIRMWARE_ID_SIZE; i++) {
        if (id[i] == 0u) {
            ended = true;
        } else if (ended || id[i] > 0x7Fu) {
            return false;
        }
    }
    return true;
}

/* -- encoding -------------------------------------------------------------------- */

static size_t encode_hello_reply(const rig_hello_reply *r, uint8_t *p)
{
    uint8_t id[RIG_FIRMWARE_ID_SIZE];
    memcpy(id, r->firmware_id, sizeof id);
    if (r->rate_count > RIG_MAX_TELEMETRY_RATES || !valid_firmware_id(id)) {
        return 0;
    }
    put_u16(p + 3, r->protocol_version);
    memcpy(p + 5, id, sizeof id);
    put_u32(p + 21, r->counts_per_turn);
    put_i32(p + 25, r->travel_min_um);
    put_i32(p + 29, r->travel_max_um);
    put_i32(p + 33, r->max_velocity_um_s);
    put_u16(p + 37, r->watchdog_ms);
    p[39] = r->rate_count;
    for (unsigned i = 0; i < r->rate_count; i++) {
        put_u16(p + HELLO_REPLY_FIXED + 2u * i, r->rates_hz[i]);
    }
    return HELLO_REPLY_FIXED + 2u * r->rate_count;
}

static size_t encode_capabilities(const rig_capabilities *c, uint8_t *p)
{
    if (c->rate_count > RIG_MAX_LOOP_RATES) {
        return 0;
    }
    put_u16(p + 3, c->acked_seq);
    put_u16(p + 5, c->features);
    put_u16(p + 7, c->max_link_grace_ms);
    p[9] = c->rate_count;
    for (unsigned i = 0; i < c->rate_count; i++) {
        put_u16(p + CAPABILITIES_FIXED + 2u * i, c->rates_hz[i]);
    }
    return CAPABILITIES_FIXED + 2u * c->rate_count;
}

static bool encode_controller(const rig_message *m, uint8_t *p)
{
    switch (m->type) {
    case RIG_LOAD_GAIN:
        if (!finite_all(m->body.load_gain.gain_bits, RIG_GAINS)) {
            return false;
        }
        put_u16(p + 3, m->body.load_gain.rate_hz);
        for (unsigned i = 0; i < RIG_GAINS; i++) {
            put_u32(p + 5u + 4u * i, m->body.load_gain.gain_bits[i]);
        }
        return true;
    case RIG_LOAD_ESTIMATOR: {
        const uint32_t *f = m->body.load_estimator.transition_bits;
        const uint32_t *c = m->body.load_estimator.correction_bits;
        uint32_t g = m->body.load_estimator.input_gain_bits;
        if (m->body.load_estimator.row >= RIG_ESTIMATOR_ROWS || !finite_all(f, 4) || !finite_all(c, 3)
            || !rig_f32_finite(g)) {
            return false;
        }
        p[3] = m->body.load_estimator.row;
        for (unsigned i = 0; i < 4u; i++) {
            put_u32(p + 4u + 4u * i, f[i]);
        }
        put_u32(p + 20, g);
        for (unsigned i = 0; i < 3u; i++) {
            put_u32(p + 24u + 4u * i, c[i]);
        }
        return true;
    }
    case RIG_LOAD_LIMITS: {
        const rig_load_limits *l = &m->body.load_limits;
        if ((l->encoder_sign != 1 && l->encoder_sign != -1) || !rig_f32_finite(l->tracking_gain_bits)) {
            return false;
        }
        put_i32(p + 3, l->setpoint_um);
        put_i32(p + 7, l->angle_limit_urad);
        put_i32(p + 11, l->travel_margin_um);
        put_i32(p + 15, l->velocity_clip_um_s);
        put_i32(p + 19, l->innovation_limit_urad);
        put_u16(p + 23, l->link_grace_ms);
        p[25] = l->encoder_sign == 1 ? 0x01u : 0xFFu;
        put_u32(p + 26, l->tracking_gain_bits);
        return true;
    }
    case RIG_LOAD_SWING_UP: {
        const rig_load_swing_up *w = &m->body.load_swing_up;
        if (!finite_all(w->f32_bits, RIG_SWING_UP_F32)) {
            return false;
        }
        for (unsigned i = 0; i < RIG_SWING_UP_F32; i++) {
            put_u32(p + 3u + 4u * i, w->f32_bits[i]);
        }
        put_u16(p + 59, w->timeout_ms);
        p[61] = w->max_attempts;
        return true;
    }
    case RIG_LOAD_LET_DOWN: {
        const rig_load_let_down *w = &m->body.load_let_down;
        if (!finite_all(w->f32_bits, RIG_LET_DOWN_F32)) {
            return false;
        }
        for (unsigned i = 0; i < RIG_LET_DOWN_F32; i++) {
            put_u32(p + 3u + 4u * i, w->f32_bits[i]);
        }
        put_u16(p + 23, w->timeout_ms);
        put_u16(p + 25, w->settle_ms);
        return true;
    }
    case RIG_ARM:
        if (m->body.arm.mode > RIG_ARM_SWING_UP) {
            return false;
        }
        p[3] = m->body.arm.mode;
        return true;
    default: /* Disarm */
        if (m->body.disarm.mode > RIG_DISARM_LET_DOWN) {
            return false;
        }
        p[3] = m->body.disarm.mode;
        return true;
    }
}

size_t rig_encode_payload(const rig_message *m, uint8_t payload[RIG_MAX_PAYLOAD])
{
    uint8_t *p = payload;
    size_t length = fixed_length(m->type);
    p[0] = m->type;
    put_u16(p + 1, m->seq);
    switch (m->type) {
    case RIG_HELLO: put_u16(p + 3, m->body.hello.protocol_version); break;
    case RIG_PING: case RIG_STOP_TELEMETRY: case RIG_ZERO_ENCODER: case RIG_CLEAR_FAULTS:
    case RIG_ESTOP: case RIG_SIM_RELEASE:
        break;
    case RIG_SET_VELOCITY: put_i32(p + 3, m->body.set_velocity.velocity_um_s); break;
    case RIG_CLAMP: p[3] = m->body.clamp.clamped ? 1u : 0u; break;
    case RIG_START_TELEMETRY: put_u16(p + 3, m->body.start_telemetry.rate_hz); break;
    case RIG_SIM_HOLD: put_i32(p + 3, m->body.sim_hold.angle_urad); break;
    case RIG_SIM_FAULT:
        if (!valid_sim_fault_kind(m->body.sim_fault.kind)) {
            return 0;
        }
        p[3] = m->body.sim_fault.kind;
        put_i32(p + 4, m->body.sim_fault.value_micro);
        break;
    case RIG_GET_CAPABILITIES: case RIG_GET_DIAGNOSTICS:
        break;
    case RIG_LOAD_GAIN: case RIG_LOAD_ESTIMATOR: case RIG_LOAD_LIMITS: case RIG_LOAD_SWING_UP:
    case RIG_LOAD_LET_DOWN: case RIG_ARM: case RIG_DISARM:
        if (!encode_controller(m, p)) {
            return 0;
        }
        break;
    case RIG_HELLO_REPLY: return encode_hello_reply(&m->body.hello_reply, p);
    case RIG_CAPABILITIES: return encode_capabilities(&m->body.capabilities, p);
    case RIG_DIAGNOSTICS: {
        const rig_diagnostics *g = &m->body.diagnostics;
        if (g->reset_cause > RIG_RESET_FAULT_HANDLER) {
            return 0;
        }
        put_u16(p + 3, g->acked_seq);
        p[5] = g->reset_cause;
        p[6] = g->reset_exception;
        for (unsigned i = 0; i < RIG_DIAGNOSTIC_COUNTERS; i++) {
            put_u32(p + 7u + 4u * i, g->counter[i]);
        }
        break;
    }
    case RIG_LOOP_REPORT: {
        const rig_loop_report *r = &m->body.loop_report;
        if (!valid_loop_report(r->phase, r->flags, r->stop_reason)) {
            return 0;
        }
        put_u64(p + 3, r->device_time_us);
        put_u32(p + 11, r->tick);
        put_i32(p + 15, r->applied_velocity_um_s);
        put_i32(p + 19, r->x_um);
        put_i32(p + 23, r->x_dot_um_s);
        put_i32(p + 27, r->alpha_urad);
        put_i32(p + 31, r->alpha_dot_urad_s);
        put_u16(p + 35, r->overruns);
        p[37] = r->phase;
        p[38] = r->flags;
        p[39] = r->attempt;
        p[40] = r->stop_reason;
        break;
    }
    case RIG_TELEMETRY: {
        const rig_telemetry *t = &m->body.telemetry;
        put_u64(p + 3, t->device_time_us);
        put_i32(p + 11, t->encoder_counts);
        put_i32(p + 15, t->cart_position_um);
        put_i32(p + 19, t->cart_velocity_um_s);
        put_i32(p + 23, t->commanded_velocity_um_s);
        put_u16(p + 27, t->status);
        put_u16(p + 29, t->faults);
        break;
    }
    case RIG_ACK:
        put_u16(p + 3, m->body.ack.acked_seq);
        p[5] = m->body.ack.acked_type;
        break;
    case RIG_NACK:
        if (!valid_reason(m->body.nack.reason)) {
            return 0;
        }
        put_u16(p + 3, m->body.nack.acked_seq);
        p[5] = m->body.nack.acked_type;
        p[6] = m->body.nack.reason;
        break;
    default:
        return 0;
    }
    return length;
}

/* -- decoding -------------------------------------------------------------------- */

static rig_decode_status decode_hello_reply(const uint8_t *p, size_t length, rig_hello_reply *r)
{
    if (length < HELLO_REPLY_FIXED) {
        return RIG_DECODE_BAD_LENGTH;
    }
    uint8_t count = p[39];
    if (count > RIG_MAX_TELEMETRY_RATES) {
        return RIG_DECODE_BAD_VALUE; /* as the host: before the length, which n decides */
    }
    if (length != HELLO_REPLY_FIXED + 2u * count) {
        return RIG_DECODE_BAD_LENGTH;
    }
    if (!valid_firmware_id(p + 5)) {
        return RIG_DECODE_BAD_VALUE;
    }
    r->protocol_version = get_u16(p + 3);
    memcpy(r->firmware_id, p + 5, RIG_FIRMWARE_ID_SIZE);
    r->counts_per_turn = get_u32(p + 21);
    r->travel_min_um = get_i32(p + 25);
    r->travel_max_um = get_i32(p + 29);
    r->max_velocity_um_s = get_i32(p + 33);
    r->watchdog_ms = get_u16(p + 37);
    r->rate_count = count;
    for (unsigned i = 0; i < RIG_MAX_TELEMETRY_RATES; i++) {
        r->rates_hz[i] = i < count ? get_u16(p + HELLO_REPLY_FIXED + 2u * i) : 0u;
    }
    return RIG_DECODE_OK;
}

static rig_decode_status decode_capabilities(const uint8_t *p, size_t length, rig_capabilities *c)
{
    if (length < CAPABILITIES_FIXED) {
        return RIG_DECODE_BAD_LENGTH;
    }
    uint8_t count = p[9];
    if (count > RIG_MAX_LOOP_RATES) {
        return RIG_DECODE_BAD_VALUE; /* as HelloReply: before the length, which n decides */
    }
    if (length != CAPABILITIES_FIXED + 2u * count) {
        return RIG_DECODE_BAD_LENGTH;
    }
    c->acked_seq = get_u16(p + 3);
    c->features = get_u16(p + 5);
    c->max_link_grace_ms = get_u16(p + 7);
    c->rate_count = count;
    for (unsigned i = 0; i < RIG_MAX_LOOP_RATES; i++) {
        c->rates_hz[i] = i < count ? get_u16(p + CAPABILITIES_FIXED + 2u * i) : 0u;
    }
    return RIG_DECODE_OK;
}

static rig_decode_status decode_controller(const uint8_t *p, rig_message *m)
{
    switch (m->type) {
    case RIG_LOAD_GAIN:
        if (!finite_at(p, 5, RIG_GAINS)) {
            return RIG_DECODE_BAD_VALUE;
        }
        m->body.load_gain.rate_hz = get_u16(p + 3);
        for (unsigned i = 0; i < RIG_GAINS; i++) {
            m->body.load_gain.gain_bits[i] = get_u32(p + 5u + 4u * i);
        }
        break;
    case RIG_LOAD_ESTIMATOR:
        if (!finite_at(p, 4, 8) || p[3] >= RIG_ESTIMATOR_ROWS) {
            return RIG_DECODE_BAD_VALUE;
        }
        m->body.load_estimator.row = p[3];
        for (unsigned i = 0; i < 4u; i++) {
            m->body.load_estimator.transition_bits[i] = get_u32(p + 4u + 4u * i);
        }
        m->body.load_estimator.input_gain_bits = get_u32(p + 20);
        for (unsigned i = 0; i < 3u; i++) {
            m->body.load_estimator.correction_bits[i] = get_u32(p + 24u + 4u * i);
        }
        break;
    case RIG_LOAD_LIMITS: {
        rig_load_limits *l = &m->body.load_limits;
        if (!finite_at(p, 26, 1) || (p[25] != 0x01u && p[25] != 0xFFu)) {
            return RIG_DECODE_BAD_VALUE;
        }
        l->setpoint_um = get_i32(p + 3);
        l->angle_limit_urad = get_i32(p + 7);
        l->travel_margin_um = get_i32(p + 11);
        l->velocity_clip_um_s = get_i32(p + 15);
        l->innovation_limit_urad = get_i32(p + 19);
        l->link_grace_ms = get_u16(p + 23);
        l->encoder_sign = p[25] == 0x01u ? 1 : -1;
        l->tracking_gain_bits = get_u32(p + 26);
        break;
    }
    case RIG_LOAD_SWING_UP:
        if (!finite_at(p, 3, RIG_SWING_UP_F32)) {
            return RIG_DECODE_BAD_VALUE;
        }
        for (unsigned i = 0; i < RIG_SWING_UP_F32; i++) {
            m->body.load_swing_up.f32_bits[i] = get_u32(p + 3u + 4u * i);
        }
        m->body.load_swing_up.timeout_ms = get_u16(p + 59);
        m->body.load_swing_up.max_attempts = p[61];
        break;
    case RIG_LOAD_LET_DOWN:
        if (!finite_at(p, 3, RIG_LET_DOWN_F32)) {
            return RIG_DECODE_BAD_VALUE;
        }
        for (unsigned i = 0; i < RIG_LET_DOWN_F32; i++) {
            m->body.load_let_down.f32_bits[i] = get_u32(p + 3u + 4u * i);
        }
        m->body.load_let_down.timeout_ms = get_u16(p + 23);
        m->body.load_let_down.settle_ms = get_u16(p + 25);
        break;
    case RIG_ARM:
        if (p[3] > RIG_ARM_SWING_UP) {
            return RIG_DECODE_BAD_VALUE;
        }
        m->body.arm.mode = p[3];
        break;
    default: /* Disarm */
        if (p[3] > RIG_DISARM_LET_DOWN) {
            return RIG_DECODE_BAD_VALUE;
        }
        m->body.disarm.mode = p[3];
        break;
    }
    return RIG_DECODE_OK;
}

rig_decode_status rig_decode_payload(const uint8_t *p, size_t length, rig_message *m)
{
    if (length < RIG_HEADER_SIZE) {
        return RIG_DECODE_NO_HEADER;
    }
    m->type = p[0];
    m->seq = get_u16(p + 1);
    if (!known_type(m->type)) {
        return RIG_DECODE_UNKNOWN_TYPE;
    }
    if (m->type == RIG_HELLO_REPLY) {
        return decode_hello_reply(p, length, &m->body.hello_reply);
    }
    if (m->type == RIG_CAPABILITIES) {
        return decode_capabilities(p, length, &m->body.capabilities);
    }
    if (length != fixed_length(m->type)) {
        return RIG_DECODE_BAD_LENGTH;
    }
    switch (m->type) {
    case RIG_HELLO: m->body.hello.protocol_version = get_u16(p + 3); break;
    case RIG_SET_VELOCITY: m->body.set_velocity.velocity_um_s = get_i32(p + 3); break;
    case RIG_CLAMP:
        if (p[3] > 1u) {
            return RIG_DECODE_BAD_VALUE;
        }
        m->body.clamp.clamped = p[3] == 1u;
        break;
    case RIG_START_TELEMETRY: m->body.start_telemetry.rate_hz = get_u16(p + 3); break;
    case RIG_SIM_HOLD: m->body.sim_hold.angle_urad = get_i32(p + 3); break;
    case RIG_SIM_FAULT:
        if (!valid_sim_fault_kind(p[3])) {
            return RIG_DECODE_BAD_VALUE;
        }
        m->body.sim_fault.kind = p[3];
        m->body.sim_fault.value_micro = get_i32(p + 4);
        break;
    case RIG_TELEMETRY: {
        rig_telemetry *t = &m->body.telemetry;
        t->device_time_us = get_u64(p + 3);
        t->encoder_counts = get_i32(p + 11);
        t->cart_position_um = get_i32(p + 15);
        t->cart_velocity_um_s = get_i32(p + 19);
        t->commanded_velocity_um_s = get_i32(p + 23);
        t->status = get_u16(p + 27);
        t->faults = get_u16(p + 29);
        break;
    }
    case RIG_ACK:
        m->body.ack.acked_seq = get_u16(p + 3);
        m->body.ack.acked_type = p[5];
        break;
    case RIG_NACK:
        if (!valid_reason(p[6])) {
            return RIG_DECODE_BAD_VALUE;
        }
        m->body.nack.acked_seq = get_u16(p + 3);
        m->body.nack.acked_type = p[5];
        m->body.nack.reason = p[6];
        break;
    case RIG_LOAD_GAIN: case RIG_LOAD_ESTIMATOR: case RIG_LOAD_LIMITS: case RIG_LOAD_SWING_UP:
    case RIG_LOAD_LET_DOWN: case RIG_ARM: case RIG_DISARM:
        return decode_controller(p, m);
    case RIG_DIAGNOSTICS: {
        rig_diagnostics *g = &m->body.diagnostics;
        if (p[5] > RIG_RESET_FAULT_HANDLER) {
            return RIG_DECODE_BAD_VALUE;
        }
        g->acked_seq = get_u16(p + 3);
        g->reset_cause = p[5];
        g->reset_exception = p[6];
        for (unsigned i = 0; i < RIG_DIAGNOSTIC_COUNTERS; i++) {
            g->counter[i] = get_u32(p + 7u + 4u * i);
        }
        break;
    }
    case RIG_LOOP_REPORT: {
        rig_loop_report *r = &m->body.loop_report;
        if (!valid_loop_report(p[37], p[38], p[40])) {
            return RIG_DECODE_BAD_VALUE;
        }
        r->device_time_us = get_u64(p + 3);
        r->tick = get_u32(p + 11);
        r->applied_velocity_um_s = get_i32(p + 15);
        r->x_um = get_i32(p + 19);
        r->x_dot_um_s = get_i32(p + 23);
        r->alpha_urad = get_i32(p + 27);
        r->alpha_dot_urad_s = get_i32(p + 31);
        r->overruns = get_u16(p + 35);
        r->phase = p[37];
        r->flags = p[38];
        r->attempt = p[39];
        r->stop_reason = p[40];
        break;
    }
    default: /* the empty-bodied commands */
        break;
    }
    return RIG_DECODE_OK;
}
