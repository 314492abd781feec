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
static void load_rows(float gamma)
{
    const float period = 1.0f / (float)RATE_HZ;
    const float rows[4][8] = {
        {1, period, 0, 0, 0, 1, 0, 0},
        {0, 1, 0, 0, 0, 0, 1, 0},
        {0, 0, 1, period, 0, 0, 0, 1},
        {0, 0, 0, 1, 0, 0, 0, gamma / period},
    };
    for (uint8_t r = 0; r < 4u; r++) {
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
static uint16_t load_swing_up(void)
{
    const float upright = 58.86f * 2.0f;
    const float f[RIG_SWING_UP_F32] = {58.86f, 0.05f, 4.0f, 20.0f / upright, 1.04f * upright, 20.0f, 3.0f, 1.0f,
                                       0.01f * upright, 0.2f, 1.4f * upright, 0.25f, 3.0f, 0.2f * upright};
    rig_message m = {.type = RIG_LOAD_SWING_UP};
    for (unsigned i = 0; i < RIG_SWING_UP_F32; i++) {
        m.body.load_swing_up.f32_bits[i] = bits_of(f[i]);
    }
    m.body.load_swing_up.timeout_ms = 15000;
    m.body.load_swing_up.max_attempts = 3;
    return send_message(m);
}

static uint16_t load_let_down(void)
{
    const float f[RIG_LET_DOWN_F32] = {0.6f, 5.0f, 1.0f, 0.002f * 117.72f, 0.01f};
    rig_message m = {.type = RIG_LOAD_LET_DOWN};
    for (unsigned i = 0; i < RIG_LET_DOWN_F32; i++) {
        m.body.load_let_down.f32_bits[i] = bits_of(f[i]);
    }
    m.body.load_let_down.timeout_ms = 15000;
    m.body.load_let_down.settle_ms = 500;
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
    return test_summary(RIG_FW_SIM ? "test_loop (simulator build)" : "test_loop (real firmware build)");
}
