/*
 * A byte queue from one interrupt handler to the main loop (single producer, single
 * consumer, no locks): the UART receive interrupt pushes, the main loop pops and feeds
 * rig_device_receive. RIG_RING_SIZE is a power of two up to 256 (8-bit indices, each
 * written by one side only).
 *
 * The indices are C11 atomics: the producer stores the byte, then publishes the new head
 * with release order; the consumer reads the head with acquire order before the byte
 * (and releases the tail after it). `volatile` alone would not stop the compiler from
 * moving the byte's store past the head's (or the load before it); on a single-core
 * Cortex-M these compile to plain loads and stores with a DMB where the order needs it.
 *
 * A push into a full queue drops the byte and counts it in `overruns` (reported in
 * Diagnostics' rx_overruns): the frame it belonged to then fails its CRC and is dropped
 * whole by the receiver. The ports do not push into a full queue: they check
 * rig_ring_full first and leave the byte in the UART (its interrupt masked until the
 * main loop has taken some), so that a byte is lost, if at all, in the hardware, where
 * the UART flags it as an overrun.
 */
#ifndef RIG_RING_H
#define RIG_RING_H

#include <stdatomic.h>
#include <stdbool.h>
#include <stdint.h>

#ifndef RIG_RING_SIZE
#define RIG_RING_SIZE 256u
#endif

_Static_assert(RIG_RING_SIZE >= 2u && RIG_RING_SIZE <= 256u && (RIG_RING_SIZE & (RIG_RING_SIZE - 1u)) == 0u,
               "RIG_RING_SIZE must be a power of two from 2 to 256 (8-bit indices)");

typedef struct {
    _Atomic uint8_t head;      /* written by the producer only */
    _Atomic uint8_t tail;      /* written by the consumer only */
    _Atomic uint32_t overruns; /* written by the producer only */
    uint8_t data[RIG_RING_SIZE];
} rig_ring;

/* Interrupt side: queue one byte, or count an overrun. */
static inline void rig_ring_push(rig_ring *ring, uint8_t byte)
{
    uint8_t head = atomic_load_explicit(&ring->head, memory_order_relaxed);
    uint8_t tail = atomic_load_explicit(&ring->tail, memory_order_acquire);
    if ((uint8_t)(head - tail) >= (uint8_t)(RIG_RING_SIZE - 1u)) {
        atomic_store_explicit(&ring->overruns, atomic_load_explicit(&ring->overruns, memory_order_relaxed) + 1u,
                              memory_order_relaxed);
        return;
    }
    ring->data[head & (RIG_RING_SIZE - 1u)] = byte;
    atomic_store_explicit(&ring->head, (uint8_t)(head + 1u), memory_order_release);
}

/* Main-loop side: take the next byte; false if the queue is empty. */
static inline bool rig_ring_pop(rig_ring *ring, uint8_t *byte)
{
    uint8_t tail = atomic_load_explicit(&ring->tail, memory_order_relaxed);
    if (tail == atomic_load_explicit(&ring->head, memory_order_acquire)) {
        return false;
    }
    *byte = ring->data[tail & (RIG_RING_SIZE - 1u)];
    atomic_store_explicit(&ring->tail, (uint8_t)(tail + 1u), memory_order_release);
    return true;
}

/* Interrupt side: true if a push now would overrun (a handler that leaves the byte in
   the hardware instead, until the main loop has made room). */
static inline bool rig_ring_full(rig_ring *ring)
{
    uint8_t head = atomic_load_explicit(&ring->head, memory_order_relaxed);
    uint8_t tail = atomic_load_explicit(&ring->tail, memory_order_acquire);
    return (uint8_t)(head - tail) >= (uint8_t)(RIG_RING_SIZE - 1u);
}

/* Either side: true if no byte is queued (a main loop deciding whether to sleep). */
static inline bool rig_ring_empty(rig_ring *ring)
{
    return atomic_load_explicit(&ring->tail, memory_order_relaxed)
           == atomic_load_explicit(&ring->head, memory_order_acquire);
}

static inline uint32_t rig_ring_overruns(rig_ring *ring)
{
    return atomic_load_explicit(&ring->overruns, memory_order_relaxed);
}

#endif
