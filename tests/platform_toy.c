/*
 * The toy target's platform (tests/test_registry.py): the smallest layer under the HAL that a
 * firmware links with. No board, no signal, no OS clock: a simulated clock that only sleeping
 * moves (a sleep returns at once, at its deadline), and the simulation HAL's frames on stdin and
 * stdout as the one HAL it offers. So the loop's timing and the HAL choice are this file's, and
 * nothing of the drone's HAL is linked.
 */
#include "hal.h"
#include "platform.h"

static plat_ns toy_clock = 0;

plat_ns plat_now(void)
{
    return toy_clock;
}

void plat_sleep_until(plat_ns deadline)
{
    if (deadline > toy_clock) {
        toy_clock = deadline;
    }
}

void plat_catch_stop_signals(void)
{
}

int plat_stop_requested(void)
{
    return 0;
}

const char *plat_error(void)
{
    return "the toy platform has no devices";
}

hal *const plat_hals[] = {&hal_sim, NULL};
