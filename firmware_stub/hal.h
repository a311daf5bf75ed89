/*
 * The hardware abstraction: where a tick's inputs come from and where its outputs go.
 * Two implementations: `hal_sim` (frames on stdin and stdout, for processor-in-the-loop runs)
 * and `hal_ardrone2` (the drone's navigation board, motor board and GPIO).
 */
#ifndef HAL_H
#define HAL_H

#include <stdint.h>

#define FW_N_MEASUREMENT 8    /* z, phi, theta, psi, dz, dphi, dtheta, dpsi */
#define FW_N_REFERENCE 12     /* the same, then ddz, ddphi, ddtheta, ddpsi */

typedef struct {
    double y[FW_N_MEASUREMENT];
    double ref[FW_N_REFERENCE];
    int arm;            /* the operator asks for the motors to run */
    int ready;          /* y holds a measurement (the estimator has calibrated) */
    double nav_age;     /* s since the last valid sensor sample */
} hal_inputs;

typedef struct {
    uint32_t tick;
    uint32_t status;    /* controller status (low 16 bits) and FW_STATUS_* bits */
    uint32_t overruns;
    double u[4];        /* U1..U4 as the controller computed them (0 when it did not run) */
    uint16_t pwm[4];    /* what the motors were sent */
} hal_outputs;

typedef struct hal {
    const char *name;
    int paced;          /* 1: the loop sleeps to its deadlines; 0: reading the inputs paces it */
    int (*open)(struct hal *h);
    int (*read)(struct hal *h, hal_inputs *in);            /* 1 ok, 0 end of input, -1 error */
    int (*write)(struct hal *h, const hal_outputs *out);   /* 0 ok, -1 error */
    void (*close)(struct hal *h);
} hal;

extern hal hal_sim;
extern hal hal_ardrone2;

#endif /* HAL_H */
