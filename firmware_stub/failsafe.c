#include "failsafe.h"

#include <math.h>

#include "fw_config.h"

void failsafe_init(failsafe *s)
{
    s->armed = 0;
    s->faults = 0;
}

int failsafe_arm(failsafe *s)
{
    if (s->armed) {
        return 0;
    }
    s->armed = 1;
    s->faults = 0;
    return 1;
}

void failsafe_disarm(failsafe *s)
{
    s->armed = 0;
}

int failsafe_request(failsafe *s, int requested)
{
    if (!requested) {
        failsafe_disarm(s);
        return 0;
    }
    return failsafe_arm(s);
}

int failsafe_check(failsafe *s, uint32_t faults)
{
    s->faults |= faults & FW_STATUS_FAULTS;
    return s->armed && s->faults == 0;
}

uint32_t failsafe_sensor_faults(unsigned stale_ticks, double phi, double theta,
                                unsigned acc_tilt_frames)
{
    uint32_t f = 0;
    if (stale_ticks >= FW_STALE_TICKS) {
        f |= FW_STATUS_STALE_NAVDATA;
    }
    if (fabs(phi) > FW_MAX_TILT_RAD || fabs(theta) > FW_MAX_TILT_RAD
        || acc_tilt_frames >= FW_ACC_TILT_FRAMES) {
        f |= FW_STATUS_TILT;
    }
    return f;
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
