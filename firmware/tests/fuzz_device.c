/*
 * Fuzz the C receiver and device state machine with mutated frames; run by
 * tests/firmware/test_c_fuzz.py (short in the default suite, 1,000,000 cases as a slow
 * test) and by hand:
 *
 *     fuzz_device_{sim,real} [--count 1000000] [--seed 1]
 *
 * The mutation classes are those of benchmarks/fuzz_codec.py: bit flips (1-4 bits, the
 * delimiter included), byte changes (1-3 bytes set to another value), COBS code-byte
 * changes, truncations, insertions (1-3 bytes, 0x00 included), deletions (1-3 bytes),
 * splices (the head of one frame glued to the tail of another), each applied to the
 * wire frame of a random valid message of any type; plus "invalid": a random payload
 * of 1-64 bytes with a correct CRC, most of them not a valid command; and "valid": the
 * clean frame, so the device's state wanders through what valid commands do (clamped,
 * streaming, faulted, ...) and the other cases meet it in many states. As on a line,
 * each case is followed directly by a clean Ping frame and a 0x00.
 *
 * Every case goes to one long-lived device (its state wanders: faults latch, telemetry
 * starts and stops, the clock runs 100 us per case) and, byte for byte, to a separate
 * receiver that says which payloads were accepted. Failures counted:
 * - false acceptance: an accepted payload that is not one of the case's sources, or
 *   whose complete wire frame does not occur unaltered in the bytes fed (as in
 *   fuzz_codec.py: a corrupted frame passed the CRC);
 * - state change from rejected bytes: the device must end the case exactly as a copy of
 *   it that was fed only the clean frames of the accepted payloads (same state, same
 *   bytes sent); so rejected bytes changed nothing and were never answered;
 * - invalid-command change: a CRC-valid payload that is not a valid command changed
 *   something other than the sequence number of its one Nack (PROTOCOL.md 5.1);
 * - out of step: the receiver holds a partial frame after the case's final 0x00.
 * Prints one JSON line; exit status 1 if any failure. Sanitizer reports abort. Host only.
 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fake_board.h"
#include "rig_device.h"
#include "rig_frame.h"

enum { FLIP, CHANGE, CODE, TRUNCATE, INSERT, DELETE, SPLICE, INVALID, VALID, KINDS };
static const char *const kind_names[KINDS] = {"flip", "change", "code", "truncate", "insert", "delete", "splice",
                                              "invalid", "valid"};

#define POOL 5000
#define MAX_STREAM 256

typedef struct {
    uint8_t payload[RIG_MAX_PAYLOAD];
    size_t payload_length;
    uint8_t frame[RIG_MAX_FRAME];
    size_t frame_length;
} sample;

static uint64_t rng_state;

static uint64_t next_random(void)
{
    /* splitmix64 */
    uint64_t z = (rng_state += 0x9E3779B97F4A7C15u);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9u;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBu;
    return z ^ (z >> 31);
}

static uint32_t below(uint32_t n) { return (uint32_t)(next_random() % n); }
static int32_t any_i32(void) { return (int32_t)(uint32_t)next_random() ; }
static uint16_t any_u16(void) { return (uint16_t)next_random(); }

/* A finite f32 bit pattern (any sign, mantissa and exponent but all ones). */
static uint32_t any_f32(void)
{
    uint32_t bits = (uint32_t)next_random() & ~0x7F800000u;
    return bits | (below(255) << 23);
}

/* A random valid message of any type, values over their whole wire range. */
static rig_message random_message(void)
{
    static const uint8_t types[] = {RIG_HELLO, RIG_PING, RIG_SET_VELOCITY, RIG_CLAMP, RIG_START_TELEMETRY,
                                    RIG_STOP_TELEMETRY, RIG_ZERO_ENCODER, RIG_CLEAR_FAULTS, RIG_ESTOP,
                                    RIG_SIM_HOLD, RIG_SIM_RELEASE, RIG_SIM_FAULT, RIG_HELLO_REPLY,
                                    RIG_TELEMETRY, RIG_ACK, RIG_NACK, RIG_GET_CAPABILITIES,
                                    RIG_GET_DIAGNOSTICS, RIG_LOAD_GAIN, RIG_LOAD_ESTIMATOR, RIG_LOAD_LIMITS,
                                    RIG_ARM, RIG_DISARM, RIG_CAPABILITIES, RIG_DIAGNOSTICS, RIG_LOOP_REPORT,
                                    RIG_LOAD_SWING_UP, RIG_LOAD_LET_DOWN};
    static const uint16_t rates[] = {100, 200, 500, 1000, 0, 333, 65535};
    rig_message m;
    memset(&m, 0, sizeof m);
    m.type = types[below(sizeof types)];
    m.seq = any_u16();
    switch (m.type) {
    case RIG_HELLO: m.body.hello.protocol_version = any_u16(); break;
    case RIG_SET_VELOCITY:
        m.body.set_velocity.velocity_um_s = below(2) ? any_i32() : (int32_t)below(4000001) - 2000000;
        break;
    case RIG_CLAMP: m.body.clamp.clamped = below(2) != 0; break;
    case RIG_START_TELEMETRY: m.body.start_telemetry.rate_hz = below(2) ? rates[below(7)] : any_u16(); break;
    case RIG_SIM_HOLD: m.body.sim_hold.angle_urad = any_i32(); break;
    case RIG_SIM_FAULT:
        m.body.sim_fault.kind = (uint8_t)(1u + below(6));
        m.body.sim_fault.value_micro = any_i32();
        break;
    case RIG_HELLO_REPLY: {
        rig_hello_reply *r = &m.body.hello_reply;
        r->protocol_version = any_u16();
        uint32_t id_length = below(17);
        for (uint32_t i = 0; i < id_length; i++) {
            r->firmware_id[i] = (char)(1u + below(127));
        }
        r->counts_per_turn = (uint32_t)next_random();
        r->travel_min_um = any_i32();
        r->travel_max_um = any_i32();
        r->max_velocity_um_s = any_i32();
        r->watchdog_ms = any_u16();
        r->rate_count = (uint8_t)below(9);
        for (unsigned i = 0; i < r->rate_count; i++) {
            r->rates_hz[i] = any_u16();
        }
        break;
    }
    case RIG_TELEMETRY: {
        rig_telemetry *t = &m.body.telemetry;
        t->device_time_us = next_random();
        t->encoder_counts = any_i32();
        t->cart_position_um = (int32_t)below(1000001) - 500000;
        t->cart_velocity_um_s = any_i32();
        t->commanded_velocity_um_s = (int32_t)below(4000001) - 2000000;
        t->status = (uint16_t)below(256);
        t->faults = (uint16_t)below(128);
        break;
    }
    case RIG_ACK:
        m.body.ack.acked_seq = any_u16();
        m.body.ack.acked_type = (uint8_t)below(256);
        break;
    case RIG_NACK:
        m.body.nack.acked_seq = any_u16();
        m.body.nack.acked_type = (uint8_t)below(256);
        m.body.nack.reason = (uint8_t)(1u + below(8));
        break;
    case RIG_LOAD_GAIN: {
        static const uint16_t loop_rates[] = {100, 1000, 2000, 10000};
        m.body.load_gain.rate_hz = below(2) ? loop_rates[below(4)] : any_u16();
        for (unsigned i = 0; i < RIG_GAINS; i++) {
            m.body.load_gain.gain_bits[i] = below(2) ? any_f32() : (below(100) << 23) ^ (below(2) << 31);
        }
        break;
    }
    case RIG_LOAD_ESTIMATOR:
        m.body.load_estimator.row = (uint8_t)below(RIG_ESTIMATOR_ROWS);
        for (unsigned i = 0; i < 4u; i++) {
            m.body.load_estimator.transition_bits[i] = any_f32();
        }
        m.body.load_estimator.input_gain_bits = any_f32();
        for (unsigned i = 0; i < 3u; i++) {
            m.body.load_estimator.correction_bits[i] = any_f32();
        }
        break;
    case RIG_LOAD_LIMITS: {
        rig_load_limits *l = &m.body.load_limits;
        l->setpoint_um = any_i32();
        l->angle_limit_urad = any_i32();
        l->travel_margin_um = any_i32();
        l->velocity_clip_um_s = any_i32();
        l->innovation_limit_urad = any_i32();
        l->link_grace_ms = any_u16();
        l->encoder_sign = below(2) ? 1 : -1;
        l->tracking_gain_bits = any_f32();
        break;
    }
    case RIG_CAPABILITIES: {
        rig_capabilities *c = &m.body.capabilities;
        c->acked_seq = any_u16();
        c->features = any_u16();
        c->max_link_grace_ms = any_u16();
        c->rate_count = (uint8_t)below(RIG_MAX_LOOP_RATES + 1u);
        for (unsigned i = 0; i < c->rate_count; i++) {
            c->rates_hz[i] = any_u16();
        }
        break;
    }
    case RIG_DIAGNOSTICS: {
        rig_diagnostics *g = &m.body.diagnostics;
        g->acked_seq = any_u16();
        g->reset_cause = (uint8_t)below(RIG_RESET_FAULT_HANDLER + 1u);
        g->reset_exception = (uint8_t)below(256);
        for (unsigned i = 0; i < RIG_DIAGNOSTIC_COUNTERS; i++) {
            g->counter[i] = (uint32_t)next_random();
        }
        break;
    }
    case RIG_LOOP_REPORT: {
        rig_loop_report *r = &m.body.loop_report;
        r->device_time_us = next_random();
        r->tick = (uint32_t)next_random();
        r->applied_velocity_um_s = any_i32();
        r->x_um = any_i32();
        r->alpha_urad = any_i32();
        r->overruns = any_u16();
        r->phase = (uint8_t)below(RIG_PHASE_LETTING_DOWN + 1u);
        r->flags = (uint8_t)below(4);
        r->attempt = (uint8_t)below(256);
        r->stop_reason = (uint8_t)below(RIG_STOP_LET_DOWN + 1u);
        break;
    }
    case RIG_LOAD_SWING_UP:
        for (unsigned i = 0; i < RIG_SWING_UP_F32; i++) {
            m.body.load_swing_up.f32_bits[i] = any_f32();
        }
        m.body.load_swing_up.timeout_ms = any_u16();
        m.body.load_swing_up.max_attempts = (uint8_t)below(256);
        break;
    case RIG_LOAD_LET_DOWN:
        for (unsigned i = 0; i < RIG_LET_DOWN_F32; i++) {
            m.body.load_let_down.f32_bits[i] = any_f32();
        }
        m.body.load_let_down.timeout_ms = any_u16();
        m.body.load_let_down.settle_ms = any_u16();
        break;
    case RIG_ARM: m.body.arm.mode = (uint8_t)below(2); break;
    case RIG_DISARM: m.body.disarm.mode = (uint8_t)below(2); break;
    default: break;
    }
    return m;
}

static void make_sample(sample *s, const rig_message *m)
{
    s->payload_length = rig_encode_payload(m, s->payload);
    s->frame_length = rig_frame_encode(s->payload, s->payload_length, s->frame);
    if (s->payload_length == 0 || s->frame_length == 0) {
        fprintf(stderr, "random_message made a message the encoder refuses (type %u)\n", m->type);
        abort();
    }
}

static size_t code_positions(const sample *s, size_t *positions)
{
    size_t n = 0;
    for (size_t i = 0; i + 1 < s->frame_length; i += s->frame[i]) {
        positions[n++] = i;
    }
    return n;
}

/* Mutate `s`'s frame (with `other` for splices) into out; returns the length. */
static size_t mutate(int kind, const sample *s, const sample *other, uint8_t *out)
{
    size_t n = s->frame_length;
    memcpy(out, s->frame, n);
    switch (kind) {
    case FLIP:
        for (uint32_t k = 1 + below(4); k > 0; k--) {
            out[below((uint32_t)n)] ^= (uint8_t)(1u << below(8));
        }
        return n;
    case CHANGE:
        for (uint32_t k = 1 + below(3); k > 0; k--) {
            out[below((uint32_t)n)] ^= (uint8_t)(1u + below(255));
        }
        return n;
    case CODE: {
        size_t positions[RIG_MAX_FRAME];
        size_t count = code_positions(s, positions);
        size_t at = positions[below((uint32_t)count)];
        uint8_t value;
        do {
            value = n > 2 ? (uint8_t)(1u + below((uint32_t)n - 1u)) : 0xFFu;
        } while (value == out[at] && n > 2);
        out[at] = value;
        return n;
    }
    case TRUNCATE:
        return below((uint32_t)n);
    case INSERT:
        for (uint32_t k = 1 + below(3); k > 0; k--) {
            size_t at = below((uint32_t)n + 1u);
            memmove(out + at + 1, out + at, n - at);
            out[at] = below(2) ? 0u : (uint8_t)below(256);
            n++;
        }
        return n;
    case DELETE:
        for (uint32_t k = 1 + below(3); k > 0 && n > 0; k--) {
            size_t at = below((uint32_t)n);
            memmove(out + at, out + at + 1, n - at - 1);
            n--;
        }
        return n;
    case SPLICE:
    default: {
        size_t head = below((uint32_t)n + 1u);
        size_t from = below((uint32_t)other->frame_length + 1u);
        memcpy(out + head, other->frame + from, other->frame_length - from);
        return head + other->frame_length - from;
    }
    }
}

static bool contains(const uint8_t *hay, size_t hay_length, const uint8_t *needle, size_t needle_length)
{
    for (size_t i = 0; i + needle_length <= hay_length; i++) {
        if (memcmp(hay + i, needle, needle_length) == 0) {
            return true;
        }
    }
    return false;
}

static bool same_payload(const uint8_t *a, size_t a_length, const sample *s)
{
    return a_length == s->payload_length && memcmp(a, s->payload, a_length) == 0;
}

typedef struct {
    unsigned long cases[KINDS], rejected[KINDS], intact[KINDS], next_lost[KINDS];
    unsigned long false_acceptances, state_mismatches, invalid_changes, out_of_step;
    unsigned long invalid_commands;
    unsigned long loop_running; /* cases after which the device's balance loop was running */
} tally;

#define MAX_ACCEPTED 4

static uint32_t f32_bits(float f)
{
    uint32_t b;
    memcpy(&b, &f, sizeof b);
    return b;
}

/* A host's session with the balance loop (--loop, every so often, outside the cases):
 * clear, load a sane controller at 1 kHz, arm it to balance or to swing up. */
static void feed_session(rig_device *device, fake_board *board, uint16_t *seq)
{
    static const float gain[RIG_GAINS] = {-5.25f, -7.5f, -31.0f, -5.0f, -0.3125f};
    static const float rows[4][8] = {
        {1, 0.001f, 0, 0, 0, 1, 0, 0}, {0, 1, 0, 0, 0, 0, 1, 0}, {0, 0, 1, 0.001f, 0, 0, 0, 1}, {0, 0, 0, 1, 0, 0, 0, 200},
    };
    static const float swing[RIG_SWING_UP_F32] = {58.86f, 0.05f, 4.0f, 0.17f, 122.0f, 20.0f, 3.0f, 1.0f, 1.18f, 0.2f,
                                                  165.0f, 0.25f, 3.0f, 23.5f};
    static const float down[RIG_LET_DOWN_F32] = {0.6f, 5.0f, 1.0f, 0.24f, 0.01f};
    rig_message m[12];
    memset(m, 0, sizeof m);
    m[0].type = RIG_CLEAR_FAULTS;
    m[1].type = RIG_CLAMP;
    m[2].type = RIG_LOAD_GAIN;
    m[2].body.load_gain.rate_hz = 1000;
    for (unsigned i = 0; i < RIG_GAINS; i++) {
        m[2].body.load_gain.gain_bits[i] = f32_bits(gain[i]);
    }
    for (unsigned r = 0; r < 4u; r++) {
        m[3 + r].type = RIG_LOAD_ESTIMATOR;
        m[3 + r].body.load_estimator.row = (uint8_t)r;
        for (unsigned j = 0; j < 4u; j++) {
            m[3 + r].body.load_estimator.transition_bits[j] = f32_bits(rows[r][j]);
        }
        for (unsigned j = 0; j < 3u; j++) {
            m[3 + r].body.load_estimator.correction_bits[j] = f32_bits(rows[r][5 + j]);
        }
    }
    m[7].type = RIG_LOAD_LIMITS;
    m[7].body.load_limits = (rig_load_limits){.setpoint_um = 0, .angle_limit_urad = (int32_t)(below(2) ? 3141593 : 500000),
                                              .travel_margin_um = 10000, .velocity_clip_um_s = 1000000,
                                              .innovation_limit_urad = 1000000, .link_grace_ms = 500,
                                              .encoder_sign = 1, .tracking_gain_bits = f32_bits(0.2f)};
    m[8].type = RIG_LOAD_SWING_UP;
    for (unsigned i = 0; i < RIG_SWING_UP_F32; i++) {
        m[8].body.load_swing_up.f32_bits[i] = f32_bits(swing[i]);
    }
    m[8].body.load_swing_up.timeout_ms = 15000;
    m[8].body.load_swing_up.max_attempts = 3;
    m[9].type = RIG_LOAD_LET_DOWN;
    for (unsigned i = 0; i < RIG_LET_DOWN_F32; i++) {
        m[9].body.load_let_down.f32_bits[i] = f32_bits(down[i]);
    }
    m[9].body.load_let_down.timeout_ms = 15000;
    m[9].body.load_let_down.settle_ms = 500;
    m[10].type = RIG_PING;
    m[11].type = RIG_ARM;
    m[11].body.arm.mode = (uint8_t)below(2);
    board->estop = false;
    board->encoder_error = false;
    board->position_um = 0;
    for (unsigned i = 0; i < 12u; i++) {
        uint8_t payload[RIG_MAX_PAYLOAD], frame[RIG_MAX_FRAME];
        m[i].seq = (*seq)++;
        size_t n = rig_frame_encode(payload, rig_encode_payload(&m[i], payload), frame);
        if (i == 11u) {
            board->now_us += 3000; /* two tracking ticks before Arm */
            rig_device_poll(device);
        }
        board->tx_length = 0;
        rig_device_receive(device, frame, n);
    }
}

/* Feed `data` to `device`; returns the bytes it sent (copied into `sent`). */
static size_t feed(rig_device *device, fake_board *board, const uint8_t *data, size_t length, uint8_t *sent)
{
    board->tx_length = 0;
    rig_device_receive(device, data, length);
    memcpy(sent, board->tx, board->tx_length);
    return board->tx_length;
}

/* Whether `payload` is a valid command for this build and device (it may change state). */
static bool valid_command(const uint8_t *payload, size_t length, bool has_loop)
{
    rig_message m;
    rig_decode_status status = rig_decode_payload(payload, length, &m);
    if (length < RIG_HEADER_SIZE || !rig_is_command(m.type) || status == RIG_DECODE_BAD_LENGTH) {
        return false;
    }
    if ((!RIG_FW_SIM && rig_is_sim_command(m.type)) || (rig_is_controller_command(m.type) && !has_loop)) {
        return true; /* right length, UNSUPPORTED here, but valid (feeds the watchdog) */
    }
    return status == RIG_DECODE_OK;
}

int main(int argc, char **argv)
{
    unsigned long count = 1000000;
    uint64_t seed = 1;
    bool has_loop = false;
    for (int i = 1; i < argc; i += 2) {
        if (strcmp(argv[i], "--loop") == 0) {
            has_loop = true; /* a device with the balance loop: its commands are carried out */
            i--;
        } else if (i + 1 >= argc) {
            fprintf(stderr, "usage: %s [--count N] [--seed S] [--loop]\n", argv[0]);
            return 2;
        } else if (strcmp(argv[i], "--count") == 0) {
            count = strtoul(argv[i + 1], NULL, 10);
        } else if (strcmp(argv[i], "--seed") == 0) {
            seed = strtoull(argv[i + 1], NULL, 10);
        } else {
            fprintf(stderr, "usage: %s [--count N] [--seed S] [--loop]\n", argv[0]);
            return 2;
        }
    }
    rng_state = seed;
    static sample pool[POOL];
    for (size_t i = 0; i < POOL; i++) {
        rig_message m = random_message();
        make_sample(&pool[i], &m);
    }
    sample follower;
    rig_message ping = {.type = RIG_PING, .seq = 1234};
    make_sample(&follower, &ping);

    fake_board board;
    rig_hal hal;
    static rig_device device, reference;
    fake_board_init(&board, &hal);
    rig_device_config config = fake_board_vector_config();
    if (has_loop) {
        config.loop_rate_count = 4;
        config.loop_rates_hz[0] = 100;
        config.loop_rates_hz[1] = 1000;
        config.loop_rates_hz[2] = 10000;
        config.loop_rates_hz[3] = 2000;
        config.max_link_grace_ms = 1000;
    }
    if (!rig_device_init(&device, &config, &hal)) {
        return 2;
    }
    rig_receiver judge; /* the same receiver code, fed the same bytes: which payloads got through */
    rig_receiver_init(&judge);
    tally t;
    memset(&t, 0, sizeof t);
    static uint8_t stream[MAX_STREAM], sent_device[8192], sent_reference[8192];
    static uint8_t accepted[MAX_ACCEPTED][RIG_MAX_PAYLOAD];
    size_t accepted_length[MAX_ACCEPTED];
    char example[256] = "";

    uint16_t session_seq = 0;
    for (unsigned long c = 0; c < count; c++) {
        int kind = (int)(c % KINDS);
        if (has_loop && c % 500u == 0u) {
            feed_session(&device, &board, &session_seq);
        }
        t.cases[kind]++;
        /* the world moves on: time, now and then the cart, the buttons, the encoder */
        board.now_us += 100;
        if (below(64) == 0) {
            board.position_um = (int32_t)below(1000001) - 500000;
            board.estop = below(16) == 0;
            board.encoder_error = below(16) == 0;
            board.encoder_counts = any_i32();
        }
        rig_device_poll(&device);

        const sample *s = &pool[below(POOL)];
        const sample *other = &pool[below(POOL)];
        sample invalid;
        size_t length;
        if (kind == INVALID) {
            invalid.payload_length = 1u + below(RIG_MAX_PAYLOAD);
            for (size_t i = 0; i < invalid.payload_length; i++) {
                invalid.payload[i] = (uint8_t)below(256);
            }
            invalid.frame_length = rig_frame_encode(invalid.payload, invalid.payload_length, invalid.frame);
            s = &invalid;
            memcpy(stream, s->frame, s->frame_length);
            length = s->frame_length;
        } else if (kind == VALID) {
            memcpy(stream, s->frame, s->frame_length);
            length = s->frame_length;
        } else {
            do {
                length = mutate(kind, s, other, stream);
            } while ((length == s->frame_length && memcmp(stream, s->frame, length) == 0)
                     || (kind == SPLICE && length == other->frame_length
                         && memcmp(stream, other->frame, length) == 0));
        }
        memcpy(stream + length, follower.frame, follower.frame_length);
        length += follower.frame_length;
        stream[length++] = 0; /* ends whatever is left */

        /* the judge: which payloads get through */
        size_t accepted_count = 0;
        for (size_t i = 0; i < length; i++) {
            rig_decode_status status;
            rig_message m;
            if (rig_receiver_push(&judge, stream[i], &status, &m) == RIG_RX_PAYLOAD) {
                if (accepted_count < MAX_ACCEPTED) {
                    memcpy(accepted[accepted_count], judge.buffer, judge.payload_length);
                    accepted_length[accepted_count] = judge.payload_length;
                }
                accepted_count++;
            }
        }
        if (judge.length != 0 || judge.skipping) {
            t.out_of_step++;
            rig_receiver_init(&judge);
        }
        bool follower_came = accepted_count > 0 && accepted_count <= MAX_ACCEPTED
                             && same_payload(accepted[accepted_count - 1], accepted_length[accepted_count - 1], &follower);
        if (follower_came) {
            accepted_count--;
        } else {
            t.next_lost[kind]++;
        }
        if (accepted_count == 0) {
            t.rejected[kind]++;
        }
        for (size_t a = 0; a < accepted_count; a++) {
            bool source = a < MAX_ACCEPTED && (same_payload(accepted[a], accepted_length[a], s)
                                               || (kind == SPLICE && same_payload(accepted[a], accepted_length[a], other)));
            uint8_t frame[RIG_MAX_FRAME];
            size_t frame_length = source ? rig_frame_encode(accepted[a], accepted_length[a], frame) : 0;
            if (source && contains(stream, length, frame, frame_length)) {
                t.intact[kind]++;
            } else {
                t.false_acceptances++;
                if (!example[0]) {
                    snprintf(example, sizeof example, "case %lu (%s): an accepted payload that was not sent intact", c,
                             kind_names[kind]);
                }
            }
        }

        /* the device against a copy fed only the clean frames of what was accepted */
        reference = device;
        rig_device_state before = device.state;
        uint32_t frames_before = device.rx.counters.frames_ok;
        /* the case's own frame first (an invalid one is checked before the follower
         * feeds the watchdog), then the rest of the stream */
        size_t head = kind == INVALID ? s->frame_length : 0u;
        size_t device_sent = feed(&device, &board, stream, head, sent_device);
        rig_device_state after_frame = device.state;
        device_sent += feed(&device, &board, stream + head, length - head, sent_device + device_sent);
        size_t reference_sent = 0;
        for (size_t a = 0; a < accepted_count + (follower_came ? 1u : 0u) && a < MAX_ACCEPTED; a++) {
            uint8_t frame[RIG_MAX_FRAME];
            size_t frame_length = rig_frame_encode(accepted[a], accepted_length[a], frame);
            reference_sent += feed(&reference, &board, frame, frame_length, sent_reference + reference_sent);
        }
        /* Diagnostics counts the frames the device's receiver dropped, which the reference
         * never saw: its answer may differ in rx_frame_errors alone */
        bool diagnostics_asked = false;
        for (size_t a = 0; a < accepted_count && a < MAX_ACCEPTED; a++) {
            diagnostics_asked |= accepted_length[a] >= 1u && accepted[a][0] == RIG_GET_DIAGNOSTICS;
        }
        if (!rig_device_state_equal(&device.state, &reference.state) || device_sent != reference_sent
            || (!diagnostics_asked && memcmp(sent_device, sent_reference, device_sent) != 0)
            || device.rx.counters.frames_ok - frames_before != accepted_count + (follower_came ? 1u : 0u)) {
            t.state_mismatches++;
            if (!example[0]) {
                snprintf(example, sizeof example, "case %lu (%s): the device did not act as on the accepted frames alone",
                         c, kind_names[kind]);
            }
        }
        if (device.rx.length != 0 || device.rx.skipping) {
            t.out_of_step++;
        }
        t.loop_running += rig_device_loop_phase(&device) != RIG_PHASE_IDLE;

        /* 5.1: a CRC-valid payload that is not a valid command changes nothing but the
         * seq of its one answer */
        if (kind == INVALID && accepted_count == 1 && !valid_command(s->payload, s->payload_length, has_loop)) {
            t.invalid_commands++;
            uint16_t answers = (uint16_t)(after_frame.tx_seq - before.tx_seq);
            after_frame.tx_seq = before.tx_seq;
            if (!rig_device_state_equal(&after_frame, &before) || answers > 1u
                || (s->payload_length >= RIG_HEADER_SIZE) != (answers == 1u)) {
                t.invalid_changes++;
                if (!example[0]) {
                    snprintf(example, sizeof example, "case %lu: an invalid command changed the state", c);
                }
            }
        }
    }

    unsigned long failures = t.false_acceptances + t.state_mismatches + t.invalid_changes + t.out_of_step;
    printf("{\"build\": \"%s\", \"loop\": %s, \"cases\": %lu, \"seed\": %" PRIu64 ", \"kinds\": {",
           RIG_FW_SIM ? "sim" : "real", has_loop ? "true" : "false", count, seed);
    for (int k = 0; k < KINDS; k++) {
        printf("%s\"%s\": {\"cases\": %lu, \"rejected\": %lu, \"intact\": %lu, \"next_lost\": %lu}", k ? ", " : "",
               kind_names[k], t.cases[k], t.rejected[k], t.intact[k], t.next_lost[k]);
    }
    const rig_counters *rc = &device.rx.counters;
    printf("}, \"false_acceptances\": %lu, \"state_mismatches\": %lu, \"invalid_command_changes\": %lu, "
           "\"out_of_step\": %lu, \"invalid_commands_checked\": %lu, \"device_counters\": {\"frames_ok\": %" PRIu32
           ", \"crc_errors\": %" PRIu32 ", \"cobs_errors\": %" PRIu32 ", \"too_short\": %" PRIu32
           ", \"oversized\": %" PRIu32 ", \"unknown_type\": %" PRIu32 ", \"bad_length\": %" PRIu32
           ", \"bad_value\": %" PRIu32 "}, \"faults_at_end\": %u, \"loop_running\": %lu, \"example\": \"%s\"}\n",
           t.false_acceptances, t.state_mismatches, t.invalid_changes, t.out_of_step, t.invalid_commands,
           rc->frames_ok, rc->crc_errors, rc->cobs_errors, rc->too_short, rc->oversized, rc->unknown_type,
           rc->bad_length, rc->bad_value, device.state.faults, t.loop_running, example);
    fake_board_free(&board);
    return failures ? 1 : 0;
}
