/*
 * When the motors may turn. They start only after an explicit arm, and stop, latched until the
 * vehicle is disarmed and armed again, on any fault: navdata stale for FW_STALE_TICKS control
 * ticks (silence, garbage, bad checksums or a frozen sequence number all end there), the
 * cut-out line, a tilt beyond FW_MAX_TILT_RAD, a non-finite measurement, reference or command,
 * or a controller that reports one. Counted in control ticks; no OS calls.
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
#define FW_STATUS_CUTOUT         (1u << 21)   /* GPIO 176: the motor board cut the motors */
#define FW_STATUS_TILT           (1u << 22)   /* tilted beyond the limits: on its side */
#define FW_STATUS_CALIBRATING    (1u << 23)   /* no measurement yet: biases being averaged */
#define FW_STATUS_LANDING        (1u << 24)   /* the flight sequence is ramping down */
#define FW_STATUS_FAULTS (FW_STATUS_STALE_NAVDATA | FW_STATUS_NONFINITE | FW_STATUS_CONTROLLER \
                          | FW_STATUS_CUTOUT | FW_STATUS_TILT)

typedef struct {
    int armed;
    uint32_t faults;    /* latched FW_STATUS_* fault bits */
} failsafe;

void failsafe_init(failsafe *s);

/* Arm. Returns 1 if the vehicle was disarmed (old faults are cleared, and the controller must
 * be re-initialized), 0 if it already was armed (a repeated arm clears nothing). */
int failsafe_arm(failsafe *s);

void failsafe_disarm(failsafe *s);

/* Level-triggered arming, for the simulation HAL: a request while disarmed arms, no request
 * disarms. Returns what failsafe_arm returns. */
int failsafe_request(failsafe *s, int requested);

/* Latch the fault bits in `faults`; returns 1 if the motors may turn this tick. */
int failsafe_check(failsafe *s, uint32_t faults);

/* The fault bits of a tick's sensor state: stale navdata after FW_STALE_TICKS ticks without a
 * fresh frame; a tilt estimate beyond FW_MAX_TILT_RAD, or FW_ACC_TILT_FRAMES frames in a row of
 * an accelerometer far from body z. */
uint32_t failsafe_sensor_faults(unsigned stale_ticks, double phi, double theta,
                                unsigned acc_tilt_frames);

/* 1 if every value is finite. */
int failsafe_all_finite(const double *v, int n);

#endif /* FAILSAFE_H */
