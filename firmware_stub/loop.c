#include "loop.h"

void loop_start(fw_loop *l, plat_ns period)
{
    l->period = period;
    l->overruns = 0;
    l->ticks = 0;
    l->next = plat_now() + period;
}

void loop_wait(fw_loop *l)
{
    plat_ns now = plat_now();
    l->ticks++;
    if (now >= l->next) {
        l->overruns++;
        l->next = now + l->period;
        return;
    }
    plat_sleep_until(l->next);
    l->next += l->period;
}

double loop_now(void)
{
    return (double)plat_now() / (double)PLAT_NS_PER_S;
}
