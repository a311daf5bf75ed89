/*
 * A fixed-rate loop on absolute deadlines, in the spirit of Embedded Coder's example main: tick
 * k is due at start + k * period, whatever the time the ticks before it took. A tick that ends
 * after the next deadline is an overrun: it is counted and the schedule restarts from now
 * rather than bursting to catch up. Time comes from the platform (plat_now, plat_sleep_until).
 */
#ifndef LOOP_H
#define LOOP_H

#include <stdint.h>

#include "platform.h"

typedef struct {
    plat_ns period;
    plat_ns next;        /* deadline of the next tick */
    uint32_t overruns;
    uint64_t ticks;
} fw_loop;

void loop_start(fw_loop *l, plat_ns period);

/* Called at the end of a tick: sleeps until the next deadline, or counts an overrun if it has
 * passed. */
void loop_wait(fw_loop *l);

/* Seconds on the platform's monotonic clock. */
double loop_now(void);

#endif /* LOOP_H */
