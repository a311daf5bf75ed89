/*
 * The hardware abstraction: where a tick's inputs come from and where its outputs go.
 * Two implementations: `hal_sim` (frames on stdin and stdout, for processor-in-the-loop runs)
 * and `hal_ardrone2` (the drone's navigation board, motor board and GPIO, through the
 * platform layer of platform.h). Which of them a build offers is the platform's choice
 * (`plat_hals`).
 */
#ifndef HAL_H
#define HAL_H

#include <stdint.h>

#include "sequence.h"

#define FW_N_MEASUREMENT 8    /* z, phi, theta, psi, dz, dphi, dtheta, dpsi */
#define FW_N_REFERENCE 12     /* the same, then ddz, ddphi, ddtheta, ddpsi */

typedef struct {
    double y[FW_N_MEASUREMENT];   /* in the controller's frame (airframe.h) */
    double ref[FW_N_REFERENCE];   /* has_reference: the reference to fly */
    int has_reference;  /* 1: ref and arm come with the inputs (sim); 0: the flight sequence
                           makes the reference from the operator's commands (drone) */
    int arm;            /* has_reference: the arming level */
    op_commands ops;    /* !has_reference: the operator's commands of this tick */
    int ready;          /* y holds a measurement (the estimator has calibrated) */
    unsigned stale_ticks;   /* control ticks since the last fresh sensor frame */
    unsigned acc_tilt_frames;   /* frames in a row with the accelerometer far from body z */
    uint32_t faults;    /* FW_STATUS_* faults the HAL saw itself (the cut-out line) */
    int sonar_valid;    /* sonar_m holds a height */
    double sonar_m;     /* the newest accepted sonar height, m */
    unsigned sonar_age; /* navboard frame periods since the last accepted echo */
} hal_inputs;

typedef struct {
    uint32_t tick;
    uint32_t status;    /* controller status (low 16 bits) and FW_STATUS_* bits */
    uint32_t overruns;
    double u[4];        /* U1..U4 as the controller computed them (0 when it did not run) */
    uint16_t pwm[4];    /* what the motors were sent, in the board's numbering 1..4 */
} hal_outputs;

typedef struct {
    const char *motors, *navboard, *gpio, *lock;
} hal_devices;

#define HAL_OK 0
#define HAL_DEVICE_ERROR (-1)   /* exit 1 */
#define HAL_BUSY (-2)           /* another instance holds the lock: exit 2 */
#define HAL_STOPPED (-3)        /* a stop signal came during the start-up: exit 0 */

typedef struct hal {
    const char *name;
    int paced;          /* 1: the loop sleeps to its deadlines; 0: reading the inputs paces it */
    int (*open)(struct hal *h, const hal_devices *d);      /* HAL_OK or HAL_* < 0 */
    int (*read)(struct hal *h, hal_inputs *in);            /* 1 ok, 0 end of input, -1 error */
    int (*write)(struct hal *h, const hal_outputs *out);   /* 0 ok, -1 error */
    void (*close)(struct hal *h);                          /* motors to 0 first */
    /* A fresh arm: re-enable what a fault cut. Returns the HAL's fault bits as they are now
     * (replacing those of this tick's read), or -1 on a device error. */
    int (*armed)(struct hal *h, uint32_t *faults);
} hal;

extern hal hal_sim;
extern hal hal_ardrone2;

/* The HALs this build offers, the default first, NULL-terminated. Defined by the platform file
 * the target names (like the Crazyflie's platform configurations name their sensor drivers):
 * platform_linux.c offers the drone's boards and the simulation frames; a platform that reaches
 * no boards offers only the frames, and the link then takes no code of the drone's HAL. */
extern hal *const plat_hals[];

#endif /* HAL_H */
