/*
 * The balance loop on the device (PROTOCOL.md 5.10, rig_loop.h) against the fake board:
 * the fixed-point arithmetic against libm and exact rationals, the loads' ranges, Arm's
 * refusals, the LQR command against the same product in double precision, each of the
 * loop's own stops (a quick stop without the host), the link grace and the controlled
 * stop after it, the commands a running loop refuses, the reports beside the telemetry.
 * Built twice (RIG_FW_SIM=1 and 0) with the sanitizers. Host only (libm, doubles).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fake_board.h"
#include "rig_device.h"
#include "rig_loop.h"
#include "test_util.h"

#define MAX_SEEN 8192
#define RATE_HZ 1000u
#define COUNTS 16384
#define PI_D 3.14159265358979323846

typedef struct {
    fake_board board;
    rig_hal hal;
    rig_device device;
    uint16_t host_seq;
    rig_message seen[MAX_SEEN];
    size_t count;
} rig;

static rig *t;

static uint32_t bits_of(float f)
{
    uint32_t b;
    memcpy(&b, &f, sizeof b);
    return b;
}

static rig_device_config loop_config(void)
{
    rig_device_config c = fake_board_vector_config();
    c.loop_rate_count = 3;
    c.loop_rates_hz[0] = 500;
    c.loop_rates_hz[1] = 1000;
    c.loop_rates_hz[2] = 2000;
    c.max_link_grace_ms = 500;
    return c;
}

static void setup(void)
{
    t = calloc(1, sizeof *t);
    if (!t) {
        abort();
    }
    fake_board_init(&t->board, &t->hal);
    rig_device_config c = loop_config();
    if (!rig_device_init(&t->device, &c, &t->hal)) {
        fprintf(stderr, "rig_device_init refused the loop configuration\n");
        abort();
    }
}

static void teardown(void)
{
    fake_board_free(&t->board);
    free(t);
    t = NULL;
}

static uint16_t send_message(rig_message m)
{
    uint8_t payload[RIG_MAX_PAYLOAD];
    uint8_t frame[RIG_MAX_FRAME];
    m.seq = t->host_seq++;
    size_t length = rig_encode_payload(&m, payload);
    size_t size = rig_frame_encode(payload, length, frame);
    if (size == 0) {
        abort();
    }
    rig_device_receive(&t->device, frame, size);
    return m.seq;
}

static uint16_t cmd(uint8_t type) { return send_message((rig_message){.type = type}); }

static size_t take(void)
{
    t->count = fake_board_take(&t->board, t->seen, MAX_SEEN);
    return t->count;
}

static int answer_now(uint16_t seq)
{
    take();
    int found = -1;
    for (size_t i = 0; i < t->count; i++) {
        const rig_message *m = &t->seen[i];
        if (m->type == RIG_ACK && m->body.ack.acked_seq == seq) {
            found = 0;
        } else if (m->type == RIG_NACK && m->body.nack.acked_seq == seq) {
            found = m->body.nack.reason;
        }
    }
    return found;
}

static const rig_message *last_of(uint8_t type)
{
    for (size_t i = t->count; i > 0; i--) {
        if (t->seen[i - 1].type == type) {
            return &t->seen[i - 1];
        }
    }
    return NULL;
}

/* the clock in 250 us steps (the simulator's physics), polling after each */
static void run_for(uint64_t dt_us) { fake_board_advance(&t->board, &t->device, t->board.now_us + dt_us, 250); }

static void set_angle(double alpha)
{
    t->board.encoder_counts = (int32_t)lround((alpha + PI_D) * COUNTS / (2.0 * PI_D));
}

static const float GAIN[RIG_GAINS] = {-5.25f, -7.5f, -31.0f, -5.0f, -0.3125f};

static uint16_t load_gain(uint16_t rate, const float gain[RIG_GAINS])
{
    rig_message m = {.type = RIG_LOAD_GAIN};
    m.body.load_gain.rate_hz = rate;
    for (unsigned i = 0; i < RIG_GAINS; i++) {
        m.body.load_gain.gain_bits[i] = bits_of(gain[i]);
    }
    return send_message(m);
}

/* the tracking filter as the estimator: x and x' measured, alpha measured, alpha' filtered */
static void load_rows_but(float gamma, int skipped);

static void load_rows(float gamma) { load_rows_but(gamma, -1); }

/* the four rows but `skipped` (-1: all four) */
static void load_rows_but(float gamma, int skipped)
{
    const float period = 1.0f / (float)RATE_HZ;
    const float rows[4][8] = {
        {1, period, 0, 0, 0, 1, 0, 0},
        {0, 1, 0, 0, 0, 0, 1, 0},
        {0, 0, 1, period, 0, 0, 0, 1},
        {0, 0, 0, 1, 0, 0, 0, gamma / period},
    };
    for (uint8_t r = 0; r < 4u; r++) {
        if ((int)r == skipped) {
            continue;
        }
        rig_message m = {.type = RIG_LOAD_ESTIMATOR};
        m.body.load_estimator.row = r;
        for (unsigned j = 0; j < 4u; j++) {
            m.body.load_estimator.transition_bits[j] = bits_of(rows[r][j]);
        }
        m.body.load_estimator.input_gain_bits = bits_of(rows[r][4]);
        for (unsigned j = 0; j < 3u; j++) {
            m.body.load_estimator.correction_bits[j] = bits_of(rows[r][5 + j]);
        }
        send_message(m);
    }
}

static rig_load_limits limits(void)
{
    rig_load_limits l = {.setpoint_um = 0, .angle_limit_urad = 500000, .travel_margin_um = 50000,
                         .velocity_clip_um_s = 1000000, .innovation_limit_urad = 100000, .link_grace_ms = 200,
                         .encoder_sign = 1, .tracking_gain_bits = bits_of(0.2f)};
    return l;
}

static uint16_t load_limits(rig_load_limits l)
{
    rig_message m = {.type = RIG_LOAD_LIMITS};
    m.body.load_limits = l;
    return send_message(m);
}

static uint16_t arm(uint8_t mode)
{
    rig_message m = {.type = RIG_ARM};
    m.body.arm.mode = mode;
    return send_message(m);
}

static uint16_t disarm(uint8_t mode)
{
    rig_message m = {.type = RIG_DISARM};
    m.body.disarm.mode = mode;
    return send_message(m);
}

/* the nominal plant's swing-up (configs/balance.yaml) */
static uint16_t load_swing_up_ms(uint16_t timeout_ms);

static uint16_t load_swing_up(void) { return load_swing_up_ms(15000); }

static uint16_t load_swing_up_ms(uint16_t timeout_ms)
{
    const float upright = 58.86f * 2.0f;
    const float f[RIG_SWING_UP_F32] = {58.86f, 0.05f, 4.0f, 20.0f / upright, 1.04f * upright, 20.0f, 3.0f, 1.0f,
                                       0.01f * upright, 0.2f, 1.4f * upright, 0.25f, 3.0f, 0.2f * upright};
    rig_message m = {.type = RIG_LOAD_SWING_UP};
    for (unsigned i = 0; i < RIG_SWING_UP_F32; i++) {
        m.body.load_swing_up.f32_bits[i] = bits_of(f[i]);
    }
    m.body.load_swing_up.timeout_ms = timeout_ms;
    m.body.load_swing_up.max_attempts = 3;
    return send_message(m);
}

static uint16_t load_let_down_ms(uint16_t timeout_ms, uint16_t settle_ms);

static uint16_t load_let_down(void) { return load_let_down_ms(15000, 500); }

static uint16_t load_let_down_ms(uint16_t timeout_ms, uint16_t settle_ms)
{
    const float f[RIG_LET_DOWN_F32] = {0.6f, 5.0f, 1.0f, 0.002f * 117.72f, 0.01f};
    rig_message m = {.type = RIG_LOAD_LET_DOWN};
    for (unsigned i = 0; i < RIG_LET_DOWN_F32; i++) {
        m.body.load_let_down.f32_bits[i] = bits_of(f[i]);
    }
    m.body.load_let_down.timeout_ms = timeout_ms;
    m.body.load_let_down.settle_ms = settle_ms;
    return send_message(m);
}

/* the bar held still at alpha for 100 ms (pinged): the tracking estimate forgets how it got there */
static void hold_at(double alpha)
{
    set_angle(alpha);
    for (int i = 0; i < 4; i++) {
        cmd(RIG_PING);
        run_for(25000);
    }
    take();
}

/* a session, everything loaded, the tracking estimate running */
static void loaded(void)
{
    cmd(RIG_PING);
    load_gain(RATE_HZ, GAIN);
    load_rows(0.2f);
    load_limits(limits());
    run_for(5000);
    take();
}

/* -- the arithmetic ------------------------------------------------------------------ */

static void test_shifts_and_coefficients(void)
{
    CHECK(rig_asr(-1, 1) == -1 && rig_asr(-3, 1) == -2 && rig_asr(5, 1) == 2 && rig_asr(-(1LL << 62), 62) == -1,
          "asr is floor division by a power of two");
    rig_term one;
    CHECK(rig_term_of(bits_of(1.0f), RIG_Q_X, RIG_Q_X, &one) && rig_round_guard(rig_term_apply(&one, 123456789)) == 123456789,
          "1.0 maps a value onto itself exactly");
    rig_term half;
    CHECK(rig_term_of(bits_of(-0.5f), RIG_Q_A, RIG_Q_W, &half), "-0.5 from Q29 to Q25");
    CHECK(rig_round_guard(rig_term_apply(&half, 1LL << 29)) == -(1LL << 24), "-0.5 rad/s of 1 rad: -2^24 in Q25");
    rig_term k;
    CHECK(!rig_term_of(0x7F800000u, RIG_Q_X, RIG_Q_X, &k) && !rig_term_of(0xFFC00000u, RIG_Q_X, RIG_Q_X, &k),
          "infinity and NaN are refused");
    CHECK(!rig_term_of(bits_of(1e30f), RIG_Q_X, RIG_Q_X, &k), "a coefficient too large for its target is refused");
    CHECK(rig_term_of(bits_of(1e-40f), RIG_Q_X, RIG_Q_X, &k) && rig_round_guard(rig_term_apply(&k, 1LL << 30)) == 0,
          "a subnormal is a coefficient, too small to show");
    CHECK(rig_term_of(bits_of(-0.0f), RIG_Q_X, RIG_Q_X, &k) && k.m == 0, "-0 is 0");
    double worst = 0.0;
    for (int i = -2000; i <= 2000; i++) {
        double a = PI_D * i / 2000.0;
        int64_t q = llround(a * (double)(1LL << 29));
        double c = (double)rig_cos_q30(q) / (double)(1LL << 30);
        double err = fabs(c - cos((double)q / (double)(1LL << 29)));
        worst = err > worst ? err : worst;
    }
    CHECK(worst < 1e-7, "cos in Q30 within 1e-7 of libm over [-pi, pi] (the energy to 1e-7 relative)");
}

static void test_encoder_angle(void)
{
    rig_loop loop;
    CHECK(rig_loop_init(&loop, COUNTS, -400000, 400000, 1500000, 500), "a loop on the vectors' device");
    CHECK(!rig_loop_init(&loop, COUNTS, -2000000, 400000, 1500000, 500), "a travel reaching 2 m is refused");
    CHECK(!rig_loop_init(&loop, 0, -400000, 400000, 1500000, 500), "no counts per turn is refused");
    rig_loop_init(&loop, COUNTS, -400000, 400000, 1500000, 500);
    double worst = 0.0;
    const int32_t counts[] = {0, 1, 8191, 8192, 8193, 16383, 16384, -1, -8192, -100000, 2147483647, -2147483647 - 1};
    for (int sign = -1; sign <= 1; sign += 2) {
        loop.encoder_sign = (int8_t)sign;
        for (unsigned i = 0; i < sizeof counts / sizeof counts[0]; i++) {
            double theta = sign * 2.0 * PI_D * (double)counts[i] / COUNTS;
            double alpha = remainder(theta - PI_D, 2.0 * PI_D);
            if (alpha >= PI_D - 1e-12) {
                alpha -= 2.0 * PI_D;
            }
            double got = (double)rig_loop_alpha(&loop, counts[i]) / (double)(1LL << 29);
            worst = fabs(got - alpha) > worst ? fabs(got - alpha) : worst;
        }
    }
    CHECK(worst < 1e-8, "alpha from counts (either sign, any turn, int32 extremes) within 1e-8 rad");
    loop.encoder_sign = 1;
    CHECK(rig_loop_alpha(&loop, 8192) == 0, "upright (half a turn) is alpha 0");
    CHECK(rig_loop_alpha(&loop, 0) == rig_loop_alpha(&loop, 16384) && rig_loop_alpha(&loop, 0) < 0, "hanging is -pi");
}

/* -- loads and Arm ---------------------------------------------------------------------- */

static void test_loads_are_checked(void)
{
    setup();
    cmd(RIG_PING);
    CHECK(answer_now(load_gain(333, GAIN)) == RIG_NACK_OUT_OF_RANGE, "a rate not offered");
    float huge[RIG_GAINS] = {1e30f, 0, 0, 0, 0};
    CHECK(answer_now(load_gain(RATE_HZ, huge)) == RIG_NACK_OUT_OF_RANGE, "a gain beyond its format");
    CHECK(answer_now(arm(RIG_ARM_BALANCE)) == RIG_NACK_INCOMPLETE, "Arm before the loads");
    CHECK(answer_now(load_gain(RATE_HZ, GAIN)) == 0, "the gain");
    load_rows(0.2f);
    rig_load_limits l = limits();
    l.travel_margin_um = 400000;
    CHECK(answer_now(load_limits(l)) == RIG_NACK_OUT_OF_RANGE, "a margin that leaves no travel");
    l = limits();
    l.velocity_clip_um_s = 1500001;
    CHECK(answer_now(load_limits(l)) == RIG_NACK_OUT_OF_RANGE, "a clip above the device's maximum");
    l = limits();
    l.link_grace_ms = 501;
    CHECK(answer_now(load_limits(l)) == RIG_NACK_OUT_OF_RANGE, "a grace above the device's longest");
    l = limits();
    l.tracking_gain_bits = bits_of(1.5f);
    CHECK(answer_now(load_limits(l)) == RIG_NACK_OUT_OF_RANGE, "a tracking gain above 1");
    l = limits();
    l.setpoint_um = 360000;
    CHECK(answer_now(load_limits(l)) == RIG_NACK_OUT_OF_RANGE, "a set-point outside the travel less the margin");
    CHECK(answer_now(load_limits(limits())) == 0, "the limits");
    CHECK(answer_now(arm(RIG_ARM_BALANCE)) == RIG_NACK_INCOMPLETE, "Arm before two tracking ticks");
    CHECK(answer_now(arm(RIG_ARM_SWING_UP)) == RIG_NACK_INCOMPLETE, "a swing-up without its law");
    CHECK(answer_now(disarm(RIG_DISARM_LET_DOWN)) == RIG_NACK_INCOMPLETE, "a let-down without its law");
    run_for(3000);
    set_angle(0.6);
    CHECK(answer_now(arm(RIG_ARM_BALANCE)) == RIG_NACK_OUT_OF_RANGE, "the bar beyond the angle limit");
    set_angle(0.02);
    t->board.position_um = 360000;
    CHECK(answer_now(arm(RIG_ARM_BALANCE)) == RIG_NACK_OUT_OF_RANGE, "the cart outside the margins");
    t->board.position_um = 0;
    cmd(RIG_ESTOP);
    CHECK(answer_now(arm(RIG_ARM_BALANCE)) == RIG_NACK_FAULTED, "a fault latched");
    teardown();
}

/* -- the run --------------------------------------------------------------------------- */

static void test_the_lqr_command_is_the_fixed_point_of_minus_k_z(void)
{
    setup();
    loaded();
    t->board.position_um = 10000;
    t->board.velocity_um_s = -10000;
    hold_at(0.02);
    uint16_t seq = arm(RIG_ARM_BALANCE);
    CHECK(answer_now(seq) == 0, "armed");
    CHECK((rig_device_status(&t->device) & RIG_STATUS_LOOP_RUNNING) != 0, "LOOP_RUNNING");
    double alpha = (double)rig_loop_alpha(&t->device.state.loop, t->board.encoder_counts) / (double)(1LL << 29);
    run_for(1000); /* the first tick: the command computed from the state */
    run_for(1000); /* the next applies it */
    double z[RIG_GAINS] = {0.01, -0.01, alpha, 0.0, 0.0}; /* u_prev: the velocity commanded at Arm, 0 */
    double u = 0.0;
    for (unsigned j = 0; j < RIG_GAINS; j++) {
        u -= (double)GAIN[j] * z[j];
    }
    CHECK(u > 0.5 && u < 1.0 && fabs(t->board.drive_velocity_um_s - u * 1e6) <= 1.0, "the drive follows -K z, to 1 um/s");
    cmd(RIG_PING);
    take();
    teardown();
}

static void test_the_loop_stops_itself_at_the_angle_limit(void)
{
    setup();
    loaded();
    rig_message start = {.type = RIG_START_TELEMETRY};
    start.body.start_telemetry.rate_hz = 1000;
    send_message(start);
    hold_at(0.01);
    CHECK(answer_now(arm(RIG_ARM_BALANCE)) == 0, "armed");
    run_for(10000);
    take();
    size_t telemetry = 0, reports = 0, paired = 0;
    for (size_t i = 0; i < t->count; i++) {
        if (t->seen[i].type == RIG_TELEMETRY) {
            telemetry++;
            if (i + 1 < t->count && t->seen[i + 1].type == RIG_LOOP_REPORT
                && t->seen[i + 1].body.loop_report.device_time_us == t->seen[i].body.telemetry.device_time_us) {
                paired++;
            }
        }
        reports += t->seen[i].type == RIG_LOOP_REPORT;
    }
    CHECK(telemetry >= 9 && paired == telemetry && reports == telemetry, "every sample followed by its tick's report");
    set_angle(0.51);
    run_for(1000);
    take();
    const rig_message *r = last_of(RIG_LOOP_REPORT);
    CHECK(r != NULL && r->body.loop_report.phase == RIG_PHASE_IDLE && r->body.loop_report.stop_reason == RIG_STOP_ANGLE,
          "the report says it stopped at the angle limit");
    CHECK(rig_device_faults(&t->device) == RIG_FAULT_LOOP_STOPPED, "LOOP_STOPPED latched");
    CHECK(t->board.quick_stop && t->board.drive_velocity_um_s == 0, "the quick stop, without the host");
    CHECK((rig_device_status(&t->device) & RIG_STATUS_LOOP_RUNNING) == 0, "not running");
    teardown();
}

static void test_travel_estimator_and_overrun_stops(void)
{
    /* the cart beyond the travel less the margin */
    setup();
    loaded();
    hold_at(0.0);
    arm(RIG_ARM_BALANCE);
    run_for(2000);
    t->board.position_um = 350001;
    run_for(1000);
    take();
    CHECK(last_of(RIG_LOOP_REPORT) && last_of(RIG_LOOP_REPORT)->body.loop_report.stop_reason == RIG_STOP_TRAVEL,
          "TRAVEL at 1 um past the margin");
    CHECK(rig_device_faults(&t->device) == RIG_FAULT_LOOP_STOPPED && t->board.quick_stop, "quick stop");
    teardown();
    /* an angle that jumps: the innovation beyond its limit */
    setup();
    loaded();
    hold_at(0.0);
    arm(RIG_ARM_BALANCE);
    run_for(3000);
    set_angle(0.3); /* within the angle limit, a jump of 0.3 rad in one tick */
    run_for(1000);
    take();
    CHECK(last_of(RIG_LOOP_REPORT) && last_of(RIG_LOOP_REPORT)->body.loop_report.stop_reason == RIG_STOP_ESTIMATOR,
          "ESTIMATOR on a 0.3 rad jump with a 0.1 rad innovation limit");
    teardown();
    /* a main loop that stalls for 16 ticks */
    setup();
    loaded();
    hold_at(0.0);
    arm(RIG_ARM_BALANCE);
    run_for(3000);
    t->board.now_us = t->device.state.next_tick_us + 15u * 1000u; /* a poll 15 periods late */
    rig_device_poll(&t->device);
    CHECK(t->device.state.loop.phase == RIG_PHASE_BALANCING && t->device.state.loop.overruns == 15,
          "15 ticks missed: counted, the loop goes on");
    t->board.now_us = t->device.state.next_tick_us; /* on time again: the run of misses ends */
    rig_device_poll(&t->device);
    t->board.now_us = t->device.state.next_tick_us + 15u * 1000u;
    rig_device_poll(&t->device);
    CHECK(t->device.state.loop.phase == RIG_PHASE_BALANCING && t->device.state.loop.overruns == 30,
          "15 more, not in a row with the first: it goes on");
    t->board.now_us = t->device.state.next_tick_us + 16u * 1000u;
    rig_device_poll(&t->device);
    take();
    CHECK(last_of(RIG_LOOP_REPORT) && last_of(RIG_LOOP_REPORT)->body.loop_report.stop_reason == RIG_STOP_OVERRUN,
          "16 in a row: OVERRUN");
    teardown();
}

static void test_commands_a_running_loop_refuses(void)
{
    setup();
    loaded();
    hold_at(0.0);
    arm(RIG_ARM_BALANCE);
    run_for(2000);
    rig_message v = {.type = RIG_SET_VELOCITY};
    v.body.set_velocity.velocity_um_s = 1000;
    CHECK(answer_now(send_message(v)) == RIG_NACK_BUSY, "SetVelocity: BUSY");
    rig_message c = {.type = RIG_CLAMP};
    c.body.clamp.clamped = false;
    CHECK(answer_now(send_message(c)) == RIG_NACK_BUSY, "Clamp(false): BUSY");
    CHECK(answer_now(cmd(RIG_ZERO_ENCODER)) == RIG_NACK_BUSY, "ZeroEncoder: BUSY");
    CHECK(answer_now(load_limits(limits())) == RIG_NACK_BUSY, "LoadLimits: BUSY");
    CHECK(answer_now(load_gain(2000, GAIN)) == RIG_NACK_BUSY, "a gain for another rate: BUSY");
    CHECK(answer_now(load_gain(RATE_HZ, GAIN)) == 0, "new gains for its rate: from the next tick");
    CHECK(answer_now(arm(RIG_ARM_BALANCE)) == 0, "Arm again: nothing changes");
    uint16_t seq = disarm(RIG_DISARM_STOP);
    take();
    CHECK(t->count == 2 && t->seen[0].type == RIG_LOOP_REPORT && t->seen[0].body.loop_report.stop_reason == RIG_STOP_DISARM
              && t->seen[1].type == RIG_ACK && t->seen[1].body.ack.acked_seq == seq,
          "Disarm: the stop's report, then the Ack");
    CHECK(rig_device_faults(&t->device) == 0 && t->board.drive_velocity_um_s == 0 && !t->board.quick_stop,
          "velocity zero, no fault");
    arm(RIG_ARM_BALANCE);
    run_for(2000);
    c.body.clamp.clamped = true;
    send_message(c);
    take();
    CHECK(last_of(RIG_LOOP_REPORT) && last_of(RIG_LOOP_REPORT)->body.loop_report.stop_reason == RIG_STOP_CLAMP
              && t->board.clamp,
          "Clamp(true): CLAMP, clamped");
    teardown();
}

static void test_link_loss_grace_then_stop(void)
{
    setup();
    loaded();
    hold_at(0.0);
    arm(RIG_ARM_BALANCE); /* the last command: the watchdog (100 ms) runs from here */
    run_for(100250);
    CHECK((t->device.state.loop.flags & RIG_LOOP_FLAG_GRACE) != 0 && rig_device_faults(&t->device) == 0,
          "the watchdog expired: GRACE, still balancing");
    cmd(RIG_PING);
    run_for(1000);
    CHECK((t->device.state.loop.flags & RIG_LOOP_FLAG_GRACE) == 0, "a Ping within the grace: running again");
    run_for(100000 + 200000 + 250);
    take();
    CHECK(last_of(RIG_LOOP_REPORT) && last_of(RIG_LOOP_REPORT)->body.loop_report.stop_reason == RIG_STOP_LINK_LOST,
          "the grace ran out: LINK_LOST");
    CHECK(rig_device_faults(&t->device) == RIG_FAULT_WATCHDOG && t->board.quick_stop && !t->device.state.watchdog_armed,
          "WATCHDOG latched, a quick stop, the session over");
    teardown();
}

static void test_link_loss_with_a_let_down_is_a_controlled_stop(void)
{
    setup();
    loaded();
    load_swing_up();
    load_let_down();
    hold_at(0.0);
    arm(RIG_ARM_BALANCE);
    run_for(100000 + 200000 + 1000);
    take();
    CHECK(t->device.state.loop.phase == RIG_PHASE_LETTING_DOWN
              && (t->device.state.loop.flags & RIG_LOOP_FLAG_LINK_LOST) != 0 && rig_device_faults(&t->device) == 0,
          "after the grace: letting down on its own, the drive still engaged");
    CHECK(t->board.enable && !t->board.quick_stop, "enabled");
    set_angle(-PI_D); /* the bar hangs still, the cart is still */
    t->board.velocity_um_s = 0;
    run_for(600000);
    take();
    CHECK(last_of(RIG_LOOP_REPORT) && last_of(RIG_LOOP_REPORT)->body.loop_report.stop_reason == RIG_STOP_LINK_LOST,
          "settled: LINK_LOST");
    CHECK(rig_device_faults(&t->device) == RIG_FAULT_WATCHDOG && t->board.quick_stop, "then WATCHDOG and the quick stop");
    teardown();
}

static void test_hello_and_faults_stop_the_loop(void)
{
    setup();
    loaded();
    hold_at(0.0);
    arm(RIG_ARM_BALANCE);
    run_for(2000);
    t->board.estop = true;
    run_for(250);
    take();
    CHECK(last_of(RIG_LOOP_REPORT) && last_of(RIG_LOOP_REPORT)->body.loop_report.stop_reason == RIG_STOP_FAULT,
          "the e-stop button: FAULT");
    CHECK((rig_device_faults(&t->device) & RIG_FAULT_ESTOP) != 0, "ESTOP latched");
    t->board.estop = false;
    run_for(250);
    cmd(RIG_CLEAR_FAULTS);
    rig_message c = {.type = RIG_CLAMP};
    c.body.clamp.clamped = false;
    send_message(c);
    run_for(2000);
    CHECK(answer_now(arm(RIG_ARM_BALANCE)) == 0, "armed again");
    rig_message hello = {.type = RIG_HELLO};
    hello.body.hello.protocol_version = 2;
    send_message(hello);
    take();
    CHECK(t->count == 2 && t->seen[0].type == RIG_LOOP_REPORT && t->seen[0].body.loop_report.stop_reason == RIG_STOP_DISARM
              && t->seen[1].type == RIG_HELLO_REPLY,
          "Hello: the loop stops (DISARM), then HelloReply");
    teardown();
}

static void test_capabilities_announce_the_loop(void)
{
    setup();
    cmd(RIG_GET_CAPABILITIES);
    take();
    const rig_message *c = last_of(RIG_CAPABILITIES);
    CHECK(c && (c->body.capabilities.features & RIG_FEATURE_CONTROLLER) != 0 && c->body.capabilities.rate_count == 3
              && c->body.capabilities.rates_hz[2] == 2000 && c->body.capabilities.max_link_grace_ms == 500,
          "Capabilities: CONTROLLER, the rates and the longest grace");
    teardown();
    rig_device_config bad = loop_config();
    bad.loop_rates_hz[1] = 3000; /* not a whole number of microseconds */
    rig_device d;
    fake_board board;
    rig_hal hal;
    fake_board_init(&board, &hal);
    CHECK(!rig_device_init(&d, &bad, &hal), "a loop rate whose period is not whole microseconds is refused");
    bad = loop_config();
    bad.features = RIG_FEATURE_CONTROLLER;
    CHECK(!rig_device_init(&d, &bad, &hal), "the CONTROLLER flag is the loop rates', not the board's");
    bad = loop_config();
    bad.travel_max_um = 2500000;
    CHECK(!rig_device_init(&d, &bad, &hal), "a loop on a travel beyond 2 m is refused");
    fake_board_free(&board);
}

/* -- the end switches and the travel rule (PROTOCOL.md 5.10) -------------------------- */

/* The command one step of `live` computes for the input, the loop copied first. */
static int32_t step_copy(const rig_loop *live, const rig_loop_input *in, bool at_min, bool at_max, uint8_t *stop)
{
    rig_loop copy = *live;
    bool changed = false;
    *stop = rig_loop_step(&copy, in, 1u, at_min, at_max, &changed);
    return copy.u1;
}

/* For cart states on both sides of the set-point and both directions of motion: the command
 * at a limit is the free command with its outward part removed (on either side), and the
 * free command takes both signs. Returns how many states were checked. */
static int travel_rule_holds(const rig_loop *live, const char *phase)
{
    int negative = 0, positive = 0, checked = 0, wrong = 0;
    for (int k = -8; k <= 8; k++) {
        for (int j = -4; j <= 4; j++) {
            rig_loop l = *live;
            int32_t x = (int32_t)lround(k * 0.02 * (1 << 30));
            int32_t v = (int32_t)lround(j * 0.25 * (1 << 27));
            l.tracking[0] = l.estimate[0] = x;
            l.tracking[1] = l.estimate[1] = v;
            rig_loop_input in = {.x_um = (int32_t)lround(k * 20000.0), .x = x, .v = 0, .has_v = false,
                                 .alpha = l.tracking[2]};
            uint8_t s0, s1, s2;
            int32_t u = step_copy(&l, &in, false, false, &s0);
            int32_t at_min = step_copy(&l, &in, true, false, &s1);
            int32_t at_max = step_copy(&l, &in, false, true, &s2);
            if (s0 != RIG_STOP_NONE || s1 != RIG_STOP_NONE || s2 != RIG_STOP_NONE) {
                continue;
            }
            checked++;
            negative += u < 0;
            positive += u > 0;
            wrong += at_min != (u < 0 ? 0 : u) || at_max != (u > 0 ? 0 : u);
        }
    }
    char what[320];
    snprintf(what, sizeof what, "%s: at the min side never further out (<0 -> 0), at the max side never >0, "
             "the rest unchanged (%d states, %d wrong, %d negative, %d positive)", phase, checked, wrong, negative, positive);
    CHECK(checked > 20 && wrong == 0 && negative > 0 && positive > 0, what);
    return checked;
}

static void test_the_travel_rule_holds_in_every_phase(void)
{
    setup();
    loaded();
    load_swing_up();
    load_let_down();
    hold_at(0.0);
    CHECK(answer_now(arm(RIG_ARM_BALANCE)) == 0, "armed to balance");
    run_for(5000);
    CHECK(t->device.state.loop.phase == RIG_PHASE_BALANCING && !t->device.state.loop.starting, "balancing");
    travel_rule_holds(&t->device.state.loop, "balancing (LQR)");
    rig_loop down = t->device.state.loop;
    rig_loop_let_down(&down);
    travel_rule_holds(&down, "letting down");
    teardown();
    setup();
    loaded();
    load_swing_up();
    load_let_down();
    hold_at(-PI_D + 0.3);
    CHECK(answer_now(arm(RIG_ARM_SWING_UP)) == 0, "armed to swing up");
    run_for(5000);
    CHECK(t->device.state.loop.phase == RIG_PHASE_SWINGING, "swinging");
    travel_rule_holds(&t->device.state.loop, "swinging up");
    teardown();
}

static void test_arm_is_refused_while_an_end_switch_is_pressed(void)
{
    for (int side = 0; side < 2; side++) {
        for (uint8_t mode = RIG_ARM_BALANCE; mode <= RIG_ARM_SWING_UP; mode++) {
            setup();
            loaded();
            load_swing_up();
            load_let_down();
            hold_at(mode == RIG_ARM_BALANCE ? 0.0 : -PI_D + 0.001);
            bool *pressed = side == 0 ? &t->board.switch_min : &t->board.switch_max;
            *pressed = true;
            run_for(2000);
            CHECK(rig_device_faults(&t->device) == RIG_FAULT_TRAVEL_LIMIT, "the switch latches TRAVEL_LIMIT");
            CHECK(answer_now(cmd(RIG_CLEAR_FAULTS)) == 0, "ClearFaults clears it (the way back in: 5.4)");
            run_for(3000);
            CHECK(answer_now(arm(mode)) == RIG_NACK_OUT_OF_RANGE, side == 0 ? "Arm with the min switch pressed: OUT_OF_RANGE"
                                                                          : "Arm with the max switch pressed: OUT_OF_RANGE");
            int outward = 0;
            for (int k = 0; k < 200; k++) {
                if (k % 40 == 0) {
                    cmd(RIG_PING);
                }
                run_for(1000);
                int32_t v = t->board.drive_velocity_um_s;
                outward += side == 0 ? v < 0 : v > 0;
            }
            CHECK(outward == 0 && (rig_device_status(&t->device) & RIG_STATUS_LOOP_RUNNING) == 0,
                  "no loop runs, nothing drives into the switch");
            *pressed = false;
            hold_at(mode == RIG_ARM_BALANCE ? 0.0 : -PI_D + 0.001);
            CHECK(answer_now(arm(mode)) == 0, "released: Arm is acked");
            teardown();
        }
    }
}

/* -- no load wraps an int32 (rig_loop_load_limits saturates) -------------------------- */

static void test_limits_past_the_q_ranges_saturate_never_wrap(void)
{
    rig_loop loop;
    CHECK(rig_loop_init(&loop, COUNTS, -400000, 400000, 20000000, 500), "a device with a 20 m/s drive");
    const int32_t innovations[] = {3141593, 4000000, 4294967, 5000000, 6283185, 2 * 3141593};
    for (unsigned i = 0; i < sizeof innovations / sizeof innovations[0]; i++) {
        rig_load_limits l = limits();
        l.innovation_limit_urad = innovations[i];
        CHECK(rig_loop_load_limits(&loop, &l) == 0 && loop.innovation_limit_q >= (int32_t)lround(3.14159 * (1 << 29)),
              "an innovation limit from pi to 2 pi: acked, at least pi in Q29 (saturated, never negative)");
    }
    rig_load_limits l = limits();
    l.innovation_limit_urad = 2 * 3141593 + 1;
    CHECK(rig_loop_load_limits(&loop, &l) == RIG_NACK_OUT_OF_RANGE, "an innovation limit past 2 pi is refused");
    const int32_t clips[] = {15999999, 16000000, 17000000, 20000000};
    for (unsigned i = 0; i < sizeof clips / sizeof clips[0]; i++) {
        l = limits();
        l.velocity_clip_um_s = clips[i];
        CHECK(rig_loop_load_limits(&loop, &l) == 0 && loop.velocity_clip_q >= (int32_t)lround(15.99 * (1 << 27)),
              "a clip from 16 to 20 m/s on a 20 m/s drive: acked, saturated at Q27's 16 m/s, never negative");
    }
    l = limits();
    l.velocity_clip_um_s = 20000001;
    CHECK(rig_loop_load_limits(&loop, &l) == RIG_NACK_OUT_OF_RANGE, "a clip past the drive's maximum is refused");
    /* the 17 m/s clip in use: a state the gain pushes positive commands positive, never a wrapped -15 m/s */
    l = limits();
    l.velocity_clip_um_s = 17000000;
    rig_loop_load_limits(&loop, &l);
    const float gain[RIG_GAINS] = {-100.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    uint32_t bits[RIG_GAINS];
    for (unsigned i = 0; i < RIG_GAINS; i++) {
        bits[i] = bits_of(gain[i]);
    }
    CHECK(rig_loop_load_gain(&loop, bits) == 0, "a gain of 100 (m/s)/m on x");
    loop.phase = RIG_PHASE_BALANCING;
    loop.mode = RIG_ARM_BALANCE;
    loop.starting = false;
    memset(loop.estimate, 0, sizeof loop.estimate);
    loop.estimate[0] = (int32_t)lround(0.3 * (1 << 30)); /* 0.3 m: -K z = 30 m/s, clipped */
    loop.innovation_limit_q = INT32_MAX;
    rig_loop_input in = {.x_um = 300000, .x = loop.estimate[0], .v = 0, .has_v = false, .alpha = 0};
    bool changed = false;
    memset(loop.transition, 0, sizeof loop.transition);
    for (unsigned i = 0; i < 4u; i++) {
        rig_term_of(bits_of(1.0f), RIG_Q_ONE, RIG_Q_ONE, &loop.transition[i][i]);
    }
    uint8_t stop = rig_loop_step(&loop, &in, 1u, false, false, &changed);
    CHECK(stop == RIG_STOP_NONE && rig_loop_um_s(loop.u1) > 15900000, "the command is the clip, +16 m/s, not wrapped");
}

/* and through the device: a 5 rad innovation limit never stops the loop (ESTIMATOR) */
static void test_a_large_innovation_limit_balances_on(void)
{
    setup();
    cmd(RIG_PING);
    load_gain(RATE_HZ, GAIN);
    load_rows(0.2f);
    rig_load_limits l = limits();
    l.innovation_limit_urad = 5000000;
    CHECK(answer_now(load_limits(l)) == 0, "a 5 rad innovation limit: acked");
    run_for(5000);
    hold_at(0.0);
    CHECK(answer_now(arm(RIG_ARM_BALANCE)) == 0, "armed");
    for (int k = 0; k < 5; k++) {
        cmd(RIG_PING);
        run_for(10000);
    }
    CHECK(t->device.state.loop.phase == RIG_PHASE_BALANCING, "balancing on after 50 ms (no ESTIMATOR stop)");
    teardown();
}

/* -- the host ends a let-down after the grace ran out: still WATCHDOG (5.3) ---------- */

static void test_disarm_or_hello_after_the_grace_still_latches_watchdog(void)
{
    for (int by_hello = 0; by_hello < 2; by_hello++) {
        setup();
        loaded();
        load_swing_up();
        load_let_down();
        hold_at(0.0);
        arm(RIG_ARM_BALANCE);
        run_for(100000 + 200000 + 1000);
        take();
        CHECK(t->device.state.loop.phase == RIG_PHASE_LETTING_DOWN
                  && (t->device.state.loop.flags & RIG_LOOP_FLAG_LINK_LOST) != 0,
              "after the grace: letting down on its own");
        if (by_hello) {
            rig_message h = {.type = RIG_HELLO};
            h.body.hello.protocol_version = RIG_PROTOCOL_VERSION;
            send_message(h);
        } else {
            disarm(RIG_DISARM_STOP);
        }
        run_for(1000);
        take();
        const rig_message *r = last_of(RIG_LOOP_REPORT);
        CHECK(r && r->body.loop_report.stop_reason == RIG_STOP_LINK_LOST,
              by_hello ? "Hello after the grace: the stop is LINK_LOST, not DISARM"
                       : "Disarm(STOP) after the grace: the stop is LINK_LOST, not DISARM");
        CHECK((rig_device_faults(&t->device) & RIG_FAULT_WATCHDOG) != 0 && !t->device.state.watchdog_armed,
              "WATCHDOG latched, the session ended");
        CHECK(t->board.quick_stop && t->board.drive_velocity_um_s == 0, "the quick stop");
        teardown();
    }
    /* the control: a Disarm(STOP) within the grace is DISARM, no fault */
    setup();
    loaded();
    load_swing_up();
    load_let_down();
    hold_at(0.0);
    arm(RIG_ARM_BALANCE);
    run_for(100000 + 100000);
    take();
    CHECK((t->device.state.loop.flags & RIG_LOOP_FLAG_GRACE) != 0, "within the grace");
    disarm(RIG_DISARM_STOP);
    run_for(1000);
    take();
    CHECK(last_of(RIG_LOOP_REPORT) && last_of(RIG_LOOP_REPORT)->body.loop_report.stop_reason == RIG_STOP_DISARM
              && rig_device_faults(&t->device) == 0,
          "Disarm(STOP) within the grace: DISARM, no fault");
    teardown();
}

/* -- the mutation survivors of the review: each check's exact edge ---------------- */

static void test_arm_needs_every_load(void)
{
    /* 0 the gain, 1-4 a row, 5 the limits, 6 (SWING_UP) the swing-up law; 7 none missing */
    for (int missing = 0; missing <= 7; missing++) {
        uint8_t mode = missing == 6 ? RIG_ARM_SWING_UP : RIG_ARM_BALANCE;
        setup();
        cmd(RIG_PING);
        if (missing != 0) {
            load_gain(RATE_HZ, GAIN);
        }
        load_rows_but(0.2f, missing >= 1 && missing <= 4 ? missing - 1 : -1);
        if (missing != 5) {
            load_limits(limits());
        }
        run_for(5000);
        hold_at(mode == RIG_ARM_BALANCE ? 0.0 : -PI_D + 0.001);
        char what[96];
        snprintf(what, sizeof what, "Arm with load %d missing: INCOMPLETE (7: none missing, acked)", missing);
        CHECK(answer_now(arm(mode)) == (missing == 7 ? 0 : RIG_NACK_INCOMPLETE), what);
        teardown();
    }
}

static void stall_then_poll(unsigned periods_late)
{
    t->board.now_us = t->device.state.next_tick_us + periods_late * 1000u;
    rig_device_poll(&t->device);
}

static void test_overrun_is_sixteen_in_a_row(void)
{
    setup();
    loaded();
    hold_at(0.0);
    arm(RIG_ARM_BALANCE);
    run_for(3000);
    stall_then_poll(16);
    take();
    CHECK(last_of(RIG_LOOP_REPORT) && last_of(RIG_LOOP_REPORT)->body.loop_report.stop_reason == RIG_STOP_OVERRUN,
          "16 missed at once: OVERRUN");
    teardown();
    setup();
    loaded();
    hold_at(0.0);
    arm(RIG_ARM_BALANCE);
    run_for(3000);
    stall_then_poll(15);
    CHECK(t->device.state.loop.phase == RIG_PHASE_BALANCING, "15 missed: it goes on");
    stall_then_poll(1);
    take();
    CHECK(last_of(RIG_LOOP_REPORT) && last_of(RIG_LOOP_REPORT)->body.loop_report.stop_reason == RIG_STOP_OVERRUN,
          "15 then 1 on the next tick: 16 in a row, OVERRUN");
    teardown();
}

/* a check on |x| made with both signs: the stop for a jump of `alpha` rad in one tick */
static uint8_t stop_after_a_jump(double alpha, float gamma, int32_t innovation_urad, int32_t angle_urad)
{
    setup();
    cmd(RIG_PING);
    load_gain(RATE_HZ, GAIN);
    load_rows(gamma);
    rig_load_limits l = limits();
    l.innovation_limit_urad = innovation_urad;
    l.angle_limit_urad = angle_urad;
    load_limits(l);
    run_for(5000);
    hold_at(0.0);
    arm(RIG_ARM_BALANCE);
    run_for(3000);
    set_angle(alpha);
    run_for(1000);
    take();
    const rig_message *r = last_of(RIG_LOOP_REPORT);
    uint8_t stop = r && r->body.loop_report.phase == RIG_PHASE_IDLE ? r->body.loop_report.stop_reason : RIG_STOP_NONE;
    teardown();
    return stop;
}

static void test_the_angle_and_innovation_checks_have_both_signs(void)
{
    CHECK(stop_after_a_jump(0.51, 0.2f, 3000000, 500000) == RIG_STOP_ANGLE, "+0.51 rad past a 0.5 rad limit: ANGLE");
    CHECK(stop_after_a_jump(-0.51, 0.2f, 3000000, 500000) == RIG_STOP_ANGLE, "-0.51 rad: ANGLE too");
    CHECK(stop_after_a_jump(-0.49, 0.2f, 3000000, 500000) != RIG_STOP_ANGLE, "-0.49 rad: no ANGLE (within the limit)");
    CHECK(stop_after_a_jump(0.3, 0.2f, 100000, 3000000) == RIG_STOP_ESTIMATOR, "+0.3 rad jump, 0.1 rad limit: ESTIMATOR");
    CHECK(stop_after_a_jump(-0.3, 0.2f, 100000, 3000000) == RIG_STOP_ESTIMATOR, "-0.3 rad jump: ESTIMATOR too");
    CHECK(stop_after_a_jump(-0.05, 0.2f, 100000, 3000000) == RIG_STOP_NONE, "-0.05 rad: balances on");
    /* the corrected estimate out of its format: alpha' += (gamma / T) e_alpha, 0.05 rad x 2e4 /s = 1000 rad/s,
     * beyond Q25's 64 rad/s */
    CHECK(stop_after_a_jump(0.05, 20.0f, 100000, 3000000) == RIG_STOP_ESTIMATOR,
          "a correction that leaves the Q25 format: ESTIMATOR (never a wrapped estimate)");
    CHECK(stop_after_a_jump(-0.05, 20.0f, 100000, 3000000) == RIG_STOP_ESTIMATOR, "on the negative side too");
}

/* -- LoadSwingUp / LoadLetDown while running: their timeouts from the next tick (5.10) -- */

static void test_timeouts_loaded_while_running_act_from_the_next_tick(void)
{
    setup();
    loaded();
    load_swing_up();
    load_let_down();
    hold_at(-PI_D + 0.3);
    CHECK(answer_now(arm(RIG_ARM_SWING_UP)) == 0, "swinging up, a 15 s timeout");
    run_for(100000);
    cmd(RIG_PING);
    CHECK(t->device.state.loop.phase == RIG_PHASE_SWINGING, "swinging after 100 ms");
    take();
    load_swing_up_ms(50); /* 100 ms into the swing: past the new timeout */
    run_for(2000);
    take();
    CHECK(last_of(RIG_LOOP_REPORT) && last_of(RIG_LOOP_REPORT)->body.loop_report.stop_reason == RIG_STOP_NOT_CAUGHT,
          "a 50 ms swing-up timeout loaded 100 ms into the swing: NOT_CAUGHT at the next tick");
    teardown();
    setup();
    loaded();
    load_swing_up();
    load_let_down();
    hold_at(0.0);
    arm(RIG_ARM_BALANCE);
    run_for(5000);
    disarm(RIG_DISARM_LET_DOWN);
    run_for(100000);
    cmd(RIG_PING);
    CHECK(t->device.state.loop.phase == RIG_PHASE_LETTING_DOWN, "letting down after 100 ms, a 15 s timeout");
    take();
    load_let_down_ms(50, 500);
    run_for(2000);
    take();
    CHECK(last_of(RIG_LOOP_REPORT) && last_of(RIG_LOOP_REPORT)->body.loop_report.stop_reason == RIG_STOP_LET_DOWN,
          "a 50 ms let-down timeout loaded 100 ms into it: the let-down ends at the next tick");
    teardown();
}

int main(void)
{
    test_shifts_and_coefficients();
    test_encoder_angle();
    test_loads_are_checked();
    test_the_lqr_command_is_the_fixed_point_of_minus_k_z();
    test_the_loop_stops_itself_at_the_angle_limit();
    test_travel_estimator_and_overrun_stops();
    test_commands_a_running_loop_refuses();
    test_link_loss_grace_then_stop();
    test_link_loss_with_a_let_down_is_a_controlled_stop();
    test_hello_and_faults_stop_the_loop();
    test_capabilities_announce_the_loop();
    test_the_travel_rule_holds_in_every_phase();
    test_arm_is_refused_while_an_end_switch_is_pressed();
    test_limits_past_the_q_ranges_saturate_never_wrap();
    test_a_large_innovation_limit_balances_on();
    test_disarm_or_hello_after_the_grace_still_latches_watchdog();
    test_arm_needs_every_load();
    test_overrun_is_sixteen_in_a_row();
    test_the_angle_and_innovation_checks_have_both_signs();
    test_timeouts_loaded_while_running_act_from_the_next_tick();
    return test_summary(RIG_FW_SIM ? "test_loop (simulator build)" : "test_loop (real firmware build)");
}
