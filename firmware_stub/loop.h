/*
 * A fixed-rate loop on absolute deadlines, in the spirit of Embedded Coder's example main: tick
 * k is due at start + k * period, whatever the time the ticks before it took. A tick that ends
 * after the next deadline is an overrun: it is counted and the schedule restarts from now
 * rather than bursting to catch up.
 */
#ifndef LOOP_H
#define LOOP_H

#include <stdint.h>
#include <time.h>

typedef struct {
    long period_ns;
    struct timespec next;   /* CLOCK_MONOTONIC deadline of the next tick */
    uint32_t overruns;
    uint64_t ticks;
} fw_loop;

void loop_start(fw_loop *l, long period_ns);

/* Called at the end of a tick: sleeps until the next deadline (clock_nanosleep, TIMER_ABSTIME),
 * or counts an overrun if it has passed. */
void loop_wait(fw_loop *l);

/* Seconds of CLOCK_MONOTONIC. */
double loop_now(void);

#endif /* LOOP_H */
