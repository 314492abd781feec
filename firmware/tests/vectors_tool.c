/*
 * The C codec, receiver and device driven line by line from stdin, for
 * tests/firmware/test_c_vectors.py, which feeds it firmware_protocol/vectors.json.
 *
 *   encode <type> <seq> name=raw ...   ->  payload <hex> frame <hex>   (or: error)
 *   decode <hex>                       ->  one "msg" line per checked payload, then
 *                                          "counters name=n ..." of a fresh receiver
 *   device <hex>                       ->  one "msg" line per frame a fresh device sends
 *                                          (vectors.json's device configuration) within
 *                                          1 ms of receiving the bytes at time 0
 *   crc <hex>                          ->  crc <8 hex digits>
 *
 * Every answer ends with a line "end". A "msg" line is
 *   msg <ok|no_header|unknown_type|bad_length|bad_value> <type> <seq> name=raw ...
 * with the fields (raw wire integers, the names of vectors.json) only when ok;
 * firmware_id is printed as hex, telemetry_rates_hz and the other lists as comma lists,
 * f32 values as their bit patterns (decimal u32). Host only.
 */
#define _POSIX_C_SOURCE 200809L /* strnlen, strtok_r */

#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fake_board.h"
#include "rig_crc32.h"
#include "rig_device.h"
#include "rig_frame.h"
#include "rig_protocol.h"

#define LINE_MAX 8192

static size_t parse_hex(const char *text, uint8_t *out, size_t max)
{
    size_t n = 0;
    while (text[0] && text[1] && n < max) {
        unsigned v;
        if (sscanf(text, "%2x", &v) != 1) {
            break;
        }
        out[n++] = (uint8_t)v;
        text += 2;
    }
    return n;
}

static void print_hex(const uint8_t *data, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        printf("%02x", data[i]);
    }
}

static void print_list_u32(const char *name, const uint32_t *values, unsigned count)
{
    printf(" %s=", name);
    for (unsigned i = 0; i < count; i++) {
        printf("%s%" PRIu32, i ? "," : "", values[i]);
    }
}

static void print_list_u16(const char *name, const uint16_t *values, unsigned count)
{
    printf(" %s=", name);
    for (unsigned i = 0; i < count; i++) {
        printf("%s%u", i ? "," : "", values[i]);
    }
}

static const char *status_name(rig_decode_status s)
{
    switch (s) {
    case RIG_DECODE_OK: return "ok";
    case RIG_DECODE_NO_HEADER: return "no_header";
    case RIG_DECODE_UNKNOWN_TYPE: return "unknown_type";
    case RIG_DECODE_BAD_LENGTH: return "bad_length";
    case RIG_DECODE_BAD_VALUE: return "bad_value";
    }
    return "?";
}

/* LoadSwingUp's and LoadLetDown's f32 fields by name, in wire order (firmware_protocol/codec.py). */
static const char *const swing_up_names[RIG_SWING_UP_F32] = {
    "stiffness_per_s2",
    "inverse_drive_s",
    "acceleration_m_s2",
    "energy_gain_per_rad2_s2",
    "energy_target_rad2_s2",
    "position_gain_per_s2",
    "velocity_gain_per_s",
    "velocity_limit_m_s",
    "kick_energy_rad2_s2",
    "rest_rate_rad_s",
    "energy_limit_rad2_s2",
    "catch_angle_rad",
    "catch_rate_rad_s",
    "catch_energy_band_rad2_s2",
};
static const char *const let_down_names[RIG_LET_DOWN_F32] = {
    "damping_m_s2_per_rad_s",
    "position_gain_per_s2",
    "velocity_gain_per_s",
    "hanging_energy_rad2_s2",
    "still_velocity_m_s",
};

static void print_message(rig_decode_status status, const rig_message *m)
{
    printf("msg %s %u %u", status_name(status), m->type, m->seq);
    if (status != RIG_DECODE_OK) {
        printf("\n");
        return;
    }
    switch (m->type) {
    case RIG_HELLO: printf(" protocol_version=%u", m->body.hello.protocol_version); break;
    case RIG_SET_VELOCITY: printf(" velocity_m_s=%" PRId32, m->body.set_velocity.velocity_um_s); break;
    case RIG_CLAMP: printf(" clamped=%d", m->body.clamp.clamped ? 1 : 0); break;
    case RIG_START_TELEMETRY: printf(" rate_hz=%u", m->body.start_telemetry.rate_hz); break;
    case RIG_SIM_HOLD: printf(" angle_rad=%" PRId32, m->body.sim_hold.angle_urad); break;
    case RIG_SIM_FAULT:
        printf(" kind=%u value=%" PRId32, m->body.sim_fault.kind, m->body.sim_fault.value_micro);
        break;
    case RIG_HELLO_REPLY: {
        const rig_hello_reply *r = &m->body.hello_reply;
        size_t id_length = strnlen(r->firmware_id, RIG_FIRMWARE_ID_SIZE);
        printf(" protocol_version=%u firmware_id=", r->protocol_version);
        print_hex((const uint8_t *)r->firmware_id, id_length);
        printf(" counts_per_turn=%" PRIu32 " travel_min_m=%" PRId32 " travel_max_m=%" PRId32
               " max_velocity_m_s=%" PRId32 " watchdog_s=%u telemetry_rates_hz=",
               r->counts_per_turn, r->travel_min_um, r->travel_max_um, r->max_velocity_um_s,
               r->watchdog_ms);
        for (unsigned i = 0; i < r->rate_count; i++) {
            printf("%s%u", i ? "," : "", r->rates_hz[i]);
        }
        break;
    }
    case RIG_TELEMETRY: {
        const rig_telemetry *t = &m->body.telemetry;
        printf(" device_time_us=%" PRIu64 " encoder_counts=%" PRId32 " cart_position_m=%" PRId32
               " cart_velocity_m_s=%" PRId32 " commanded_velocity_m_s=%" PRId32 " status=%u faults=%u",
               t->device_time_us, t->encoder_counts, t->cart_position_um, t->cart_velocity_um_s,
               t->commanded_velocity_um_s, t->status, t->faults);
        break;
    }
    case RIG_ACK: printf(" acked_seq=%u acked_type=%u", m->body.ack.acked_seq, m->body.ack.acked_type); break;
    case RIG_NACK:
        printf(" acked_seq=%u acked_type=%u reason=%u", m->body.nack.acked_seq, m->body.nack.acked_type,
               m->body.nack.reason);
        break;
    case RIG_LOAD_GAIN:
        printf(" rate_hz=%u", m->body.load_gain.rate_hz);
        print_list_u32("gain", m->body.load_gain.gain_bits, RIG_GAINS);
        break;
    case RIG_LOAD_ESTIMATOR:
        printf(" row=%u", m->body.load_estimator.row);
        print_list_u32("transition", m->body.load_estimator.transition_bits, 4);
        printf(" input_gain=%" PRIu32, m->body.load_estimator.input_gain_bits);
        print_list_u32("correction", m->body.load_estimator.correction_bits, 3);
        break;
    case RIG_LOAD_LIMITS: {
        const rig_load_limits *l = &m->body.load_limits;
        printf(" setpoint_m=%" PRId32 " angle_limit_rad=%" PRId32 " travel_margin_m=%" PRId32
               " velocity_clip_m_s=%" PRId32 " innovation_limit_rad=%" PRId32 " link_grace_s=%u encoder_sign=%d"
               " tracking_gain=%" PRIu32,
               l->setpoint_um, l->angle_limit_urad, l->travel_margin_um, l->velocity_clip_um_s,
               l->innovation_limit_urad, l->link_grace_ms, l->encoder_sign, l->tracking_gain_bits);
        break;
    }
    case RIG_LOAD_SWING_UP: {
        const rig_load_swing_up *w = &m->body.load_swing_up;
        for (unsigned i = 0; i < RIG_SWING_UP_F32; i++) {
            printf(" %s=%" PRIu32, swing_up_names[i], w->f32_bits[i]);
        }
        printf(" timeout_s=%u max_attempts=%u", w->timeout_ms, w->max_attempts);
        break;
    }
    case RIG_LOAD_LET_DOWN: {
        const rig_load_let_down *w = &m->body.load_let_down;
        for (unsigned i = 0; i < RIG_LET_DOWN_F32; i++) {
            printf(" %s=%" PRIu32, let_down_names[i], w->f32_bits[i]);
        }
        printf(" timeout_s=%u settle_s=%u", w->timeout_ms, w->settle_ms);
        break;
    }
    case RIG_ARM: printf(" mode=%u", m->body.arm.mode); break;
    case RIG_DISARM: printf(" mode=%u", m->body.disarm.mode); break;
    case RIG_CAPABILITIES: {
        const rig_capabilities *c = &m->body.capabilities;
        printf(" acked_seq=%u features=%u max_link_grace_s=%u", c->acked_seq, c->features, c->max_link_grace_ms);
        print_list_u16("loop_rates_hz", c->rates_hz, c->rate_count);
        break;
    }
    case RIG_DIAGNOSTICS: {
        const rig_diagnostics *g = &m->body.diagnostics;
        static const char *const names[RIG_DIAGNOSTIC_COUNTERS] = {
            "watchdog_resets", "uart_errors", "rx_overruns", "rx_frame_errors", "tx_frames_dropped",
            "late_samples", "output_failures", "worst_loop_us", "worst_loop_cycles", "worst_tick_us",
            "worst_tick_cycles",
        };
        printf(" acked_seq=%u reset_cause=%u reset_exception=%u", g->acked_seq, g->reset_cause, g->reset_exception);
        for (unsigned i = 0; i < RIG_DIAGNOSTIC_COUNTERS; i++) {
            printf(" %s=%" PRIu32, names[i], g->counter[i]);
        }
        break;
    }
    case RIG_LOOP_REPORT: {
        const rig_loop_report *r = &m->body.loop_report;
        printf(" device_time_us=%" PRIu64 " tick=%" PRIu32 " applied_velocity_m_s=%" PRId32 " x_m=%" PRId32
               " x_dot_m_s=%" PRId32 " alpha_rad=%" PRId32 " alpha_dot_rad_s=%" PRId32 " overruns=%u phase=%u"
               " flags=%u attempt=%u stop_reason=%u",
               r->device_time_us, r->tick, r->applied_velocity_um_s, r->x_um, r->x_dot_um_s, r->alpha_urad,
               r->alpha_dot_urad_s, r->overruns, r->phase, r->flags, r->attempt, r->stop_reason);
        break;
    }
    default: break;
    }
    printf("\n");
}

/* Parse a comma list of unsigned numbers into `out` (at most `max`); returns the count,
 * or max + 1 if there were more. */
static unsigned parse_list(const char *value, uint32_t *out, unsigned max)
{
    unsigned n = 0;
    const char *p = value;
    while (*p) {
        if (n >= max) {
            return max + 1u;
        }
        out[n++] = (uint32_t)strtoul(p, (char **)&p, 10);
        if (*p == ',') {
            p++;
        }
    }
    return n;
}

static void print_counters(const rig_counters *c)
{
    printf("counters frames_ok=%" PRIu32 " crc_errors=%" PRIu32 " cobs_errors=%" PRIu32
           " oversized=%" PRIu32 " too_short=%" PRIu32 " bytes_discarded=%" PRIu32 " resyncs=%" PRIu32
           " messages_ok=%" PRIu32 " unknown_type=%" PRIu32 " bad_length=%" PRIu32 " bad_value=%" PRIu32
           " sequence_gaps=%" PRIu32 " sequence_restarts=%" PRIu32 "\n",
           c->frames_ok, c->crc_errors, c->cobs_errors, c->oversized, c->too_short, c->bytes_discarded,
           c->resyncs, c->messages_ok, c->unknown_type, c->bad_length, c->bad_value, c->sequence_gaps,
           c->sequence_restarts);
}

/* -- encode ---------------------------------------------------------------------- */

static int set_field(rig_message *m, const char *name, const char *value)
{
    long long v = strtoll(value, NULL, 10);
    unsigned long long u = strtoull(value, NULL, 10);
#define IS(n) (strcmp(name, n) == 0)
    switch (m->type) {
    case RIG_HELLO: if (IS("protocol_version")) { m->body.hello.protocol_version = (uint16_t)u; return 0; } break;
    case RIG_SET_VELOCITY: if (IS("velocity_m_s")) { m->body.set_velocity.velocity_um_s = (int32_t)v; return 0; } break;
    case RIG_CLAMP: if (IS("clamped")) { m->body.clamp.clamped = v != 0; return 0; } break;
    case RIG_START_TELEMETRY: if (IS("rate_hz")) { m->body.start_telemetry.rate_hz = (uint16_t)u; return 0; } break;
    case RIG_SIM_HOLD: if (IS("angle_rad")) { m->body.sim_hold.angle_urad = (int32_t)v; return 0; } break;
    case RIG_SIM_FAULT:
        if (IS("kind")) { m->body.sim_fault.kind = (uint8_t)u; return 0; }
        if (IS("value")) { m->body.sim_fault.value_micro = (int32_t)v; return 0; }
        break;
    case RIG_HELLO_REPLY: {
        rig_hello_reply *r = &m->body.hello_reply;
        if (IS("protocol_version")) { r->protocol_version = (uint16_t)u; return 0; }
        if (IS("firmware_id")) {
            memset(r->firmware_id, 0, sizeof r->firmware_id);
            return parse_hex(value, (uint8_t *)r->firmware_id, RIG_FIRMWARE_ID_SIZE) == strlen(value) / 2 ? 0 : 1;
        }
        if (IS("counts_per_turn")) { r->counts_per_turn = (uint32_t)u; return 0; }
        if (IS("travel_min_m")) { r->travel_min_um = (int32_t)v; return 0; }
        if (IS("travel_max_m")) { r->travel_max_um = (int32_t)v; return 0; }
        if (IS("max_velocity_m_s")) { r->max_velocity_um_s = (int32_t)v; return 0; }
        if (IS("watchdog_s")) { r->watchdog_ms = (uint16_t)u; return 0; }
        if (IS("telemetry_rates_hz")) {
            uint32_t rates[RIG_MAX_TELEMETRY_RATES];
            unsigned n = parse_list(value, rates, RIG_MAX_TELEMETRY_RATES);
            if (n > RIG_MAX_TELEMETRY_RATES) { return 1; }
            r->rate_count = (uint8_t)n;
            for (unsigned i = 0; i < n; i++) { r->rates_hz[i] = (uint16_t)rates[i]; }
            return 0;
        }
        break;
    }
    case RIG_TELEMETRY: {
        rig_telemetry *t = &m->body.telemetry;
        if (IS("device_time_us")) { t->device_time_us = (uint64_t)u; return 0; }
        if (IS("encoder_counts")) { t->encoder_counts = (int32_t)v; return 0; }
        if (IS("cart_position_m")) { t->cart_position_um = (int32_t)v; return 0; }
        if (IS("cart_velocity_m_s")) { t->cart_velocity_um_s = (int32_t)v; return 0; }
        if (IS("commanded_velocity_m_s")) { t->commanded_velocity_um_s = (int32_t)v; return 0; }
        if (IS("status")) { t->status = (uint16_t)u; return 0; }
        if (IS("faults")) { t->faults = (uint16_t)u; return 0; }
        break;
    }
    case RIG_ACK:
        if (IS("acked_seq")) { m->body.ack.acked_seq = (uint16_t)u; return 0; }
        if (IS("acked_type")) { m->body.ack.acked_type = (uint8_t)u; return 0; }
        break;
    case RIG_NACK:
        if (IS("acked_seq")) { m->body.nack.acked_seq = (uint16_t)u; return 0; }
        if (IS("acked_type")) { m->body.nack.acked_type = (uint8_t)u; return 0; }
        if (IS("reason")) { m->body.nack.reason = (uint8_t)u; return 0; }
        break;
    case RIG_LOAD_GAIN:
        if (IS("rate_hz")) { m->body.load_gain.rate_hz = (uint16_t)u; return 0; }
        if (IS("gain")) { return parse_list(value, m->body.load_gain.gain_bits, RIG_GAINS) == RIG_GAINS ? 0 : 1; }
        break;
    case RIG_LOAD_ESTIMATOR:
        if (IS("row")) { m->body.load_estimator.row = (uint8_t)u; return 0; }
        if (IS("transition")) { return parse_list(value, m->body.load_estimator.transition_bits, 4) == 4u ? 0 : 1; }
        if (IS("input_gain")) { m->body.load_estimator.input_gain_bits = (uint32_t)u; return 0; }
        if (IS("correction")) { return parse_list(value, m->body.load_estimator.correction_bits, 3) == 3u ? 0 : 1; }
        break;
    case RIG_LOAD_LIMITS: {
        rig_load_limits *l = &m->body.load_limits;
        if (IS("setpoint_m")) { l->setpoint_um = (int32_t)v; return 0; }
        if (IS("angle_limit_rad")) { l->angle_limit_urad = (int32_t)v; return 0; }
        if (IS("travel_margin_m")) { l->travel_margin_um = (int32_t)v; return 0; }
        if (IS("velocity_clip_m_s")) { l->velocity_clip_um_s = (int32_t)v; return 0; }
        if (IS("innovation_limit_rad")) { l->innovation_limit_urad = (int32_t)v; return 0; }
        if (IS("link_grace_s")) { l->link_grace_ms = (uint16_t)u; return 0; }
        if (IS("encoder_sign")) { l->encoder_sign = (int8_t)v; return 0; }
        if (IS("tracking_gain")) { l->tracking_gain_bits = (uint32_t)u; return 0; }
        break;
    }
    case RIG_LOAD_SWING_UP: {
        rig_load_swing_up *w = &m->body.load_swing_up;
        for (unsigned i = 0; i < RIG_SWING_UP_F32; i++) {
            if (IS(swing_up_names[i])) { w->f32_bits[i] = (uint32_t)u; return 0; }
        }
        if (IS("timeout_s")) { w->timeout_ms = (uint16_t)u; return 0; }
        if (IS("max_attempts")) { w->max_attempts = (uint8_t)u; return 0; }
        break;
    }
    case RIG_LOAD_LET_DOWN: {
        rig_load_let_down *w = &m->body.load_let_down;
        for (unsigned i = 0; i < RIG_LET_DOWN_F32; i++) {
            if (IS(let_down_names[i])) { w->f32_bits[i] = (uint32_t)u; return 0; }
        }
        if (IS("timeout_s")) { w->timeout_ms = (uint16_t)u; return 0; }
        if (IS("settle_s")) { w->settle_ms = (uint16_t)u; return 0; }
        break;
    }
    case RIG_ARM:
        if (IS("mode")) { m->body.arm.mode = (uint8_t)u; return 0; }
        break;
    case RIG_DISARM:
        if (IS("mode")) { m->body.disarm.mode = (uint8_t)u; return 0; }
        break;
    case RIG_CAPABILITIES: {
        rig_capabilities *c = &m->body.capabilities;
        if (IS("acked_seq")) { c->acked_seq = (uint16_t)u; return 0; }
        if (IS("features")) { c->features = (uint16_t)u; return 0; }
        if (IS("max_link_grace_s")) { c->max_link_grace_ms = (uint16_t)u; return 0; }
        if (IS("loop_rates_hz")) {
            uint32_t rates[RIG_MAX_LOOP_RATES];
            unsigned n = parse_list(value, rates, RIG_MAX_LOOP_RATES);
            if (n > RIG_MAX_LOOP_RATES) { return 1; }
            c->rate_count = (uint8_t)n;
            for (unsigned i = 0; i < n; i++) { c->rates_hz[i] = (uint16_t)rates[i]; }
            return 0;
        }
        break;
    }
    case RIG_DIAGNOSTICS: {
        rig_diagnostics *g = &m->body.diagnostics;
        static const char *const names[RIG_DIAGNOSTIC_COUNTERS] = {
            "watchdog_resets", "uart_errors", "rx_overruns", "rx_frame_errors", "tx_frames_dropped",
            "late_samples", "output_failures", "worst_loop_us", "worst_loop_cycles", "worst_tick_us",
            "worst_tick_cycles",
        };
        if (IS("acked_seq")) { g->acked_seq = (uint16_t)u; return 0; }
        if (IS("reset_cause")) { g->reset_cause = (uint8_t)u; return 0; }
        if (IS("reset_exception")) { g->reset_exception = (uint8_t)u; return 0; }
        for (unsigned i = 0; i < RIG_DIAGNOSTIC_COUNTERS; i++) {
            if (IS(names[i])) { g->counter[i] = (uint32_t)u; return 0; }
        }
        break;
    }
    case RIG_LOOP_REPORT: {
        rig_loop_report *r = &m->body.loop_report;
        if (IS("device_time_us")) { r->device_time_us = (uint64_t)u; return 0; }
        if (IS("tick")) { r->tick = (uint32_t)u; return 0; }
        if (IS("applied_velocity_m_s")) { r->applied_velocity_um_s = (int32_t)v; return 0; }
        if (IS("x_m")) { r->x_um = (int32_t)v; return 0; }
        if (IS("x_dot_m_s")) { r->x_dot_um_s = (int32_t)v; return 0; }
        if (IS("alpha_rad")) { r->alpha_urad = (int32_t)v; return 0; }
        if (IS("alpha_dot_rad_s")) { r->alpha_dot_urad_s = (int32_t)v; return 0; }
        if (IS("overruns")) { r->overruns = (uint16_t)u; return 0; }
        if (IS("phase")) { r->phase = (uint8_t)u; return 0; }
        if (IS("flags")) { r->flags = (uint8_t)u; return 0; }
        if (IS("attempt")) { r->attempt = (uint8_t)u; return 0; }
        if (IS("stop_reason")) { r->stop_reason = (uint8_t)u; return 0; }
        break;
    }
    default: break;
    }
#undef IS
    return 1;
}

static void encode(char *args)
{
    rig_message m;
    memset(&m, 0, sizeof m);
    char *save = NULL;
    char *type = strtok_r(args, " ", &save);
    char *seq = strtok_r(NULL, " ", &save);
    if (!type || !seq) {
        printf("error usage\n");
        return;
    }
    m.type = (uint8_t)strtoul(type, NULL, 10);
    m.seq = (uint16_t)strtoul(seq, NULL, 10);
    for (char *field = strtok_r(NULL, " ", &save); field; field = strtok_r(NULL, " ", &save)) {
        char *eq = strchr(field, '=');
        if (!eq) {
            printf("error field %s\n", field);
            return;
        }
        *eq = 0;
        if (set_field(&m, field, eq + 1)) {
            printf("error field %s\n", field);
            return;
        }
    }
    uint8_t payload[RIG_MAX_PAYLOAD];
    uint8_t frame[RIG_MAX_FRAME];
    size_t length = rig_encode_payload(&m, payload);
    size_t size = rig_frame_encode(payload, length, frame);
    if (length == 0 || size == 0) {
        printf("error encode\n");
        return;
    }
    printf("payload ");
    print_hex(payload, length);
    printf(" frame ");
    print_hex(frame, size);
    printf("\n");
}

/* -- decode, device -------------------------------------------------------------- */

static void decode(const char *hex)
{
    static uint8_t bytes[LINE_MAX / 2];
    size_t n = parse_hex(hex, bytes, sizeof bytes);
    rig_receiver rx;
    rig_receiver_init(&rx);
    for (size_t i = 0; i < n; i++) {
        rig_decode_status status;
        rig_message m;
        memset(&m, 0, sizeof m);
        if (rig_receiver_push(&rx, bytes[i], &status, &m) == RIG_RX_PAYLOAD) {
            print_message(status, &m);
        }
    }
    print_counters(&rx.counters);
}

static void device(const char *hex)
{
    static uint8_t bytes[LINE_MAX / 2];
    static rig_message sent[256];
    size_t n = parse_hex(hex, bytes, sizeof bytes);
    fake_board board;
    rig_hal hal;
    rig_device dev;
    fake_board_init(&board, &hal);
    rig_device_config config = fake_board_vector_config();
    if (!rig_device_init(&dev, &config, &hal)) {
        printf("error init\n");
        fake_board_free(&board);
        return;
    }
    rig_device_poll(&dev);
    rig_device_receive(&dev, bytes, n);
    fake_board_advance(&board, &dev, 1000, 250);
    size_t count = fake_board_take(&board, sent, 256);
    for (size_t i = 0; i < count; i++) {
        print_message(RIG_DECODE_OK, &sent[i]);
    }
    fake_board_free(&board);
}

int main(void)
{
    static char line[LINE_MAX];
    while (fgets(line, sizeof line, stdin)) {
        line[strcspn(line, "\r\n")] = 0;
        if (strncmp(line, "encode ", 7) == 0) {
            encode(line + 7);
        } else if (strncmp(line, "decode ", 7) == 0) {
            decode(line + 7);
        } else if (strncmp(line, "device ", 7) == 0) {
            device(line + 7);
        } else if (strncmp(line, "crc ", 4) == 0) {
            uint8_t bytes[LINE_MAX / 2];
            size_t n = parse_hex(line + 4, bytes, sizeof bytes);
            printf("crc %08" PRIx32 "\n", rig_crc32(bytes, n));
        } else {
            printf("error unknown command\n");
        }
        printf("end\n");
        fflush(stdout);
    }
    return 0;
}
