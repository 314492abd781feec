/*
 * The worst main-loop pass (Diagnostics' worst_loop_us and worst_loop_cycles): a board
 * marks the start of the work of each pass (after it woke) and its end (before it
 * sleeps or loops), in its own clock's cycles; the longest difference is kept, and the
 * longest of the passes marked as running a balance-loop tick (Diagnostics'
 * worst_tick_us and worst_tick_cycles). Main loop only.
 */
#ifndef RIG_LOOPTIME_H
#define RIG_LOOPTIME_H

#include <stdbool.h>
#include <stdint.h>

typedef struct {
    uint64_t started_cycles;
    uint32_t worst_cycles;
    uint32_t worst_tick_cycles; /* the longest pass that ran a balance-loop tick */
    bool ticked;                /* this pass ran one (rig_looptime_ticked) */
} rig_looptime;

static inline void rig_looptime_begin(rig_looptime *t, uint64_t now_cycles)
{
    t->started_cycles = now_cycles;
    t->ticked = false;
}

static inline void rig_looptime_ticked(rig_looptime *t)
{
    t->ticked = true;
}

static inline void rig_looptime_end(rig_looptime *t, uint64_t now_cycles)
{
    uint64_t took = now_cycles - t->started_cycles;
    uint32_t cycles = took > 0xFFFFFFFFu ? 0xFFFFFFFFu : (uint32_t)took;
    if (cycles > t->worst_cycles) {
        t->worst_cycles = cycles;
    }
    if (t->ticked && cycles > t->worst_tick_cycles) {
        t->worst_tick_cycles = cycles;
    }
}

#endif
