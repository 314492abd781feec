/*
 * Frame layer: COBS(payload || CRC-32 LE) || 0x00 out, and the receiver that turns a
 * byte stream back into checked payloads (PROTOCOL.md section 2), with the receiver
 * counters of section 7.1.
 *
 * The receiver never fails: it drops bad frames and counts them, keeps at most one
 * frame (69 bytes) and resynchronises at the next 0x00. It also decodes each checked
 * payload (rig_protocol.h) and tracks the peer's sequence numbers, so one record holds
 * every counter a host or a device keeps.
 */
#ifndef RIG_FRAME_H
#define RIG_FRAME_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rig_protocol.h"

/* COBS-encode `length` bytes into `out` (room for length + length / 254 + 1 bytes);
 * returns the encoded length. The result holds no 0x00. */
size_t rig_cobs_encode(const uint8_t *data, size_t length, uint8_t *out);

/* COBS-decode `length` bytes (no 0x00 among them) into `out` (room for `length` bytes;
 * `out` may be `data` itself: the decoding runs in place). Returns the decoded length,
 * or SIZE_MAX if a code byte points past the end. */
size_t rig_cobs_decode(const uint8_t *data, size_t length, uint8_t *out);

/* The wire bytes of one frame (delimiter included) in `out`; returns their number, or
 * 0 if the payload is empty or longer than RIG_MAX_PAYLOAD. */
size_t rig_frame_encode(const uint8_t *payload, size_t length, uint8_t out[RIG_MAX_FRAME]);

/* Receiver counters (PROTOCOL.md 7.1), the same names as the host's. */
typedef struct {
    uint32_t frames_ok;
    uint32_t crc_errors;
    uint32_t cobs_errors;
    uint32_t oversized;
    uint32_t too_short;
    uint32_t bytes_discarded;
    uint32_t resyncs;
    uint32_t messages_ok;
    uint32_t unknown_type;
    uint32_t bad_length;
    uint32_t bad_value;
    uint32_t sequence_gaps;
    uint32_t sequence_restarts;
} rig_counters;

typedef struct {
    uint8_t buffer[RIG_MAX_ENCODED]; /* the frame being received; after a good frame, its payload */
    uint8_t length;                  /* bytes held in buffer */
    uint8_t payload_length;          /* after RIG_RX_PAYLOAD: the payload's length, in buffer[0..] */
    bool skipping;                   /* inside an oversized run: discard up to the next 0x00 */
    bool seq_known;                  /* a frame with a header has been seen */
    uint16_t expected_seq;
    rig_counters counters;
} rig_receiver;

/* What one received byte completed. */
typedef enum {
    RIG_RX_NOTHING = 0, /* no frame ended, or a dropped or empty frame ended */
    RIG_RX_PAYLOAD      /* a frame passed the CRC: see `status` and `message` */
} rig_rx_event;

/* An empty receiver with every counter at zero. */
void rig_receiver_init(rig_receiver *rx);

/* Feed one byte. On RIG_RX_PAYLOAD, *status tells whether the payload decoded and
 * *message holds it (type and seq set whenever the payload has a header); the payload
 * bytes are in rx->buffer[0 .. rx->payload_length) until the next push. The counters
 * are up to date either way. */
rig_rx_event rig_receiver_push(rig_receiver *rx, uint8_t byte, rig_decode_status *status,
                               rig_message *message);

#endif
