/*
 * The device state machine (PROTOCOL.md section 5) against a fake board: each test sets
 * the board's inputs and clock, sends command frames, and checks the answers, the
 * Telemetry the device sends and what it did to the drive, the clamp and the quick stop.
 * Built twice: RIG_FW_SIM=1 (the simulator's device) and 0 (real firmware). Exit status
 * 1 if any check failed. Host only.
 */
#include <stdlib.h>
#include <string.h>

#include "fake_board.h"
#include "rig_device.h"
#include "test_util.h"

#define MAX_SEEN 4096

typedef struct {
    fake_board board;
    rig_hal hal;
    rig_device device;
    uint16_t host_seq;
    rig_message seen[MAX_SEEN];
    size_t count;
} rig;

static rig *t; /* the rig of the running test */

static void setup_with(const rig_device_config *config)
{
    t = calloc(1, sizeof *t);
    if (!t) {
        abort();
    }
    fake_board_init(&t->board, &t->hal);
    if (!rig_device_init(&t->device, config, &t->hal)) {
        fprintf(stderr, "rig_device_init refused the configuration\n");
        abort();
    }
}

static void setup(void)
{
    rig_device_config config = fake_board_vector_config();
    setup_with(&config);
}

static void teardown(void)
{
    fake_board_free(&t->board);
    free(t);
    t = NULL;
}

/* Send a command (with the next host seq); returns its seq. */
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

/* Send a raw payload (valid CRC) that may not be a valid message. */
static void send_payload(const uint8_t *payload, size_t length)
{
    uint8_t frame[RIG_MAX_FRAME];
    size_t size = rig_frame_encode(payload, length, frame);
    rig_device_receive(&t->device, frame, size);
}

static uint16_t cmd(uint8_t type) { return send_message((rig_message){.type = type}); }

static uint16_t set_velocity(int32_t v)
{
    rig_message m = {.type = RIG_SET_VELOCITY};
    m.body.set_velocity.velocity_um_s = v;
    return send_message(m);
}

static uint16_t clamp(bool on)
{
    rig_message m = {.type = RIG_CLAMP};
    m.body.clamp.clamped = on;
    return send_message(m);
}

static uint16_t start_telemetry(uint16_t rate)
{
    rig_message m = {.type = RIG_START_TELEMETRY};
    m.body.start_telemetry.rate_hz = rate;
    return send_message(m);
}

#if RIG_FW_SIM
static uint16_t sim_fault(uint8_t kind, int32_t value)
{
    rig_message m = {.type = RIG_SIM_FAULT};
    m.body.sim_fault.kind = kind;
    m.body.sim_fault.value_micro = value;
    return send_message(m);
}
#endif

/* Advance the clock, polling every 250 us (4 kHz, as the simulator's physics). */
static void run_to(uint64_t t_us) { fake_board_advance(&t->board, &t->device, t_us, 250); }
static void run_for(uint64_t dt_us) { run_to(t->board.now_us + dt_us); }

/* Collect what the device sent since the last call. */
static size_t take(void)
{
    t->count = fake_board_take(&t->board, t->seen, MAX_SEEN);
    return t->count;
}

static size_t count_type(uint8_t type)
{
    size_t n = 0;
    for (size_t i = 0; i < t->count; i++) {
        n += t->seen[i].type == type;
    }
    return n;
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

/* The single answer to the command `seq` among what was taken: 0 = Ack, else the reason. */
static int answer_to(uint16_t seq)
{
    int found = -1;
    for (size_t i = 0; i < t->count; i++) {
        const rig_message *m = &t->seen[i];
        if (m->type == RIG_ACK && m->body.ack.acked_seq == seq) {
            found = found == -1 ? 0 : -2;
        } else if (m->type == RIG_NACK && m->body.nack.acked_seq == seq) {
            found = found == -1 ? m->body.nack.reason : -2;
        }
    }
    return found; /* -1: none, -2: more than one */
}

static int answer_now(uint16_t seq)
{
    take();
    return answer_to(seq);
}

static uint16_t faults(void) { return rig_device_faults(&t->device); }

/* -- 5.9 power-up, 5.2 handshake -------------------------------------------------- */

static void test_power_up_state(void)
{
    setup();
    CHECK(t->board.output_calls == 4, "init tells the HAL every output once");
    CHECK(strcmp(t->board.output_log, "ecqV") == 0, "the enable off first, then clamp, quick stop, velocity");
    CHECK(t->board.drive_velocity_um_s == 0 && !t->board.quick_stop && !t->board.clamp && !t->board.enable,
          "all off, the drive disabled");
    CHECK(faults() == 0 && rig_device_telemetry_rate_hz(&t->device) == 0, "no faults, no telemetry");
    uint16_t expected = RIG_STATUS_DRIVE_READY | (RIG_FW_SIM ? RIG_STATUS_SIMULATED : 0);
    CHECK(rig_device_status(&t->device) == expected, "status at power-up: no session, the drive not enabled");
    run_to(500000);
    CHECK(take() == 0, "nothing is sent unasked, and the disarmed watchdog does not trip");
    CHECK(faults() == 0, "no fault after 0.5 s idle");
    uint16_t seq = cmd(RIG_PING);
    take();
    CHECK(t->count == 1 && t->seen[0].seq == 0 && answer_to(seq) == 0, "the first frame has seq 0");
    teardown();
}

static void test_hello_reply(void)
{
    setup();
    t->board.now_us = 1000;
    clamp(true);
    start_telemetry(100);
    cmd(RIG_ESTOP);
    take();
    rig_message hello = {.type = RIG_HELLO};
    hello.body.hello.protocol_version = 77;
    send_message(hello);
    take();
    const rig_message *r = last_of(RIG_HELLO_REPLY);
    CHECK(t->count == 1 && r != NULL, "Hello is answered with HelloReply only");
    if (r) {
        const rig_hello_reply *h = &r->body.hello_reply;
        rig_device_config c = fake_board_vector_config();
        CHECK(h->protocol_version == RIG_PROTOCOL_VERSION, "its own version, not the Hello's");
        CHECK(memcmp(h->firmware_id, c.firmware_id, RIG_FIRMWARE_ID_SIZE) == 0, "firmware id");
        CHECK(h->counts_per_turn == c.counts_per_turn && h->travel_min_um == c.travel_min_um
                  && h->travel_max_um == c.travel_max_um && h->max_velocity_um_s == c.max_velocity_um_s
                  && h->watchdog_ms == c.watchdog_ms && h->rate_count == 4 && h->rates_hz[3] == 1000,
              "the configured limits");
    }
    CHECK(faults() == RIG_FAULT_ESTOP && t->board.clamp && rig_device_telemetry_rate_hz(&t->device) == 100,
          "Hello changes neither faults, clamp nor telemetry");
    teardown();
}

/* -- 5.1 processing, 5.3 watchdog ------------------------------------------------- */

static void test_answers_in_order(void)
{
    setup();
    uint16_t a = cmd(RIG_PING), b = cmd(RIG_ZERO_ENCODER), c = start_telemetry(1000), d = cmd(RIG_STOP_TELEMETRY);
    take();
    CHECK(t->count == 4, "four answers");
    CHECK(t->seen[0].body.ack.acked_seq == a && t->seen[1].body.ack.acked_seq == b
              && t->seen[2].body.ack.acked_seq == c && t->seen[3].body.ack.acked_seq == d,
          "in the order of the commands");
    CHECK(t->seen[0].seq == 0 && t->seen[3].seq == 3, "device seq counts every frame");
    CHECK(t->seen[1].body.ack.acked_type == RIG_ZERO_ENCODER, "acked_type is the command's type");
    teardown();
}

static void test_watchdog_trips_after_the_watchdog_time(void)
{
    setup();
    t->board.now_us = 10000;
    set_velocity(200000);
    CHECK(t->board.drive_velocity_um_s == 200000, "the drive follows");
    run_to(10000 + 100000);
    CHECK(faults() == 0, "not at exactly watchdog_s");
    run_to(10000 + 100250);
    CHECK(faults() == RIG_FAULT_WATCHDOG, "tripped at the first check after watchdog_s (1 ms)");
    CHECK(t->board.quick_stop && t->board.drive_velocity_um_s == 0, "quick stop, velocity zero");
    CHECK(t->device.state.watchdog_armed == false, "disarmed after the trip");
    uint16_t seq = set_velocity(100000);
    CHECK(answer_now(seq) == RIG_NACK_FAULTED, "SetVelocity refused while latched");
    seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == 0 && faults() == 0, "ClearFaults clears it");
    CHECK(!t->board.quick_stop && t->board.drive_velocity_um_s == 0, "no motion after ClearFaults");
    teardown();
}

static void test_watchdog_is_fed_by_valid_commands_only(void)
{
    setup();
    for (int i = 0; i < 20; i++) {
        cmd(RIG_PING);
        run_for(50000);
    }
    CHECK(faults() == 0, "a Ping every 50 ms keeps it fed");
    uint16_t seq = set_velocity(9000000); /* refused, still a valid command */
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE, "out of range");
    run_for(90000);
    seq = start_telemetry(333);
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE, "rate not offered");
    run_for(90000);
    CHECK(faults() == 0, "refused valid commands feed the watchdog");
    /* frames that are not valid commands do not feed it */
    const uint8_t bad_length[] = {RIG_SET_VELOCITY, 0x50, 0, 1, 2};
    const uint8_t bad_value[] = {RIG_CLAMP, 0x51, 0, 2};
    const uint8_t unknown[] = {0x55, 0x52, 0};
    for (int i = 0; i < 8; i++) {
        run_for(20000);
        send_payload(bad_length, sizeof bad_length);
        send_payload(bad_value, sizeof bad_value);
        send_payload(unknown, sizeof unknown);
    }
    CHECK(faults() == RIG_FAULT_WATCHDOG, "invalid frames do not feed it");
    take();
    CHECK(count_type(RIG_NACK) == 24, "but each is answered");
    teardown();
}

static void test_hello_disarms_the_watchdog(void)
{
    setup();
    cmd(RIG_PING);
    run_for(50000);
    cmd(RIG_HELLO);
    run_for(1000000);
    CHECK(faults() == 0, "no trip after Hello");
    cmd(RIG_PING);
    run_for(100250);
    CHECK(faults() == RIG_FAULT_WATCHDOG, "the next command arms it again");
    teardown();
}

static void test_simulator_commands(void)
{
    setup();
    rig_message hold = {.type = RIG_SIM_HOLD};
    hold.body.sim_hold.angle_urad = 500000;
    uint16_t seq = send_message(hold);
    take();
#if RIG_FW_SIM
    CHECK(answer_to(seq) == 0, "simulator: SimHold acked");
    CHECK(t->board.sim_commands == 1 && t->board.last_sim_command.type == RIG_SIM_HOLD
              && t->board.last_sim_command.body.sim_hold.angle_urad == 500000,
          "handed to the simulator");
    seq = sim_fault(RIG_SIM_LINK_DOWN, -1);
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE && t->board.sim_commands == 1, "negative duration refused");
    seq = sim_fault(RIG_SIM_ENCODER_ERROR, -500000);
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE && t->board.sim_commands == 1, "for every duration kind");
    seq = sim_fault(RIG_SIM_PUSH, -500000);
    CHECK(answer_now(seq) == 0 && t->board.sim_commands == 2, "a negative push is a push");
    seq = clamp(true);
    CHECK(answer_now(seq) == 0 && t->board.sim_commands == 2, "Clamp(true) is not handed over");
    seq = clamp(false);
    CHECK(answer_now(seq) == 0 && t->board.sim_commands == 3 && t->board.last_sim_command.type == RIG_CLAMP
              && !t->board.last_sim_command.body.clamp.clamped,
          "Clamp(false) is: it ends a hold");
    seq = clamp(false);
    CHECK(answer_now(seq) == 0 && t->board.sim_commands == 4, "also when the clamp was released already");
    const uint8_t bad_kind[] = {RIG_SIM_FAULT, 0x40, 0, 9, 0, 0, 0, 0};
    send_payload(bad_kind, sizeof bad_kind);
    CHECK(answer_now(0x40) == RIG_NACK_OUT_OF_RANGE, "unknown kind");
    t->board.sim_status_bits = RIG_STATUS_HELD | 0x8000;
    CHECK(rig_device_status(&t->device)
              == (RIG_STATUS_SIMULATED | RIG_STATUS_DRIVE_ENABLED | RIG_STATUS_DRIVE_READY | RIG_STATUS_HELD),
          "HELD from the simulator, nothing else");
#else
    CHECK(answer_to(seq) == RIG_NACK_UNSUPPORTED && t->board.sim_commands == 0, "real firmware: UNSUPPORTED");
    seq = clamp(false);
    CHECK(answer_now(seq) == 0 && t->board.sim_commands == 0, "real firmware: Clamp(false) is not handed over");
    const uint8_t bad_kind[] = {RIG_SIM_FAULT, 0x40, 0, 9, 0, 0, 0, 0};
    send_payload(bad_kind, sizeof bad_kind);
    CHECK(answer_now(0x40) == RIG_NACK_UNSUPPORTED, "fields are not looked at");
    const uint8_t short_hold[] = {RIG_SIM_HOLD, 0x41, 0, 1};
    send_payload(short_hold, sizeof short_hold);
    CHECK(answer_now(0x41) == RIG_NACK_BAD_LENGTH, "the length is");
    cmd(RIG_HELLO); /* disarm (the SimFault above armed it) */
    send_payload(short_hold, sizeof short_hold); /* wrong length: not valid, does not arm */
    run_for(200000);
    CHECK(faults() == 0, "an invalid frame does not arm the watchdog");
    cmd(RIG_SIM_RELEASE); /* valid, UNSUPPORTED: arms it */
    run_for(100250);
    CHECK(faults() == RIG_FAULT_WATCHDOG, "an UNSUPPORTED simulator command arms the watchdog");
    cmd(RIG_CLEAR_FAULTS);
    for (int i = 0; i < 10; i++) {
        run_for(50000);
        cmd(RIG_SIM_RELEASE);
    }
    CHECK(faults() == 0, "UNSUPPORTED simulator commands feed the watchdog");
    run_for(100250);
    CHECK(faults() == RIG_FAULT_WATCHDOG, "and it trips after the last one");
    t->board.sim_status_bits = RIG_STATUS_HELD;
    CHECK((rig_device_status(&t->device) & (RIG_STATUS_SIMULATED | RIG_STATUS_HELD)) == 0, "never SIMULATED or HELD");
#endif
    teardown();
}

/* -- 5.4 faults ------------------------------------------------------------------- */

static void test_estop_command(void)
{
    setup();
    set_velocity(300000);
    uint16_t seq = cmd(RIG_ESTOP);
    CHECK(answer_now(seq) == 0, "acked");
    CHECK(t->board.clamp_at_last_write && t->board.quick_stop_at_last_write, "stopped and clamped before the Ack");
    CHECK(faults() == RIG_FAULT_ESTOP && t->board.drive_velocity_um_s == 0, "ESTOP latched, velocity 0");
    CHECK(rig_device_status(&t->device) & RIG_STATUS_CLAMPED, "CLAMPED");
    CHECK((rig_device_status(&t->device) & RIG_STATUS_DRIVE_ENABLED) && t->board.enable,
          "the drive stays enabled while the quick stop brakes");
    run_for(RIG_DEFAULT_STOP_HOLD_MS * 1000u + 250u);
    CHECK(!(rig_device_status(&t->device) & RIG_STATUS_DRIVE_ENABLED) && !t->board.enable && t->board.quick_stop,
          "then disabled, the quick stop kept");
    seq = set_velocity(100000);
    CHECK(answer_now(seq) == RIG_NACK_FAULTED && t->board.drive_velocity_um_s == 0, "FAULTED");
    seq = clamp(false);
    CHECK(answer_now(seq) == 0 && !t->board.clamp, "Clamp works while faulted");
    seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == 0 && faults() == 0, "no button: the command's ESTOP clears");
    teardown();
}

static void test_estop_button(void)
{
    setup();
    set_velocity(300000);
    t->board.estop = true;
    run_for(1000);
    CHECK(faults() == RIG_FAULT_ESTOP && t->board.clamp && t->board.quick_stop, "the press: latched, clamped, stopped");
    uint16_t seq = clamp(false);
    CHECK(answer_now(seq) == 0 && !t->board.clamp, "the clamp may be released while pressed");
    run_for(1000);
    CHECK(!t->board.clamp, "holding the button does not clamp again");
    seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == RIG_NACK_CAUSE_PRESENT && faults() == RIG_FAULT_ESTOP, "cause present: kept");
    t->board.estop = false;
    run_for(1000);
    CHECK(faults() == RIG_FAULT_ESTOP, "latched after the release");
    seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == 0 && faults() == 0, "cleared once released");
    t->board.estop = true;
    run_for(1000);
    CHECK(t->board.clamp, "a new press clamps again");
    teardown();
}

static void test_encoder_error_and_partial_clear(void)
{
    setup();
    cmd(RIG_PING);
    run_for(100250);
    CHECK(faults() == RIG_FAULT_WATCHDOG, "watchdog");
    t->board.encoder_error = true;
    run_for(250);
    CHECK(faults() == (RIG_FAULT_WATCHDOG | RIG_FAULT_ENCODER) && t->board.quick_stop, "encoder error latches");
    uint16_t seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == RIG_NACK_CAUSE_PRESENT, "CAUSE_PRESENT");
    CHECK(faults() == RIG_FAULT_ENCODER, "the watchdog fault is cleared, the encoder's kept");
    t->board.encoder_error = false;
    seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == 0 && faults() == 0, "cleared");
    seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == 0, "nothing latched: Ack");
    teardown();
}

static void test_travel_limit_latches_and_rearms(void)
{
    setup();
    cmd(RIG_PING);
    t->board.position_um = 399999;
    run_for(250);
    CHECK(faults() == 0, "inside");
    t->board.position_um = 400000;
    run_for(250);
    CHECK(faults() == RIG_FAULT_TRAVEL_LIMIT && t->board.quick_stop, "at travel_max: latched, quick stop");
    uint16_t seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == 0 && faults() == 0, "being at the limit does not block ClearFaults");
    run_for(5000);
    CHECK(faults() == 0, "not latched again while still at the limit");
    seq = set_velocity(1);
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE && t->board.drive_velocity_um_s == 0, "further out refused");
    seq = set_velocity(0);
    CHECK(answer_now(seq) == -1, "zero is not outwards");
    seq = set_velocity(-100000);
    CHECK(answer_now(seq) == -1 && t->board.drive_velocity_um_s == -100000, "back in accepted");
    t->board.position_um = 350000;
    run_for(250);
    t->board.position_um = 401000;
    run_for(250);
    CHECK(faults() == RIG_FAULT_TRAVEL_LIMIT, "left the zone and came back: latched again");
    cmd(RIG_CLEAR_FAULTS);
    t->board.position_um = 0;
    run_for(250);
    t->board.position_um = -400000;
    run_for(250);
    CHECK(faults() == RIG_FAULT_TRAVEL_LIMIT, "travel_min latches too");
    cmd(RIG_CLEAR_FAULTS);
    seq = set_velocity(-1);
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE, "at travel_min, negative is outwards");
    teardown();
}

static void test_end_switches_count_as_the_limit(void)
{
    setup();
    cmd(RIG_PING);
    t->board.switch_max = true;
    run_for(250);
    CHECK(faults() == RIG_FAULT_TRAVEL_LIMIT, "the +x switch latches at x = 0");
    cmd(RIG_CLEAR_FAULTS);
    uint16_t seq = set_velocity(100);
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE, "and refuses +x");
    seq = set_velocity(-100);
    CHECK(answer_now(seq) == -1, "but not -x");
    t->board.switch_max = false;
    run_for(250);
    t->board.switch_min = true;
    run_for(250);
    CHECK(faults() == RIG_FAULT_TRAVEL_LIMIT, "the -x switch too");
    teardown();
}

/* -- 5.5 SetVelocity, 5.6 clamp and zero ----------------------------------------- */

static void test_set_velocity_checks_in_order(void)
{
    setup();
    uint16_t seq = set_velocity(1500000);
    CHECK(answer_now(seq) == -1 && t->board.drive_velocity_um_s == 1500000, "max_velocity itself is accepted");
    seq = set_velocity(-1500000);
    CHECK(answer_now(seq) == -1 && t->board.drive_velocity_um_s == -1500000, "either way");
    seq = set_velocity(1500001);
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE, "beyond max");
    CHECK(t->board.drive_velocity_um_s == 0 && !t->board.quick_stop && faults() == 0,
          "velocity zero with the drive's lag, no fault, no quick stop");
    seq = set_velocity(INT32_MIN);
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE, "the most negative wire value");
    seq = set_velocity(INT32_MAX);
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE, "the most positive");
    t->board.position_um = 500000;
    run_for(250);
    seq = set_velocity(5000000);
    CHECK(answer_now(seq) == RIG_NACK_FAULTED, "faulted comes before out of range");
    cmd(RIG_CLEAR_FAULTS);
    seq = set_velocity(5000000);
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE, "beyond max at a limit: out of range");
    teardown();
}

static void test_clamp(void)
{
    setup();
    set_velocity(200000);
    uint16_t seq = clamp(true);
    CHECK(answer_now(seq) == 0 && t->board.clamp_at_last_write, "clamped before the Ack");
    CHECK(t->board.clamp && t->board.drive_velocity_um_s == 0 && !t->board.quick_stop, "clamp, velocity zero");
    seq = set_velocity(300000);
    CHECK(answer_now(seq) == -1 && t->board.drive_velocity_um_s == 0, "accepted, not followed");
    uint16_t status = rig_device_status(&t->device);
    CHECK((status & RIG_STATUS_CLAMPED) && (status & RIG_STATUS_DRIVE_ENABLED), "CLAMPED with DRIVE_ENABLED");
    CHECK(rig_device_commanded_velocity_um_s(&t->device) == 0, "commanded 0 while clamped");
    seq = clamp(false);
    CHECK(answer_now(seq) == 0 && !t->board.clamp && t->board.drive_velocity_um_s == 0,
          "released: still zero, the velocity sent while clamped is not picked up");
    set_velocity(100000);
    CHECK(t->board.drive_velocity_um_s == 100000, "the next SetVelocity moves");
    teardown();
}

static void test_zero_encoder(void)
{
    setup();
    start_telemetry(1000);
    t->board.encoder_counts = 1234;
    uint16_t seq = cmd(RIG_ZERO_ENCODER);
    CHECK(answer_now(seq) == 0 && rig_device_encoder_zero(&t->device) == 1234, "offset kept");
    t->board.encoder_counts = 1300;
    run_for(1000);
    take();
    const rig_message *s = last_of(RIG_TELEMETRY);
    CHECK(s && s->body.telemetry.encoder_counts == 66, "reads relative to the zero");
    t->board.encoder_counts = INT32_MIN;
    run_for(1000);
    take();
    s = last_of(RIG_TELEMETRY);
    CHECK(s && s->body.telemetry.encoder_counts == INT32_MAX - 1233, "int32 arithmetic wraps");
    teardown();
}

/* -- 5.7 telemetry ---------------------------------------------------------------- */

static void test_telemetry_on_the_device_clock(void)
{
    setup();
    t->board.now_us = 12250;
    t->board.position_um = -12;
    t->board.velocity_um_s = RIG_VELOCITY_NONE;
    t->board.encoder_counts = 77;
    uint16_t seq = start_telemetry(1000);
    take();
    CHECK(t->count == 1 && answer_to(seq) == 0, "Ack first");
    run_to(12250 + 100000);
    take();
    CHECK(t->count == 100, "100 samples in 100 ms at 1 kHz");
    int grid = 1, continuous = 1;
    for (size_t i = 0; i < t->count; i++) {
        const rig_telemetry *s = &t->seen[i].body.telemetry;
        grid &= s->device_time_us == 13000u + 1000u * i;
        continuous &= t->seen[i].seq == (uint16_t)(1u + i);
    }
    CHECK(grid, "on the grid: whole multiples of 1 ms, the first after the command");
    CHECK(continuous, "seq continuous");
    const rig_telemetry *s = &t->seen[0].body.telemetry;
    CHECK(s->cart_position_um == -12 && s->cart_velocity_um_s == RIG_VELOCITY_NONE && s->encoder_counts == 77
              && s->commanded_velocity_um_s == 0 && s->faults == 0,
          "the sample's fields");
    CHECK(s->status == (RIG_STATUS_TELEMETRY_ON | RIG_STATUS_DRIVE_ENABLED | RIG_STATUS_DRIVE_READY
                        | (RIG_FW_SIM ? RIG_STATUS_SIMULATED : 0)),
          "status");
    CHECK(t->device.state.late_samples == 0, "polled on the grid: none late");
    seq = start_telemetry(333);
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE && rig_device_telemetry_rate_hz(&t->device) == 1000, "unchanged");
    seq = start_telemetry(0);
    CHECK(answer_now(seq) == RIG_NACK_OUT_OF_RANGE, "0 is not a rate");
    seq = cmd(RIG_STOP_TELEMETRY);
    run_for(10000);
    take();
    CHECK(t->count == 1 && answer_to(seq) == 0, "nothing after StopTelemetry's Ack");
    teardown();
}

static void test_telemetry_across_a_rate_change(void)
{
    setup();
    start_telemetry(200);
    run_to(12250);
    start_telemetry(500);
    run_to(30000);
    take();
    uint64_t last_old = 0, first_new = 0;
    int ok = 1;
    for (size_t i = 0; i < t->count; i++) {
        if (t->seen[i].type != RIG_TELEMETRY) {
            continue;
        }
        uint64_t at = t->seen[i].body.telemetry.device_time_us;
        if (at < 12250) {
            ok &= at % 5000 == 0;
            last_old = at;
        } else {
            ok &= at % 2000 == 0;
            first_new = first_new ? first_new : at;
        }
    }
    CHECK(ok, "each rate on its own grid");
    CHECK(last_old == 10000 && first_new == 14000, "the first sample at the new rate: the next grid point");
    start_telemetry(500);
    run_to(30100);
    take();
    CHECK(count_type(RIG_TELEMETRY) == 0, "the same rate again keeps the grid (no sample at 30100)");
    run_to(32000);
    take();
    CHECK(count_type(RIG_TELEMETRY) == 1 && last_of(RIG_TELEMETRY)->body.telemetry.device_time_us == 32000, "next at 32 ms");
    teardown();
}

static void test_late_polls(void)
{
    setup();
    start_telemetry(1000);
    run_to(10000);
    take();
    t->board.now_us = 30000; /* 20 ms without a poll: a stalled main loop */
    uint64_t next = rig_device_poll(&t->device);
    take();
    CHECK(t->count == 1 && t->seen[0].body.telemetry.device_time_us == 30000,
          "one sample, stamped when it was read, never a burst of samples read at one moment");
    CHECK(next == 31000 && rig_device_poll(&t->device) == 31000, "the grid points missed are skipped");
    take();
    CHECK(t->count == 0, "nothing more until the next grid point");
    t->board.now_us = 31000;
    rig_device_poll(&t->device);
    take();
    CHECK(t->count == 1 && t->seen[0].body.telemetry.device_time_us == 31000, "back on the grid");
    teardown();
}

/* PROTOCOL.md 5.7: device_time_us is when the sensors were read, which the HAL reports. A
 * port whose main loop polls off the grid gets true stamps and counts late samples; a
 * core that stamped the grid point instead would hide it. */
static void test_telemetry_is_stamped_when_read(void)
{
    setup();
    t->board.now_us = 95;
    start_telemetry(1000);
    take();
    run_to(95 + 10000); /* polls every 250 us, 95 us after each 1 ms grid point */
    take();
    int stamps = 1;
    for (size_t i = 0; i < t->count; i++) {
        stamps &= t->seen[i].body.telemetry.device_time_us == 1095u + 1000u * i;
    }
    CHECK(t->count == 10 && stamps, "stamped at the reading (the poll 95 us after each grid point)");
    CHECK(t->device.state.late_samples == 10, "each read 95 us off its grid point: late (window 50 us)");
    teardown();

    setup();
    start_telemetry(1000);
    take();
    t->board.reading_delay_us = 30; /* a HAL that latches its sensors 30 us after the call */
    run_to(5000);
    take();
    stamps = 1;
    for (size_t i = 0; i < t->count; i++) {
        stamps &= t->seen[i].body.telemetry.device_time_us == 1030u + 1000u * i;
    }
    CHECK(t->count == 5 && stamps, "the HAL's reading time, not the poll's");
    CHECK(t->device.state.late_samples == 0, "30 us: inside the sample window");
    rig_diagnostics d;
    t->board.reading_delay_us = 60;
    run_to(7000);
    rig_device_diagnostics(&t->device, &d);
    CHECK(d.counter[RIG_DIAG_LATE_SAMPLES] == 2, "60 us: outside, counted in Diagnostics");
    teardown();

    setup();
    start_telemetry(1000);
    take();
    t->board.reading_delay_us = 1010; /* read past the next grid point (an interrupt in between) */
    t->board.now_us = 1000;
    rig_device_poll(&t->device);
    t->board.reading_delay_us = 0;
    for (uint64_t now = 1250; now <= 3000; now += 250) {
        t->board.now_us = now;
        rig_device_poll(&t->device);
    }
    take();
    CHECK(t->count == 2 && t->seen[0].body.telemetry.device_time_us == 2010
              && t->seen[1].body.telemetry.device_time_us == 3000,
          "a reading past the next grid point stands for it: the next sample is at the grid point after it");
    teardown();
}

static void test_poll_says_when_it_next_wants_to_run(void)
{
    setup();
    t->board.now_us = 5000;
    CHECK(rig_device_poll(&t->device) == 6000, "idle: within the input period (1 ms)");
    t->board.now_us = 5100;
    start_telemetry(200);
    CHECK(rig_device_poll(&t->device) == 6100, "the input period first");
    t->board.now_us = 9500;
    CHECK(rig_device_poll(&t->device) == 10000, "then the next grid point (200 Hz: 10 ms)");
    cmd(RIG_STOP_TELEMETRY); /* re-arms the watchdog at 9500: due at 109501 */
    t->board.now_us = 109000;
    CHECK(rig_device_poll(&t->device) == 109501, "the watchdog's deadline when it is nearer");
    cmd(RIG_HELLO); /* the session ends: the drive is released */
    t->board.now_us += 150000;
    rig_device_poll(&t->device);
    teardown();
}

static void test_frames_dropped_by_the_uart_use_their_seq(void)
{
    setup();
    start_telemetry(1000);
    run_to(5000);
    take();
    uint16_t before = t->seen[t->count - 1].seq;
    t->board.tx_drops = true;
    run_to(10000);
    t->board.tx_drops = false;
    run_to(11000);
    take();
    CHECK(t->count == 1 && t->seen[0].seq == (uint16_t)(before + 6), "five frames lost, five numbers used");
    teardown();
}

/* -- framing on the device -------------------------------------------------------- */

static void test_garbage_costs_at_most_the_frame_it_is_glued_to(void)
{
    setup();
    const uint8_t garbage[] = {0xde, 0xad, 0xbe, 0xef};
    rig_device_receive(&t->device, garbage, sizeof garbage);
    uint16_t lost = cmd(RIG_PING);
    uint16_t next = cmd(RIG_PING);
    take();
    CHECK(answer_to(lost) == -1 && answer_to(next) == 0, "the glued frame is lost, the next answered");
    const rig_counters *c = rig_device_counters(&t->device);
    CHECK(c->resyncs == 1 && c->frames_ok == 1, "counted");
    uint8_t run[200];
    memset(run, 0x11, sizeof run);
    rig_device_receive(&t->device, run, sizeof run);
    rig_device_receive(&t->device, run, 1);
    uint8_t zero = 0;
    rig_device_receive(&t->device, &zero, 1);
    uint16_t after = cmd(RIG_PING);
    CHECK(answer_now(after) == 0 && c->oversized == 1 && c->bytes_discarded == 4 + 8 + 201, "oversized run dropped");
    teardown();
}


/* -- 5.3, 5.8 the session and the drive's enable ----------------------------------- */

static void test_the_drive_is_enabled_only_during_a_session(void)
{
    setup();
    run_to(50000);
    CHECK(!t->board.enable, "no session at power-up: the drive stays disabled");
    cmd(RIG_PING);
    CHECK(t->board.enable && !t->board.quick_stop, "the first valid command starts a session: enabled");
    CHECK(t->board.output_log[t->board.output_log_length - 1] == 'E', "the enable is written last");
    set_velocity(200000);
    CHECK(t->board.drive_velocity_um_s == 200000, "the drive follows");
    cmd(RIG_HELLO); /* the session ends */
    CHECK(t->board.drive_velocity_um_s == 0 && t->board.quick_stop && t->board.enable,
          "Hello: velocity zero, the quick stop brakes with the drive still enabled");
    run_for(RIG_DEFAULT_STOP_HOLD_MS * 1000u - 250u);
    CHECK(t->board.enable, "for the stop-hold time");
    run_for(500);
    CHECK(!t->board.enable && !t->board.quick_stop && faults() == 0, "then disabled, no fault");
    uint16_t seq = set_velocity(100000);
    take();
    CHECK(answer_to(seq) == -1 && t->board.enable && t->board.drive_velocity_um_s == 100000,
          "a new session enables it again");
    teardown();
}

static void test_a_watchdog_trip_releases_the_drive(void)
{
    setup();
    set_velocity(300000);
    run_for(100250);
    CHECK(faults() == RIG_FAULT_WATCHDOG && t->board.quick_stop && t->board.enable, "tripped: quick stop, braking");
    run_for(RIG_DEFAULT_STOP_HOLD_MS * 1000u);
    CHECK(!t->board.enable && t->board.quick_stop, "then disabled, the quick stop held while latched");
    cmd(RIG_CLEAR_FAULTS);
    CHECK(t->board.enable && !t->board.quick_stop && t->board.drive_velocity_um_s == 0,
          "ClearFaults in a new session: enabled at rest");
    teardown();
}

/* -- 5.4 DRIVE_FAULT, 5.8 failed outputs ----------------------------------------------- */

static void test_drive_fault_from_the_ready_input(void)
{
    setup();
    set_velocity(200000);
    t->board.drive_not_ready = true;
    run_for(250);
    CHECK(faults() == RIG_FAULT_DRIVE, "not ready: DRIVE_FAULT latched");
    CHECK(!t->board.enable && t->board.quick_stop && t->board.drive_velocity_um_s == 0,
          "the enable off at once (a drive in fault is not trusted to brake), quick stop, velocity 0");
    CHECK(!(rig_device_status(&t->device) & (RIG_STATUS_DRIVE_READY | RIG_STATUS_DRIVE_ENABLED)),
          "DRIVE_READY and DRIVE_ENABLED clear");
    uint16_t seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == RIG_NACK_CAUSE_PRESENT && faults() == RIG_FAULT_DRIVE, "cannot clear while not ready");
    t->board.drive_not_ready = false;
    seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == 0 && faults() == 0 && t->board.enable, "ready again: cleared, enabled at rest");
    teardown();
}

static void test_a_failed_output_latches_drive_fault_and_is_written_again(void)
{
    setup();
    cmd(RIG_PING);
    t->board.fail_velocity = true;
    set_velocity(200000);
    CHECK(faults() == RIG_FAULT_DRIVE && t->device.state.output_failures == 1, "latched and counted");
    CHECK(!t->board.enable && t->board.quick_stop && t->board.drive_velocity_um_s == 0,
          "the enable off and the quick stop on at once; the drive never took the velocity");
    t->board.fail_velocity = false;
    uint16_t seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == 0 && faults() == 0 && t->board.enable, "nothing pending: ClearFaults clears it");
    teardown();

    setup();
    set_velocity(200000);
    t->board.fail_quick_stop = true;
    cmd(RIG_ESTOP);
    CHECK(faults() == (RIG_FAULT_ESTOP | RIG_FAULT_DRIVE) && !t->board.enable && t->board.drive_velocity_um_s == 0
              && t->board.clamp,
          "a quick stop that fails: DRIVE_FAULT, so the enable goes off at once; velocity 0, clamped");
    unsigned before = t->device.state.output_failures;
    run_for(5000);
    CHECK(t->device.state.output_failures >= before + 20 && t->device.state.output_pending,
          "written again at every poll (250 us) while it fails");
    seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == RIG_NACK_CAUSE_PRESENT && (faults() & RIG_FAULT_DRIVE), "not cleared while it fails");
    t->board.fail_quick_stop = false;
    run_for(250);
    CHECK(t->board.quick_stop && !t->device.state.output_pending, "the retry took");
    seq = cmd(RIG_CLEAR_FAULTS);
    CHECK(answer_now(seq) == 0 && faults() == 0, "then ClearFaults clears it");
    rig_diagnostics d;
    rig_device_diagnostics(&t->device, &d);
    CHECK(d.counter[RIG_DIAG_OUTPUT_FAILURES] == t->device.state.output_failures && d.counter[RIG_DIAG_OUTPUT_FAILURES] > 20,
          "in Diagnostics");
    teardown();

    setup();
    cmd(RIG_PING);
    t->board.fail_enable = true;
    cmd(RIG_ESTOP);
    run_for(RIG_DEFAULT_STOP_HOLD_MS * 1000u + 500u);
    CHECK((faults() & (RIG_FAULT_ESTOP | RIG_FAULT_DRIVE)) == (RIG_FAULT_ESTOP | RIG_FAULT_DRIVE) && t->board.quick_stop
              && t->board.clamp && t->device.state.output_pending,
          "an enable that cannot be switched off: DRIVE_FAULT, the quick stop and the clamp hold");
    teardown();
}

static void test_outputs_go_to_the_safe_side_first(void)
{
    setup();
    set_velocity(200000);
    t->board.output_log_length = 0;
    t->board.drive_not_ready = true;
    run_for(250);
    CHECK(strcmp(t->board.output_log, "eQV") == 0, "drive fault: enable off, quick stop on, then velocity 0");
    teardown();

    setup();
    set_velocity(200000);
    t->board.output_log_length = 0;
    cmd(RIG_ESTOP);
    CHECK(strcmp(t->board.output_log, "QCV") == 0, "e-stop: quick stop, clamp, then velocity 0 (enable braking)");
    teardown();
}

static void test_outputs_are_refreshed_when_the_board_asks(void)
{
    rig_device_config c = fake_board_vector_config();
    c.output_refresh_ms = 5;
    setup_with(&c);
    set_velocity(100000);
    unsigned before = t->board.output_calls;
    run_for(20000);
    CHECK(t->board.output_calls - before == 4u * 4u, "every output written again every 5 ms");
    CHECK(t->board.drive_velocity_um_s == 100000 && t->board.enable, "with the values in force");
    teardown();
}

/* -- 5.9 the reset cause ---------------------------------------------------------- */

static void test_device_reset_is_latched_after_an_abnormal_reset(void)
{
    static const uint8_t causes[] = {RIG_RESET_MCU_WATCHDOG, RIG_RESET_FAULT_HANDLER, RIG_RESET_POWER_ON,
                                     RIG_RESET_PIN, RIG_RESET_UNKNOWN, RIG_RESET_SOFTWARE, RIG_RESET_BROWN_OUT};
    for (unsigned i = 0; i < sizeof causes; i++) {
        t = calloc(1, sizeof *t);
        fake_board_init(&t->board, &t->hal);
        t->board.diagnostics.reset_cause = causes[i];
        t->board.diagnostics.reset_exception = causes[i] == RIG_RESET_FAULT_HANDLER ? 3 : 0;
        rig_device_config c = fake_board_vector_config();
        CHECK(rig_device_init(&t->device, &c, &t->hal), "init");
        bool abnormal = i < 2;
        CHECK((faults() == RIG_FAULT_DEVICE_RESET) == abnormal, "DEVICE_RESET only after a watchdog or fault handler");
        CHECK(t->board.quick_stop == abnormal && !t->board.enable, "the drive disabled either way");
        uint16_t seq = set_velocity(100000);
        CHECK(answer_now(seq) == (abnormal ? RIG_NACK_FAULTED : -1), "no motion before it is cleared");
        rig_message q = {.type = RIG_GET_DIAGNOSTICS};
        seq = send_message(q);
        take();
        const rig_message *d = last_of(RIG_DIAGNOSTICS);
        CHECK(d && d->body.diagnostics.acked_seq == seq && d->body.diagnostics.reset_cause == causes[i]
                  && d->body.diagnostics.reset_exception == (causes[i] == RIG_RESET_FAULT_HANDLER ? 3 : 0),
              "the host sees why");
        seq = cmd(RIG_CLEAR_FAULTS);
        CHECK(answer_now(seq) == 0 && faults() == 0, "its cause is gone: ClearFaults clears it");
        teardown();
    }
}

/* -- queries, controller commands -------------------------------------------------- */

static void test_queries_answer_and_leave_the_watchdog_alone(void)
{
    setup();
    t->board.diagnostics.uart_errors = 3;
    t->board.diagnostics.rx_overruns = 4;
    t->board.diagnostics.watchdog_resets = 5;
    t->board.diagnostics.worst_loop_us = 42;
    t->board.diagnostics.worst_loop_cycles = 2100;
    const uint8_t garbage[] = {0x05, 0x01, 0x02, 0x03, 0x04, 0x00};
    rig_device_receive(&t->device, garbage, sizeof garbage); /* a frame with a bad CRC */
    t->board.tx_drops = true;
    cmd(RIG_PING); /* its Ack is dropped */
    t->board.tx_drops = false;
    cmd(RIG_HELLO);
    take();
    rig_message q = {.type = RIG_GET_CAPABILITIES};
    uint16_t caps = send_message(q);
    q.type = RIG_GET_DIAGNOSTICS;
    uint16_t diag = send_message(q);
    take();
    CHECK(t->count == 2 && t->seen[0].type == RIG_CAPABILITIES && t->seen[1].type == RIG_DIAGNOSTICS,
          "answered in order, no Ack");
    const rig_capabilities *c = &t->seen[0].body.capabilities;
    uint16_t features = (uint16_t)(fake_board_vector_config().features | (RIG_FW_SIM ? RIG_FEATURE_SIMULATED : 0));
    CHECK(c->acked_seq == caps && c->features == features && c->rate_count == 0 && c->max_link_grace_ms == 0,
          "the board's features, no balance loop");
    const rig_diagnostics *d = &t->seen[1].body.diagnostics;
    CHECK(d->acked_seq == diag && d->reset_cause == RIG_RESET_POWER_ON && d->counter[RIG_DIAG_UART_ERRORS] == 3
              && d->counter[RIG_DIAG_RX_OVERRUNS] == 4 && d->counter[RIG_DIAG_WATCHDOG_RESETS] == 5
              && d->counter[RIG_DIAG_WORST_LOOP_US] == 42 && d->counter[RIG_DIAG_WORST_LOOP_CYCLES] == 2100,
          "the board's counters");
    CHECK(d->counter[RIG_DIAG_RX_FRAME_ERRORS] == 1 && d->counter[RIG_DIAG_TX_FRAMES_DROPPED] == 1
              && d->counter[RIG_DIAG_LATE_SAMPLES] == 0 && d->counter[RIG_DIAG_OUTPUT_FAILURES] == 0,
          "the core's counters");
    run_for(300000);
    CHECK(faults() == 0 && !t->board.enable, "queries start no session: no trip, the drive stays disabled");
    teardown();
}

static void test_controller_commands_on_a_device_without_the_loop(void)
{
    setup();
    rig_message m = {.type = RIG_LOAD_GAIN};
    m.body.load_gain.rate_hz = 1000;
    uint16_t gain = send_message(m);
    m = (rig_message){.type = RIG_ARM};
    uint16_t arm = send_message(m);
    const uint8_t nan_gain[] = {RIG_LOAD_GAIN, 0x30, 0, 0xe8, 0x03, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                0, 0, 0xc0, 0x7f};
    send_payload(nan_gain, sizeof nan_gain);
    const uint8_t short_limits[] = {RIG_LOAD_LIMITS, 0x31, 0, 1, 2, 3};
    send_payload(short_limits, sizeof short_limits);
    take();
    CHECK(answer_to(gain) == RIG_NACK_UNSUPPORTED && answer_to(arm) == RIG_NACK_UNSUPPORTED, "UNSUPPORTED");
    CHECK(answer_to(0x30) == RIG_NACK_UNSUPPORTED, "the fields are not looked at (a NaN gain)");
    CHECK(answer_to(0x31) == RIG_NACK_BAD_LENGTH, "the length is");
    CHECK(!(rig_device_status(&t->device) & RIG_STATUS_LOOP_RUNNING), "no loop runs");
    run_for(100250);
    CHECK(faults() == RIG_FAULT_WATCHDOG, "valid commands: they armed the watchdog");
    teardown();
}

static void test_invalid_configurations_are_refused(void)
{
    fake_board board;
    rig_hal hal;
    rig_device device;
    fake_board_init(&board, &hal);
    rig_device_config good = fake_board_vector_config();
    CHECK(rig_device_init(&device, &good, &hal), "the vector configuration is valid");
    rig_device_config c = good;
    c.rates_hz[1] = 300;
    CHECK(!rig_device_init(&device, &c, &hal), "a rate whose period is not whole microseconds");
    c = good;
    c.rates_hz[0] = 0;
    CHECK(!rig_device_init(&device, &c, &hal), "rate 0");
    c = good;
    c.rate_count = 9;
    CHECK(!rig_device_init(&device, &c, &hal), "9 rates");
    c = good;
    c.rate_count = 0;
    CHECK(!rig_device_init(&device, &c, &hal), "no rate");
    c = good;
    c.travel_min_um = c.travel_max_um;
    CHECK(!rig_device_init(&device, &c, &hal), "empty travel");
    c = good;
    c.max_velocity_um_s = 0;
    CHECK(!rig_device_init(&device, &c, &hal), "no velocity");
    c = good;
    c.watchdog_ms = 0;
    CHECK(!rig_device_init(&device, &c, &hal), "no watchdog");
    c = good;
    c.firmware_id[12] = 'x';
    CHECK(!rig_device_init(&device, &c, &hal), "firmware id with a character after its NUL");
    c = good;
    c.firmware_id[0] = (char)0x80;
    CHECK(!rig_device_init(&device, &c, &hal), "firmware id not ASCII");
    rig_hal partial = hal;
    partial.end_switch_max = NULL;
    CHECK(!rig_device_init(&device, &good, &partial), "a missing HAL function");
    partial = hal;
    partial.drive_ready = NULL;
    CHECK(!rig_device_init(&device, &good, &partial), "no drive-ready input function");
    partial = hal;
    partial.set_drive_enable = NULL;
    CHECK(!rig_device_init(&device, &good, &partial), "no drive-enable output function");
    partial = hal;
    partial.sim_command = NULL;
    partial.sim_status = NULL;
    partial.board_diagnostics = NULL;
    CHECK(rig_device_init(&device, &good, &partial), "the simulator hooks and the board diagnostics are optional");
    c = good;
    c.features |= RIG_FEATURE_CONTROLLER;
    CHECK(!rig_device_init(&device, &c, &hal), "a balance loop this core does not have");
    c = good;
    c.features |= RIG_FEATURE_SIMULATED;
    CHECK(!rig_device_init(&device, &c, &hal), "the simulator's flag is the build's");
    c = good;
    c.stop_hold_ms = 10001;
    CHECK(!rig_device_init(&device, &c, &hal), "a stop hold over 10 s");
    c = good;
    c.sample_window_us = 1000;
    CHECK(!rig_device_init(&device, &c, &hal), "a sample window as long as the shortest period");
    fake_board_free(&board);
}

static void test_quick_stop_against_the_kinematic_cart(void)
{
    setup();
    t->board.plant = true;
    start_telemetry(1000);
    for (int i = 0; i < 300; i++) {
        set_velocity(300000);
        run_for(1000);
    }
    CHECK(t->board.velocity_um_s > 290000, "the cart follows the lag");
    set_velocity(0);
    run_for(20000);
    CHECK(t->board.velocity_um_s > 150000, "SetVelocity(0): still slowing 20 ms later (the lag)");
    run_for(80000);
    for (int i = 0; i < 300; i++) {
        set_velocity(-300000);
        run_for(1000);
    }
    run_for(100250);
    CHECK(faults() == RIG_FAULT_WATCHDOG, "watchdog");
    run_for(250);
    CHECK(t->board.velocity_um_s == 0, "a fault stops the cart within one step");
    take();
    teardown();
}

int main(void)
{
    test_power_up_state();
    test_hello_reply();
    test_answers_in_order();
    test_watchdog_trips_after_the_watchdog_time();
    test_watchdog_is_fed_by_valid_commands_only();
    test_hello_disarms_the_watchdog();
    test_simulator_commands();
    test_estop_command();
    test_estop_button();
    test_encoder_error_and_partial_clear();
    test_travel_limit_latches_and_rearms();
    test_end_switches_count_as_the_limit();
    test_set_velocity_checks_in_order();
    test_clamp();
    test_zero_encoder();
    test_telemetry_on_the_device_clock();
    test_telemetry_across_a_rate_change();
    test_late_polls();
    test_telemetry_is_stamped_when_read();
    test_poll_says_when_it_next_wants_to_run();
    test_frames_dropped_by_the_uart_use_their_seq();
    test_the_drive_is_enabled_only_during_a_session();
    test_a_watchdog_trip_releases_the_drive();
    test_drive_fault_from_the_ready_input();
    test_a_failed_output_latches_drive_fault_and_is_written_again();
    test_outputs_go_to_the_safe_side_first();
    test_outputs_are_refreshed_when_the_board_asks();
    test_device_reset_is_latched_after_an_abnormal_reset();
    test_queries_answer_and_leave_the_watchdog_alone();
    test_controller_commands_on_a_device_without_the_loop();
    test_garbage_costs_at_most_the_frame_it_is_glued_to();
    test_invalid_configurations_are_refused();
    test_quick_stop_against_the_kinematic_cart();
    return test_summary(RIG_FW_SIM ? "test_device (simulator build)" : "test_device (real firmware build)");
}
