/*
 * The rig wire protocol (firmware_protocol/PROTOCOL.md, version 1): constants, the
 * message record and its codec.
 *
 * A message is a type code, a sequence number and a body of fixed-point integers, as on
 * the wire: micrometres (_um), micrometres per second (_um_s), microradians (_urad),
 * millionths (_micro), microseconds (_us), milliseconds (_ms), encoder counts. No
 * floating point anywhere.
 *
 * How it fails: rig_encode_payload returns 0 for a message the wire cannot carry (an
 * unknown type, more than 8 telemetry rates, a firmware_id that is not NUL-padded
 * ASCII, an unknown Nack reason or SimFault kind); rig_decode_payload returns the
 * reason a payload is not a valid message (the RIG_DECODE_* codes map one to one onto
 * the host's counters unknown_type, bad_length and bad_value).
 */
#ifndef RIG_PROTOCOL_H
#define RIG_PROTOCOL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define RIG_PROTOCOL_VERSION 1u

#define RIG_MAX_PAYLOAD 64u   /* bytes of payload in one frame */
#define RIG_CRC_SIZE 4u       /* CRC-32, little-endian, after the payload */
#define RIG_MAX_ENCODED 69u   /* longest COBS-encoded frame, without its delimiter */
#define RIG_MAX_FRAME 70u     /* longest wire frame, delimiter included */
#define RIG_HEADER_SIZE 3u    /* type u8, seq u16 */
#define RIG_FIRMWARE_ID_SIZE 16u
#define RIG_MAX_TELEMETRY_RATES 8u
#define RIG_VELOCITY_NONE INT32_MAX /* Telemetry cart_velocity: not measured */

/* Type codes (PROTOCOL.md section 4). */
enum {
    RIG_HELLO = 0x01,
    RIG_PING = 0x02,
    RIG_SET_VELOCITY = 0x10,
    RIG_CLAMP = 0x11,
    RIG_START_TELEMETRY = 0x12,
    RIG_STOP_TELEMETRY = 0x13,
    RIG_ZERO_ENCODER = 0x14,
    RIG_CLEAR_FAULTS = 0x15,
    RIG_ESTOP = 0x16,
    RIG_SIM_HOLD = 0x70,
    RIG_SIM_RELEASE = 0x71,
    RIG_SIM_FAULT = 0x72,
    RIG_HELLO_REPLY = 0x81,
    RIG_TELEMETRY = 0x82,
    RIG_ACK = 0x83,
    RIG_NACK = 0x84
};

/* Nack reasons. */
enum {
    RIG_NACK_UNKNOWN_TYPE = 1,
    RIG_NACK_BAD_LENGTH = 2,
    RIG_NACK_OUT_OF_RANGE = 3,
    RIG_NACK_FAULTED = 4,
    RIG_NACK_UNSUPPORTED = 5,
    RIG_NACK_CAUSE_PRESENT = 6
};

/* Status flags (not latched). */
enum {
    RIG_STATUS_CLAMPED = 0x0001,
    RIG_STATUS_TELEMETRY_ON = 0x0002,
    RIG_STATUS_DRIVE_ENABLED = 0x0004,
    RIG_STATUS_HELD = 0x0008,
    RIG_STATUS_SIMULATED = 0x0010
};

/* Fault flags (latched). */
enum {
    RIG_FAULT_WATCHDOG = 0x0001,
    RIG_FAULT_TRAVEL_LIMIT = 0x0002,
    RIG_FAULT_ESTOP = 0x0004,
    RIG_FAULT_ENCODER = 0x0008
};

/* SimFault kinds (simulated rig only). */
enum {
    RIG_SIM_LINK_DOWN = 1,
    RIG_SIM_ENCODER_STUCK = 2,
    RIG_SIM_PUSH = 3,
    RIG_SIM_ESTOP_BUTTON = 4,
    RIG_SIM_ENCODER_ERROR = 5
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
        rig_hello_reply hello_reply;
        rig_telemetry telemetry;
        struct { uint16_t acked_seq; uint8_t acked_type; } ack;
        struct { uint16_t acked_seq; uint8_t acked_type; uint8_t reason; } nack;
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
