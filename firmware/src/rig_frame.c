/* Frame layer: COBS + CRC-32 framing and the counting receiver (see rig_frame.h). */
#include "rig_frame.h"

#include <string.h>

#include "rig_crc32.h"

size_t rig_cobs_encode(const uint8_t *data, size_t length, uint8_t *out)
{
    size_t code_at = 0; /* where the code byte of the current group goes */
    size_t written = 1;
    uint8_t code = 1;   /* the group's length so far, plus one */
    for (size_t i = 0; i < length; i++) {
        if (data[i] == 0u) {
            out[code_at] = code;
            code_at = written++;
            code = 1;
            continue;
        }
        out[written++] = data[i];
        code++;
        if (code == 0xFFu) { /* 254 non-zero bytes: a full group with no implied zero */
            out[code_at] = code;
            code_at = written++;
            code = 1;
        }
    }
    out[code_at] = code;
    return written;
}

size_t rig_cobs_decode(const uint8_t *data, size_t length, uint8_t *out)
{
    size_t in = 0;
    size_t written = 0;
    while (in < length) {
        uint8_t code = data[in];
        size_t end = in + code;
        if (code == 0u || end > length) {
            return SIZE_MAX;
        }
        /* forward copy: out never runs ahead of data, so this works in place */
        for (size_t i = in + 1u; i < end; i++) {
            out[written++] = data[i];
        }
        in = end;
        if (code != 0xFFu && in < length) {
            out[written++] = 0u;
        }
    }
    return written;
}

size_t rig_frame_encode(const uint8_t *payload, size_t length, uint8_t out[RIG_MAX_FRAME])
{
    uint8_t body[RIG_MAX_PAYLOAD + RIG_CRC_SIZE];
    if (length == 0u || length > RIG_MAX_PAYLOAD) {
        return 0;
    }
    memcpy(body, payload, length);
    uint32_t crc = rig_crc32(payload, length);
    for (unsigned i = 0; i < RIG_CRC_SIZE; i++) {
        body[length + i] = (uint8_t)(crc >> (8u * i));
    }
    size_t size = rig_cobs_encode(body, length + RIG_CRC_SIZE, out);
    out[size] = 0u;
    return size + 1u;
}

void rig_receiver_init(rig_receiver *rx)
{
    memset(rx, 0, sizeof *rx);
}

static void drop(rig_receiver *rx, uint32_t *counter)
{
    (*counter)++;
    rx->counters.bytes_discarded += rx->length;
    rx->counters.resyncs++;
}

static void track_seq(rig_receiver *rx, uint16_t seq)
{
    if (rx->seq_known && seq != rx->expected_seq) {
        uint16_t jump = (uint16_t)(seq - rx->expected_seq);
        if (jump < 0x8000u) {
            rx->counters.sequence_gaps += jump;
        } else {
            rx->counters.sequence_restarts++;
        }
    }
    rx->seq_known = true;
    rx->expected_seq = (uint16_t)(seq + 1u);
}

/* The frame in rx->buffer ended at a delimiter: check it, count it, decode it. */
static rig_rx_event end_of_frame(rig_receiver *rx, rig_decode_status *status, rig_message *message)
{
    rig_counters *c = &rx->counters;
    size_t size = rig_cobs_decode(rx->buffer, rx->length, rx->buffer);
    if (size == SIZE_MAX) {
        drop(rx, &c->cobs_errors);
        return RIG_RX_NOTHING;
    }
    if (size < RIG_CRC_SIZE + 1u) {
        drop(rx, &c->too_short);
        return RIG_RX_NOTHING;
    }
    size_t length = size - RIG_CRC_SIZE;
    uint32_t sent = (uint32_t)rx->buffer[length] | (uint32_t)rx->buffer[length + 1u] << 8
                    | (uint32_t)rx->buffer[length + 2u] << 16 | (uint32_t)rx->buffer[length + 3u] << 24;
    if (rig_crc32(rx->buffer, length) != sent) {
        drop(rx, &c->crc_errors);
        return RIG_RX_NOTHING;
    }
    c->frames_ok++;
    rx->payload_length = (uint8_t)length;
    if (length >= RIG_HEADER_SIZE) {
        track_seq(rx, (uint16_t)(rx->buffer[1] | rx->buffer[2] << 8));
    }
    *status = rig_decode_payload(rx->buffer, length, message);
    switch (*status) {
    case RIG_DECODE_OK: c->messages_ok++; break;
    case RIG_DECODE_UNKNOWN_TYPE: c->unknown_type++; break;
    case RIG_DECODE_BAD_VALUE: c->bad_value++; break;
    case RIG_DECODE_NO_HEADER:
    case RIG_DECODE_BAD_LENGTH:
    default: c->bad_length++; break;
    }
    return RIG_RX_PAYLOAD;
}

rig_rx_event rig_receiver_push(rig_receiver *rx, uint8_t byte, rig_decode_status *status,
                               rig_message *message)
{
    if (byte != 0u) {
        if (rx->skipping) {
            rx->counters.bytes_discarded++;
        } else if (rx->length == RIG_MAX_ENCODED) {
            /* one byte more than the longest legal frame: drop it all, skip to the next 0x00 */
            rx->counters.oversized++;
            rx->counters.bytes_discarded += rx->length + 1u;
            rx->length = 0;
            rx->skipping = true;
        } else {
            rx->buffer[rx->length++] = byte;
        }
        return RIG_RX_NOTHING;
    }
    if (rx->skipping) {
        rx->skipping = false;
        rx->counters.resyncs++;
        return RIG_RX_NOTHING;
    }
    if (rx->length == 0u) {
        return RIG_RX_NOTHING; /* an empty frame: an idle line or a sender's extra delimiter */
    }
    rig_rx_event event = end_of_frame(rx, status, message);
    rx->length = 0;
    return event;
}
