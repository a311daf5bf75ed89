/*
 * From raw navboard samples to the measurement the controller expects, in the controller's
 * frame (airframe.h: x forward, y left, z up; +phi right wing down, +theta nose down, +psi
 * nose left): altitude, roll, pitch, yaw and their Euler-angle rates (eq. 14 of the paper).
 *
 * Roll and pitch: a complementary filter, the gyro integrated and pulled toward the gravity
 * direction the accelerometer sees. Yaw: the gyro integrated (the magnetometer is not fused; yaw
 * drifts with the gyro bias left after calibration). Altitude: an observer driven by the
 * vertical acceleration and corrected by the sonar whenever a new echo arrives that reads between
 * 0 m (880 counts) and 2.2 m and lies within FW_SONAR_GATE_M of the estimate (the innovation
 * gate); sonar_age counts the frames since the last such echo.
 * No OS calls.
 */
#ifndef ESTIMATOR_H
#define ESTIMATOR_H

#include "navdata.h"

typedef struct {
    float phi, theta, psi;      /* rad */
    float dphi, dtheta, dpsi;   /* rad/s, Euler-angle rates */
    float z, dz;                /* m, m/s */
    float gyro_bias[3];         /* raw units */
    float acc_bias[3];          /* raw units; z holds the reading of 1 g */
    unsigned calibrated;        /* samples averaged so far */
    unsigned acc_tilt_frames;   /* consecutive frames whose specific force is more than
                                   FW_ACC_TILT_RAD from body z (a quadrotor's accelerometer
                                   points along its thrust in any steady flight) */
    float sonar_m;              /* the newest accepted sonar height, m */
    int sonar_valid;            /* 1 when sonar_m holds one, else 0 */
    unsigned sonar_age;         /* navboard frame periods since the last accepted echo */
    unsigned sonar_gated;       /* echoes rejected by the innovation gate, in total */
    float echo_m;               /* the newest echo in range, accepted by the gate or not, m */
    uint64_t echo_age;          /* frames since it came */
} estimator;

void estimator_init(estimator *e);

/* Feed one navboard frame taken dt seconds after the previous one. Until
 * FW_CALIBRATION_SAMPLES frames have been averaged (at rest) it only calibrates and returns 0;
 * then it returns 1. */
int estimator_update(estimator *e, const nav_frame *f, float dt);

/* On the ground, before a take-off: the altitude restarts from the newest echo in range (if
 * one came in the last FW_SONAR_LOST_FRAMES frames) at rest, whatever the gate made of it, so
 * that an estimate left wrong by an earlier flight cannot hold the gate shut. */
void estimator_reseed_altitude(estimator *e);

/* Body rates (rad/s) and specific force (m/s^2) of a frame in the controller's frame, with the
 * biases removed. */
void estimator_body(const estimator *e, const nav_frame *f, float rates[3], float acc[3]);

#endif /* ESTIMATOR_H */
