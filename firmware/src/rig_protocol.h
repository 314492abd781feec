/*
 * The rig wire protocol (firmware_protocol/PROTOCOL.md, version 2): constants, the
 * message record and its codec.
 *
 * A message is a type code, a sequence number and a body of fixed-point integers, as on
 * the wire: micrometres (_um), micrometres per second (_um_s), microradians (_urad),
 * millionths (_micro), microseconds (_us), milliseconds (_ms), encoder counts. The
 * controller commands' f32 coefficients are kept as their IEEE 754 binary32 bit patterns
 * (_bits): no floating point anywhere in the codec.
 *
 * How it fails: rig_encode_payload returns 0 for a message the wire cannot carry (an
 * unknown type, more than 8 telemetry rates, a firmware_id that is not NUL-padded
 * ASCII, an unknown Nack reason, SimFault kind, reset cause, loop state or stop reason,
 * a non-finite f32, more than 8 loop rates, an unknown Arm or Disarm mode); rig_decode_payload returns the
 * reason a payload is not a valid message (the RIG_DECODE_* codes map one to one onto
 * the host's counters unknown_type, bad_length and bad_value).
 */
#ifndef RIG_PROTOCOL_H
#define RIG_PROTOCOL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define RIG_PROTOCOL_VERSION 2u

#define RIG_MAX_PAYLOAD 64u   /* bytes of payload in one frame */
#define RIG_CRC_SIZE 4u       /* CRC-32, little-endian, after the payload */
#define RIG_MAX_ENCODED 69u   /* longest COBS-encoded frame, without its delimiter */
#define RIG_MAX_FRAME 70u     /* longest wire frame, delimiter included */
#define RIG_HEADER_SIZE 3u    /* type u8, seq u16 */
#define RIG_FIRMWARE_ID_SIZE 16u
#define RIG_MAX_TELEMETRY_RATES 8u
#define RIG_MAX_LOOP_RATES 8u
#define RIG_GAINS 5u          /* LoadGain: [x - x_ref, x', alpha, alpha', u_prev] */
#define RIG_ESTIMATOR_ROWS 4u /* LoadEstimator rows: x, x', alpha, alpha' */
#define RIG_DIAGNOSTIC_COUNTERS 11u
#define RIG_SWING_UP_F32 14u  /* LoadSwingUp's f32 fields */
#define RIG_LET_DOWN_F32 5u   /* LoadLetDown's f32 fields */
#define RIG_VELOCITY_NONE INT32_MAX /* Telemetry cart_velocity: not measured */

/* Type codes (PROTOCOL.md section 4). */
enum {
    RIG_HELLO = 0x01,
    RIG_PING = 0x02,
    RIG_GET_CAPABILITIES = 0x03,
    RIG_GET_DIAGNOSTICS = 0x04,
    RIG_SET_VELOCITY = 0x10,
    RIG_CLAMP = 0x11,
    RIG_START_TELEMETRY = 0x12,
    RIG_STOP_TELEMETRY = 0x13,
    RIG_ZERO_ENCODER = 0x14,
    RIG_CLEAR_FAULTS = 0x15,
    RIG_ESTOP = 0x16,
    RIG_LOAD_GAIN = 0x20,
    RIG_LOAD_ESTIMATOR = 0x21,
    RIG_LOAD_LIMITS = 0x22,
    RIG_ARM = 0x23,
    RIG_DISARM = 0x24,
    RIG_LOAD_SWING_UP = 0x25,
    RIG_LOAD_LET_DOWN = 0x26,
    RIG_SIM_HOLD = 0x70,
    RIG_SIM_RELEASE = 0x71,
    RIG_SIM_FAULT = 0x72,
    RIG_HELLO_REPLY = 0x81,
    RIG_TELEMETRY = 0x82,
    RIG_ACK = 0x83,
    RIG_NACK = 0x84,
    RIG_CAPABILITIES = 0x85,
    RIG_DIAGNOSTICS = 0x86,
    RIG_LOOP_REPORT = 0x87
};

/* Nack reasons. */
enum {
    RIG_NACK_UNKNOWN_TYPE = 1,
    RIG_NACK_BAD_LENGTH = 2,
    RIG_NACK_OUT_OF_RANGE = 3,
    RIG_NACK_FAULTED = 4,
    RIG_NACK_UNSUPPORTED = 5,
    RIG_NACK_CAUSE_PRESENT = 6,
    RIG_NACK_BUSY = 7,
    RIG_NACK_INCOMPLETE = 8
};

/* Status flags (not latched). */
enum {
    RIG_STATUS_CLAMPED = 0x0001,
    RIG_STATUS_TELEMETRY_ON = 0x0002,
    RIG_STATUS_DRIVE_ENABLED = 0x0004,
    RIG_STATUS_HELD = 0x0008,
    RIG_STATUS_SIMULATED = 0x0010,
    RIG_STATUS_STAND_IN = 0x0020,
    RIG_STATUS_LOOP_RUNNING = 0x0040,
    RIG_STATUS_DRIVE_READY = 0x0080
};

/* Fault flags (latched). */
enum {
    RIG_FAULT_WATCHDOG = 0x0001,
    RIG_FAULT_TRAVEL_LIMIT = 0x0002,
    RIG_FAULT_ESTOP = 0x0004,
    RIG_FAULT_ENCODER = 0x0008,
    RIG_FAULT_DRIVE = 0x0010,        /* DRIVE_FAULT: the drive is not ready, or an output write failed */
    RIG_FAULT_DEVICE_RESET = 0x0020, /* started after an MCU watchdog or fault-handler reset */
    RIG_FAULT_LOOP_STOPPED = 0x0040  /* the device's balance loop stopped itself */
};

/* Feature flags (Capabilities): what a device has. */
enum {
    RIG_FEATURE_SIMULATED = 0x0001,
    RIG_FEATURE_STAND_IN = 0x0002,
    RIG_FEATURE_CONTROLLER = 0x0004,
    RIG_FEATURE_CART_VELOCITY = 0x0008,
    RIG_FEATURE_DRIVE_ENABLE = 0x0010,
    RIG_FEATURE_DRIVE_READY = 0x0020,
    RIG_FEATURE_MCU_WATCHDOG = 0x0040,
    RIG_FEATURE_END_SWITCHES = 0x0080,
    RIG_FEATURE_ESTOP_INPUT = 0x0100,
    RIG_FEATURE_ENCODER_ERROR_INPUT = 0x0200,
    RIG_FEATURE_CLAMP = 0x0400
};

/* Why the device last started (Diagnostics' reset_cause, PROTOCOL.md 5.9). */
enum {
    RIG_RESET_UNKNOWN = 0,
    RIG_RESET_POWER_ON = 1,
    RIG_RESET_PIN = 2,
    RIG_RESET_BROWN_OUT = 3,
    RIG_RESET_SOFTWARE = 4,
    RIG_RESET_MCU_WATCHDOG = 5,
    RIG_RESET_FAULT_HANDLER = 6
};

/* The device loop's phase, flags and why it last stopped (LoopReport, PROTOCOL.md 5.10). */
enum { RIG_PHASE_IDLE = 0, RIG_PHASE_BALANCING = 1, RIG_PHASE_SWINGING = 2, RIG_PHASE_LETTING_DOWN = 3 };
enum { RIG_LOOP_FLAG_GRACE = 0x01, RIG_LOOP_FLAG_LINK_LOST = 0x02 };
enum {
    RIG_STOP_NONE = 0,
    RIG_STOP_DISARM = 1,
    RIG_STOP_ANGLE = 2,
    RIG_STOP_TRAVEL = 3,
    RIG_STOP_ESTIMATOR = 4,
    RIG_STOP_FAULT = 5,
    RIG_STOP_LINK_LOST = 6,
    RIG_STOP_OVERRUN = 7,
    RIG_STOP_CLAMP = 8,
    RIG_STOP_NOT_CAUGHT = 9,
    RIG_STOP_ENERGY = 10,
    RIG_STOP_LET_DOWN = 11
};
/* Arm's and Disarm's mode byte. */
enum { RIG_ARM_BALANCE = 0, RIG_ARM_SWING_UP = 1 };
enum { RIG_DISARM_STOP = 0, RIG_DISARM_LET_DOWN = 1 };

/* SimFault kinds (simulated rig only). */
enum {
    RIG_SIM_LINK_DOWN = 1,
    RIG_SIM_ENCODER_STUCK = 2,
    RIG_SIM_PUSH = 3,
    RIG_SIM_ESTOP_BUTTON = 4,
    RIG_SIM_ENCODER_ERROR = 5,
    RIG_SIM_DRIVE_FAULT = 6
};

typedef struct {
    uint16_t protocol_version;
    char firmware_id[RIG_FIRMWARE_ID_SIZE]; /* ASCII 0x01-0x7F, NUL-padded */
    uint32_t counts_per_turn;
    int32_t travel_min_um;
    int32_t travel_max_um;
    int32_t max_velocity_um_s;
    uint16_t watchdog_ms;
    uint8_t rate_count; /* 0..RIG_MAX_TELEMETRY_RATES */
    uint16_t rates_hz[RIG_MAX_TELEMETRY_RATES];
} rig_hello_reply;

typedef struct {
    uint64_t device_time_us;
    int32_t encoder_counts;
    int32_t cart_position_um;
    int32_t cart_velocity_um_s; /* RIG_VELOCITY_NONE: not measured */
    int32_t commanded_velocity_um_s;
    uint16_t status;
    uint16_t faults;
} rig_telemetry;

typedef struct {
    uint16_t acked_seq;
    uint16_t features;        /* RIG_FEATURE_* */
    uint16_t max_link_grace_ms;
    uint8_t rate_count;       /* 0..RIG_MAX_LOOP_RATES */
    uint16_t rates_hz[RIG_MAX_LOOP_RATES];
} rig_capabilities;

/* Diagnostics: counter[] in the wire's order (PROTOCOL.md section 4). */
enum {
    RIG_DIAG_WATCHDOG_RESETS = 0,
    RIG_DIAG_UART_ERRORS,
    RIG_DIAG_RX_OVERRUNS,
    RIG_DIAG_RX_FRAME_ERRORS,
    RIG_DIAG_TX_FRAMES_DROPPED,
    RIG_DIAG_LATE_SAMPLES,
    RIG_DIAG_OUTPUT_FAILURES,
    RIG_DIAG_WORST_LOOP_US,
    RIG_DIAG_WORST_LOOP_CYCLES,
    RIG_DIAG_WORST_TICK_US,
    RIG_DIAG_WORST_TICK_CYCLES
};

typedef struct {
    uint16_t acked_seq;
    uint8_t reset_cause;     /* RIG_RESET_* */
    uint8_t reset_exception; /* exception number of the fault handler, 0 if none */
    uint32_t counter[RIG_DIAGNOSTIC_COUNTERS];
} rig_diagnostics;

typedef struct {
    uint64_t device_time_us;
    uint32_t tick;
    int32_t applied_velocity_um_s;
    int32_t x_um;
    int32_t x_dot_um_s;
    int32_t alpha_urad;
    int32_t alpha_dot_urad_s;
    uint16_t overruns;
    uint8_t phase;       /* RIG_PHASE_* */
    uint8_t flags;       /* RIG_LOOP_FLAG_* */
    uint8_t attempt;     /* the swing-up attempt, 0 when armed to balance */
    uint8_t stop_reason; /* RIG_STOP_* */
} rig_loop_report;

typedef struct {
    int32_t setpoint_um;
    int32_t angle_limit_urad;
    int32_t travel_margin_um;
    int32_t velocity_clip_um_s;
    int32_t innovation_limit_urad;
    uint16_t link_grace_ms;
    int8_t encoder_sign;          /* +1 or -1 */
    uint32_t tracking_gain_bits;  /* f32 */
} rig_load_limits;

/* LoadSwingUp: RIG_SWING_UP_F32 f32 (PROTOCOL.md 5.10's order), the timeout, the attempts. */
typedef struct {
    uint32_t f32_bits[RIG_SWING_UP_F32];
    uint16_t timeout_ms;
    uint8_t max_attempts;
} rig_load_swing_up;

/* LoadLetDown: RIG_LET_DOWN_F32 f32, the timeout and the settling time. */
typedef struct {
    uint32_t f32_bits[RIG_LET_DOWN_F32];
    uint16_t timeout_ms;
    uint16_t settle_ms;
} rig_load_let_down;

/* One message of either direction; `type` says which member of the union is used. */
typedef struct {
    uint8_t type;
    uint16_t seq;
    union {
        struct { uint16_t protocol_version; } hello;
        struct { int32_t velocity_um_s; } set_velocity;
        struct { bool clamped; } clamp;
        struct { uint16_t rate_hz; } start_telemetry;
        struct { int32_t angle_urad; } sim_hold;
        struct { uint8_t kind; int32_t value_micro; } sim_fault;
        struct { uint16_t rate_hz; uint32_t gain_bits[RIG_GAINS]; } load_gain;
        struct {
            uint8_t row;
            uint32_t transition_bits[4];
            uint32_t input_gain_bits;
            uint32_t correction_bits[3];
        } load_estimator;
        rig_load_limits load_limits;
        rig_load_swing_up load_swing_up;
        rig_load_let_down load_let_down;
        struct { uint8_t mode; } arm;    /* RIG_ARM_* */
        struct { uint8_t mode; } disarm; /* RIG_DISARM_* */
        rig_hello_reply hello_reply;
        rig_telemetry telemetry;
        struct { uint16_t acked_seq; uint8_t acked_type; } ack;
        struct { uint16_t acked_seq; uint8_t acked_type; uint8_t reason; } nack;
        rig_capabilities capabilities;
        rig_diagnostics diagnostics;
        rig_loop_report loop_report;
    } body;
} rig_message;

typedef enum {
    RIG_DECODE_OK = 0,
    RIG_DECODE_NO_HEADER,    /* shorter than the 3-byte header: counted as bad_length, no seq */
    RIG_DECODE_UNKNOWN_TYPE, /* unassigned type code */
    RIG_DECODE_BAD_LENGTH,   /* length does not match the type */
    RIG_DECODE_BAD_VALUE     /* a field outside its set */
} rig_decode_status;

/* True for the host-to-device codes (simulator codes 0x70-0x72 included). */
bool rig_is_command(uint8_t type);

/* True for the balance loop's commands 0x20-0x26. */
bool rig_is_controller_command(uint8_t type);

/* True for an f32 bit pattern that is finite (not infinity, not NaN). */
bool rig_f32_finite(uint32_t bits);

/* True for the simulated rig's commands 0x70-0x72. */
bool rig_is_sim_command(uint8_t type);

/* The payload (header and body) of `message` in `payload` (RIG_MAX_PAYLOAD bytes);
 * returns its length, or 0 if the message cannot be put on the wire. */
size_t rig_encode_payload(const rig_message *message, uint8_t payload[RIG_MAX_PAYLOAD]);

/* Decode `length` bytes of a CRC-checked payload into `message`. Whenever the payload
 * holds a header (length >= 3), message->type and message->seq are set even if the
 * result is not RIG_DECODE_OK, so a device can Nack it. */
rig_decode_status rig_decode_payload(const uint8_t *payload, size_t length, rig_message *message);

#endif
