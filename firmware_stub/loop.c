#define _POSIX_C_SOURCE 200809L
#include "loop.h"

#include <errno.h>

#define NS 1000000000L

static void add_ns(struct timespec *t, long ns)
{
    t->tv_nsec += ns;
    while (t->tv_nsec >= NS) {
        t->tv_nsec -= NS;
        t->tv_sec += 1;
    }
}

static int before(const struct timespec *a, const struct timespec *b)
{
    return a->tv_sec < b->tv_sec || (a->tv_sec == b->tv_sec && a->tv_nsec < b->tv_nsec);
}

void loop_start(fw_loop *l, long period_ns)
{
    l->period_ns = period_ns;
    l->overruns = 0;
    l->ticks = 0;
    clock_gettime(CLOCK_MONOTONIC, &l->next);
    add_ns(&l->next, period_ns);
}

void loop_wait(fw_loop *l)
{
    struct timespec now;
    l->ticks++;
    clock_gettime(CLOCK_MONOTONIC, &now);
    if (!before(&now, &l->next)) {
        l->overruns++;
        l->next = now;
        add_ns(&l->next, l->period_ns);
        return;
    }
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &l->next, NULL) == EINTR) {
    }
    add_ns(&l->next, l->period_ns);
}

double loop_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}
