#include "failsafe.h"

#include <math.h>

void failsafe_init(failsafe *s)
{
    s->armed = 0;
    s->faults = 0;
}

int failsafe_arm(failsafe *s, int requested)
{
    if (!requested) {
        s->armed = 0;
        return 0;
    }
    if (s->armed) {
        return 0;
    }
    s->armed = 1;
    s->faults = 0;
    return 1;
}

int failsafe_check(failsafe *s, uint32_t faults)
{
    s->faults |= faults & FW_STATUS_FAULTS;
    return s->armed && s->faults == 0;
}

int failsafe_all_finite(const double *v, int n)
{
    for (int i = 0; i < n; ++i) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}
