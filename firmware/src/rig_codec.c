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
    case RIG_HELLO: case RIG_PING: case RIG_SET_VELOCITY: case RIG_CLAMP:
    case RIG_START_TELEMETRY: case RIG_STOP_TELEMETRY: case RIG_ZERO_ENCODER:
    case RIG_CLEAR_FAULTS: case RIG_ESTOP: case RIG_SIM_HOLD: case RIG_SIM_RELEASE:
    case RIG_SIM_FAULT:
        return true;
    default:
        return false;
    }
}

bool rig_is_sim_command(uint8_t type)
{
    return type == RIG_SIM_HOLD || type == RIG_SIM_RELEASE || type == RIG_SIM_FAULT;
}

#define HELLO_REPLY_FIXED 40u

/* The payload length of each fixed-size type; 0 for HelloReply (variable) and unknown codes. */
static size_t fixed_length(uint8_t type)
{
    switch (type) {
    case RIG_PING: case RIG_STOP_TELEMETRY: case RIG_ZERO_ENCODER: case RIG_CLEAR_FAULTS:
    case RIG_ESTOP: case RIG_SIM_RELEASE:
        return 3;
    case RIG_CLAMP: return 4;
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
    return rig_is_command(type) || type == RIG_HELLO_REPLY || type == RIG_TELEMETRY
           || type == RIG_ACK || type == RIG_NACK;
}

static bool valid_reason(uint8_t reason)
{
    return reason >= RIG_NACK_UNKNOWN_TYPE && reason <= RIG_NACK_CAUSE_PRESENT;
}

static bool valid_sim_fault_kind(uint8_t kind)
{
    return kind >= RIG_SIM_LINK_DOWN && kind <= RIG_SIM_ENCODER_ERROR;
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
    case RIG_HELLO_REPLY: return encode_hello_reply(&m->body.hello_reply, p);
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
    default: /* the empty-bodied commands */
        break;
    }
    return RIG_DECODE_OK;
}
