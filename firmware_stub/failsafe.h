/*
 * When the motors may turn. They start only after an explicit arm request, and stop (latched
 * until the next disarm and arm) on stale navdata, a non-finite measurement or command, or a
 * controller that reports a fault.
 */
#ifndef FAILSAFE_H
#define FAILSAFE_H

#include <stdint.h>

/* Bits of the firmware status word; the low 16 bits carry the controller's own status. */
#define FW_STATUS_ARMED          (1u << 16)
#define FW_STATUS_STALE_NAVDATA  (1u << 17)
#define FW_STATUS_NONFINITE      (1u << 18)
#define FW_STATUS_CONTROLLER     (1u << 19)   /* the step returned <NAME>_STATUS_NONFINITE */
#define FW_STATUS_SATURATED      (1u << 20)
#define FW_STATUS_FAULTS (FW_STATUS_STALE_NAVDATA | FW_STATUS_NONFINITE | FW_STATUS_CONTROLLER)

typedef struct {
    int armed;
    uint32_t faults;    /* latched FW_STATUS_* fault bits */
} failsafe;

void failsafe_init(failsafe *s);

/* Arming: a request while disarmed arms (and clears old faults); no request disarms. Returns 1
 * on the tick the vehicle becomes armed, when the controller must be re-initialized. */
int failsafe_arm(failsafe *s, int requested);

/* Latch the fault bits in `faults`; returns 1 if the motors may turn this tick. */
int failsafe_check(failsafe *s, uint32_t faults);

/* 1 if every value is finite. */
int failsafe_all_finite(const double *v, int n);

#endif /* FAILSAFE_H */
