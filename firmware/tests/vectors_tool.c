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
 * firmware_id is printed as hex, telemetry_rates_hz as a comma list. Host only.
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
    default: break;
    }
    printf("\n");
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
            r->rate_count = 0;
            const char *p = value;
            while (*p) {
                if (r->rate_count >= RIG_MAX_TELEMETRY_RATES) { return 1; }
                r->rates_hz[r->rate_count++] = (uint16_t)strtoul(p, (char **)&p, 10);
                if (*p == ',') { p++; }
            }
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
