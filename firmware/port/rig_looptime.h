/*
 * The worst main-loop pass (Diagnostics' worst_loop_us and worst_loop_cycles): a board
 * marks the start of the work of each pass (after it woke) and its end (before it
 * sleeps or loops), in its own clock's cycles; the longest difference is kept. Main
 * loop only.
 */
#ifndef RIG_LOOPTIME_H
#define RIG_LOOPTIME_H

#include <stdint.h>

typedef struct {
    uint64_t started_cycles;
    uint32_t worst_cycles;
} rig_looptime;

static inline void rig_looptime_begin(rig_looptime *t, uint64_t now_cycles)
{
    t->started_cycles = now_cycles;
}

static inline void rig_looptime_end(rig_looptime *t, uint64_t now_cycles)
{
    uint64_t took = now_cycles - t->started_cycles;
    if (took > t->worst_cycles) {
        t->worst_cycles = took > 0xFFFFFFFFu ? 0xFFFFFFFFu : (uint32_t)took;
    }
}

#endif
