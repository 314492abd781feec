/*
 * Cost of the device's work on the host build: per received frame (by kind of frame,
 * from the first byte to the answer handed to uart_write), per telemetry sample (a
 * poll that takes one, encodes and frames it), per idle poll, per poll writing a
 * failed output again, and the worst main-loop pass the boards' main() can make (a
 * sample due and a full 64-byte receive chunk of queries, each answered). Run by
 * benchmarks/bench_firmware.py, which builds it per CRC method and prints the table.
 *
 *     bench_device [--rounds 15] [--iterations 20000]
 *
 * Prints one JSON line per case: best and median nanoseconds over the rounds, each
 * round the mean of `iterations` runs. Host only; timing figures, not checks.
 */
#define _POSIX_C_SOURCE 200809L /* clock_gettime */

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fake_board.h"
#include "rig_crc32.h"
#include "rig_device.h"

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

/* The time-stamp counter on x86-64 (a constant-rate clock: cycles of the nominal
   frequency, not the core's actual cycles under turbo or throttling); 0 elsewhere. */
#if defined(__x86_64__) || defined(__i386__)
#include <x86intrin.h>
static double now_ticks(void)
{
    return (double)__rdtsc();
}
#else
static double now_ticks(void)
{
    return 0.0;
}
#endif

typedef struct {
    double ns, ticks;
} mark;

static double ticks[64]; /* per round, beside the nanoseconds */

static mark begin(void)
{
    mark m = {now_ns(), now_ticks()};
    return m;
}

static void finish(mark start, long iterations, double *times, int round)
{
    double t = now_ticks();
    times[round] = (now_ns() - start.ns) / (double)iterations;
    ticks[round] = (t - start.ticks) / (double)iterations;
}

static int compare(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

typedef struct {
    fake_board board;
    rig_hal hal;
    rig_device device;
} bench_rig;

static bench_rig *rig;

static void fresh(void)
{
    if (rig) {
        fake_board_free(&rig->board);
        free(rig);
    }
    rig = calloc(1, sizeof *rig);
    if (!rig) {
        abort();
    }
    fake_board_init(&rig->board, &rig->hal);
    rig_device_config config = fake_board_vector_config();
    if (!rig_device_init(&rig->device, &config, &rig->hal)) {
        abort();
    }
}

static size_t frame_of(rig_message m, uint8_t *frame)
{
    uint8_t payload[RIG_MAX_PAYLOAD];
    return rig_frame_encode(payload, rig_encode_payload(&m, payload), frame);
}

static volatile uint32_t sink;

static void report(const char *name, const char *what, double *rounds, int count, unsigned long work)
{
    qsort(rounds, (size_t)count, sizeof *rounds, compare);
    qsort(ticks, (size_t)count, sizeof *ticks, compare);
    printf("{\"case\": \"%s\", \"what\": \"%s\", \"best_ns\": %.1f, \"median_ns\": %.1f, \"best_tsc\": %.1f, "
           "\"median_tsc\": %.1f, \"crc_table\": %d, \"work\": %lu}\n",
           name, what, rounds[0], rounds[count / 2], ticks[0], ticks[count / 2], RIG_CRC32_TABLE, work);
}

/* A frame fed over and over to a device in a given state. */
static void bench_frame(const char *name, const char *what, const uint8_t *frame, size_t length, int rounds,
                        long iterations, void (*prepare)(void))
{
    double times[64];
    fresh();
    if (prepare) {
        prepare();
    }
    for (int r = 0; r < rounds; r++) {
        mark start = begin();
        for (long i = 0; i < iterations; i++) {
            rig->board.tx_length = 0;
            rig_device_receive(&rig->device, frame, length);
        }
        finish(start, iterations, times, r);
    }
    report(name, what, times, rounds, rig->board.frames_written);
}

static void fault(void)
{
    rig->board.estop = true;
    rig_device_poll(&rig->device);
    rig->board.estop = false;
}

static uint32_t f32_bits(float f)
{
    uint32_t b;
    memcpy(&b, &f, sizeof b);
    return b;
}

static void send(rig_message m)
{
    uint8_t frame[RIG_MAX_FRAME];
    size_t n = frame_of(m, frame);
    rig_device_receive(&rig->device, frame, n);
    rig->board.tx_length = 0;
}

/* A device with the loop at `rate_hz`, everything loaded, armed in `mode` (the bar 0.05
   rad from upright to balance, hanging to swing up), then `iterations` polls a period
   apart per round: each poll runs one tick. */
static void bench_loop(const char *name, const char *what, uint8_t mode, uint16_t rate_hz, bool telemetry, int rounds,
                       long iterations)
{
    double times[64];
    if (rig) {
        fake_board_free(&rig->board);
        free(rig);
    }
    rig = calloc(1, sizeof *rig);
    if (!rig) {
        abort();
    }
    fake_board_init(&rig->board, &rig->hal);
    rig_device_config config = fake_board_vector_config();
    config.watchdog_ms = 60000; /* no Ping inside the timed polls (a round is at most 20 s at 1 kHz) */
    config.loop_rate_count = 1;
    config.loop_rates_hz[0] = rate_hz;
    config.max_link_grace_ms = 500;
    if (!rig_device_init(&rig->device, &config, &rig->hal)) {
        abort();
    }
    uint32_t counts = config.counts_per_turn;
    rig->board.encoder_counts = (int32_t)(mode == RIG_ARM_BALANCE ? counts / 2u - counts / 125u : 0u);
    rig_message m;
    memset(&m, 0, sizeof m);
    m.type = RIG_PING;
    send(m);
    const float gain[RIG_GAINS] = {-5.25f, -7.5f, -31.0f, -5.0f, -0.3125f};
    memset(&m, 0, sizeof m);
    m.type = RIG_LOAD_GAIN;
    m.body.load_gain.rate_hz = rate_hz;
    for (unsigned i = 0; i < RIG_GAINS; i++) {
        m.body.load_gain.gain_bits[i] = f32_bits(gain[i]);
    }
    send(m);
    const float period = 1.0f / (float)rate_hz;
    const float rows[4][8] = {
        {1, period, 0, 0, 0, 1, 0, 0}, {0, 1, 0, 0, 0, 0, 1, 0}, {0, 0, 1, period, 0, 0, 0, 1}, {0, 0, 0, 1, 0, 0, 0, 0.2f / period},
    };
    for (uint8_t r = 0; r < 4u; r++) {
        memset(&m, 0, sizeof m);
        m.type = RIG_LOAD_ESTIMATOR;
        m.body.load_estimator.row = r;
        for (unsigned j = 0; j < 4u; j++) {
            m.body.load_estimator.transition_bits[j] = f32_bits(rows[r][j]);
        }
        m.body.load_estimator.input_gain_bits = f32_bits(rows[r][4]);
        for (unsigned j = 0; j < 3u; j++) {
            m.body.load_estimator.correction_bits[j] = f32_bits(rows[r][5 + j]);
        }
        send(m);
    }
    memset(&m, 0, sizeof m);
    m.type = RIG_LOAD_LIMITS;
    m.body.load_limits = (rig_load_limits){.setpoint_um = 0, .angle_limit_urad = 500000, .travel_margin_um = 50000,
                                           .velocity_clip_um_s = 1000000, .innovation_limit_urad = 100000,
                                           .link_grace_ms = 200, .encoder_sign = 1, .tracking_gain_bits = f32_bits(0.2f)};
    send(m);
    const float upright = 58.86f * 2.0f;
    const float su[RIG_SWING_UP_F32] = {58.86f, 0.05f, 4.0f, 20.0f / upright, 1.04f * upright, 20.0f, 3.0f, 1.0f,
                                        0.01f * upright, 0.2f, 1.4f * upright, 0.25f, 3.0f, 0.2f * upright};
    memset(&m, 0, sizeof m);
    m.type = RIG_LOAD_SWING_UP;
    for (unsigned i = 0; i < RIG_SWING_UP_F32; i++) {
        m.body.load_swing_up.f32_bits[i] = f32_bits(su[i]);
    }
    m.body.load_swing_up.timeout_ms = 65000;
    m.body.load_swing_up.max_attempts = 3;
    send(m);
    if (telemetry) {
        memset(&m, 0, sizeof m);
        m.type = RIG_START_TELEMETRY;
        m.body.start_telemetry.rate_hz = 1000;
        send(m);
    }
    uint64_t step_us = 1000000u / rate_hz;
    for (int i = 0; i < 8; i++) { /* the tracking estimate runs */
        rig->board.now_us += step_us;
        rig_device_poll(&rig->device);
    }
    memset(&m, 0, sizeof m);
    m.type = RIG_ARM;
    m.body.arm.mode = mode;
    send(m);
    for (int r = 0; r < rounds; r++) {
        memset(&m, 0, sizeof m);
        m.type = RIG_PING; /* between the timed polls: the watchdog (60 s) fed */
        send(m);
        mark start = begin();
        for (long i = 0; i < iterations; i++) {
            rig->board.tx_length = 0;
            rig->board.now_us += step_us;
            rig_device_poll(&rig->device);
        }
        finish(start, iterations, times, r);
    }
    if (!(rig->device.state.loop.phase == (mode == RIG_ARM_BALANCE ? RIG_PHASE_BALANCING : RIG_PHASE_SWINGING))) {
        fprintf(stderr, "%s: the loop left its phase (%u, stop %u): the figures are not of ticks\n", name,
                rig->device.state.loop.phase, rig->device.state.loop.stop_reason);
        exit(1);
    }
    report(name, what, times, rounds, rig->board.frames_written);
}

int main(int argc, char **argv)
{
    int rounds = 15;
    long iterations = 20000;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (strcmp(argv[i], "--rounds") == 0) {
            rounds = atoi(argv[i + 1]);
        } else if (strcmp(argv[i], "--iterations") == 0) {
            iterations = atol(argv[i + 1]);
        }
    }
    if (rounds < 1 || rounds > 64 || iterations < 1) {
        fprintf(stderr, "usage: %s [--rounds 1..64] [--iterations N]\n", argv[0]);
        return 2;
    }
    uint8_t frame[RIG_MAX_FRAME];
    size_t n;
    rig_message m;

    memset(&m, 0, sizeof m);
    m.type = RIG_SET_VELOCITY;
    m.body.set_velocity.velocity_um_s = 250000;
    n = frame_of(m, frame);
    bench_frame("set_velocity", "SetVelocity accepted (13 B, no answer)", frame, n, rounds, iterations, NULL);
    m.body.set_velocity.velocity_um_s = 9000000;
    n = frame_of(m, frame);
    bench_frame("set_velocity_refused", "SetVelocity beyond max: Nack", frame, n, rounds, iterations, NULL);
    m.body.set_velocity.velocity_um_s = 250000;
    n = frame_of(m, frame);
    bench_frame("set_velocity_faulted", "SetVelocity while faulted: Nack", frame, n, rounds, iterations, fault);
    memset(&m, 0, sizeof m);
    m.type = RIG_PING;
    n = frame_of(m, frame);
    bench_frame("ping", "Ping: Ack", frame, n, rounds, iterations, NULL);
    m.type = RIG_CLEAR_FAULTS;
    n = frame_of(m, frame);
    bench_frame("clear_faults", "ClearFaults: Ack", frame, n, rounds, iterations, NULL);
    m.type = RIG_START_TELEMETRY;
    m.body.start_telemetry.rate_hz = 1000;
    n = frame_of(m, frame);
    bench_frame("start_telemetry", "StartTelemetry: Ack", frame, n, rounds, iterations, NULL);
    memset(&m, 0, sizeof m);
    m.type = RIG_HELLO;
    m.body.hello.protocol_version = RIG_PROTOCOL_VERSION;
    n = frame_of(m, frame);
    bench_frame("hello", "Hello: HelloReply (54 B frame)", frame, n, rounds, iterations, NULL);
    memset(&m, 0, sizeof m);
    m.type = RIG_GET_CAPABILITIES;
    n = frame_of(m, frame);
    bench_frame("get_capabilities", "GetCapabilities: Capabilities", frame, n, rounds, iterations, NULL);
    m.type = RIG_GET_DIAGNOSTICS;
    n = frame_of(m, frame);
    bench_frame("get_diagnostics", "GetDiagnostics: Diagnostics (43 B payload)", frame, n, rounds,
                iterations, NULL);
    uint8_t payload[RIG_MAX_PAYLOAD];
    memset(payload, 0x5A, sizeof payload);
    n = rig_frame_encode(payload, sizeof payload, frame);
    frame[10] ^= 1u; /* the longest frame, failing its CRC at the end */
    bench_frame("bad_crc_64", "64-byte payload failing its CRC (no answer)", frame, n, rounds, iterations, NULL);
    const uint8_t unknown[] = {0x55, 1, 0};
    n = rig_frame_encode(unknown, sizeof unknown, frame);
    bench_frame("unknown_type", "unknown type: Nack", frame, n, rounds, iterations, NULL);

    /* polls: idle, and one that takes a telemetry sample */
    double times[64];
    fresh();
    for (int r = 0; r < rounds; r++) {
        mark start = begin();
        for (long i = 0; i < iterations; i++) {
            rig->board.now_us += 10;
            rig_device_poll(&rig->device);
        }
        finish(start, iterations, times, r);
    }
    report("poll_idle", "poll, nothing due (watchdog, inputs, travel)", times, rounds, 0);
    fresh();
    memset(&m, 0, sizeof m);
    m.type = RIG_START_TELEMETRY;
    m.body.start_telemetry.rate_hz = 1000;
    n = frame_of(m, frame);
    rig_device_receive(&rig->device, frame, n);
    for (int r = 0; r < rounds; r++) {
        mark start = begin();
        for (long i = 0; i < iterations; i++) {
            rig->board.tx_length = 0;
            rig->board.now_us += 1000;
            rig_device_poll(&rig->device);
        }
        finish(start, iterations, times, r);
    }
    report("poll_telemetry", "poll taking a telemetry sample (37 B frame)", times, rounds, rig->board.frames_written);

    /* a poll writing a failed output again (DRIVE_FAULT latched, the enable output refused) */
    fresh();
    rig->board.fail_enable = true;
    memset(&m, 0, sizeof m);
    m.type = RIG_PING; /* a session: the drive is to be engaged */
    n = frame_of(m, frame);
    rig_device_receive(&rig->device, frame, n);
    for (int r = 0; r < rounds; r++) {
        mark start = begin();
        for (long i = 0; i < iterations; i++) {
            rig->board.tx_length = 0;
            rig->board.now_us += 10;
            rig_device_poll(&rig->device);
        }
        finish(start, iterations, times, r);
    }
    report("poll_output_retry", "poll writing a refused output again", times, rounds, 0);

    /* the worst pass of the boards' main loop: a sample due, then 64 received bytes of
       GetDiagnostics frames (the costliest answer per byte received), each answered */
    fresh();
    memset(&m, 0, sizeof m);
    m.type = RIG_START_TELEMETRY;
    m.body.start_telemetry.rate_hz = 1000;
    n = frame_of(m, frame);
    rig_device_receive(&rig->device, frame, n);
    uint8_t chunk[64];
    size_t chunk_length = 0;
    unsigned queries = 0;
    memset(&m, 0, sizeof m);
    m.type = RIG_GET_DIAGNOSTICS;
    for (;;) {
        m.seq = (uint16_t)(queries + 1u);
        n = frame_of(m, frame);
        if (chunk_length + n > sizeof chunk) {
            break;
        }
        memcpy(chunk + chunk_length, frame, n);
        chunk_length += n;
        queries++;
    }
    for (int r = 0; r < rounds; r++) {
        mark start = begin();
        for (long i = 0; i < iterations; i++) {
            rig->board.tx_length = 0;
            rig->board.now_us += 1000;
            rig_device_poll(&rig->device);
            rig_device_receive(&rig->device, chunk, chunk_length);
        }
        finish(start, iterations, times, r);
    }
    char what[96];
    snprintf(what, sizeof what, "main-loop pass: a sample and %u GetDiagnostics in 64 B, all answered", queries);
    report("pass_worst", what, times, rounds, rig->board.frames_written);

    /* the balance loop's ticks: balancing at 1 kHz with telemetry and its LoopReport at
       each tick (the costliest pass of a 1 kHz loop), balancing and swinging up at 10 kHz
       without telemetry (the tick alone) */
    bench_loop("tick_balance_telemetry_1k", "poll running a balancing tick, its telemetry and LoopReport (1 kHz)",
               RIG_ARM_BALANCE, 1000, true, rounds, iterations);
    bench_loop("tick_balance_10k", "poll running a balancing tick (10 kHz, no telemetry)", RIG_ARM_BALANCE, 10000,
               false, rounds, iterations);
    bench_loop("tick_swing_10k", "poll running a swing-up tick (10 kHz, no telemetry)", RIG_ARM_SWING_UP, 10000,
               false, rounds, iterations);

    /* the CRC alone over a telemetry payload */
    uint8_t bytes[31];
    memset(bytes, 0xA5, sizeof bytes);
    for (int r = 0; r < rounds; r++) {
        mark start = begin();
        for (long i = 0; i < iterations; i++) {
            bytes[0] = (uint8_t)i;
            sink += rig_crc32(bytes, sizeof bytes);
        }
        finish(start, iterations, times, r);
    }
    report("crc32_31", "CRC-32 of 31 bytes (a telemetry payload)", times, rounds, 0);
    fake_board_free(&rig->board);
    free(rig);
    return 0;
}
