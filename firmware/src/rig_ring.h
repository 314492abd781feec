/*
 * A byte queue from one interrupt handler to the main loop (single producer, single
 * consumer, no locks): the UART receive interrupt pushes, the main loop pops and feeds
 * rig_device_receive. RIG_RING_SIZE is a power of two up to 256 (uint8_t indices, each
 * written by one side only, so a single-core MCU needs no atomics beyond volatile).
 *
 * A push into a full queue drops the byte and counts it in `overruns`: the frame it
 * belonged to then fails its CRC and is dropped whole by the receiver.
 */
#ifndef RIG_RING_H
#define RIG_RING_H

#include <stdbool.h>
#include <stdint.h>

#ifndef RIG_RING_SIZE
#define RIG_RING_SIZE 256u
#endif

#if RIG_RING_SIZE > 256u || (RIG_RING_SIZE & (RIG_RING_SIZE - 1u)) != 0u
#error "RIG_RING_SIZE must be a power of two, at most 256"
#endif

typedef struct {
    volatile uint8_t head;     /* written by the producer only */
    volatile uint8_t tail;     /* written by the consumer only */
    volatile uint32_t overruns;
    uint8_t data[RIG_RING_SIZE];
} rig_ring;

/* Interrupt side: queue one byte, or count an overrun. */
static inline void rig_ring_push(rig_ring *ring, uint8_t byte)
{
    uint8_t head = ring->head;
    if ((uint8_t)(head - ring->tail) >= (uint8_t)(RIG_RING_SIZE - 1u)) {
        ring->overruns++;
        return;
    }
    ring->data[head & (RIG_RING_SIZE - 1u)] = byte;
    ring->head = (uint8_t)(head + 1u);
}

/* Main-loop side: take the next byte; false if the queue is empty. */
static inline bool rig_ring_pop(rig_ring *ring, uint8_t *byte)
{
    uint8_t tail = ring->tail;
    if (tail == ring->head) {
        return false;
    }
    *byte = ring->data[tail & (RIG_RING_SIZE - 1u)];
    ring->tail = (uint8_t)(tail + 1u);
    return true;
}

#endif
