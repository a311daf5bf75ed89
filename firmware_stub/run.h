/*
 * The firmware's loop over ticks: read the HAL; arm, disarm or land; check (failsafe); step
 * the controller; mix U1..U4 to the paper's rotors and map them to the board's motors; write.
 * And the props-off motor test. No OS calls: time through loop.h, I/O through the HAL.
 */
#ifndef RUN_H
#define RUN_H

#include <stdint.h>
#include <stdio.h>

#include "hal.h"
#include "mixer.h"

typedef struct {
    uint64_t max_ticks;   /* 0: run until stopped */
    double alt;           /* m, the altitude the flight sequence climbs to */
    const char *log_path; /* one CSV line per tick into this file, or NULL; opened (and
                             truncated) only once the HAL holds the lock */
} fw_options;

/* The mixer's parameters: the [motors] curve and PWM cap, the vehicle's rotor range. */
mixer_params fw_motor_params(void);

/* The flight loop; returns the process's exit status (0, 1 device error, 2 lock held). */
int fw_run(hal *h, const hal_devices *d, const fw_options *o);

/* Props-off motor test: after the init, board motors 1, 2, 3, 4 in turn at FW_MOTOR_TEST_PWM
 * for FW_MOTOR_TEST_TICKS ticks each, then 0. Returns the exit status. */
int fw_motor_test(hal *h, const hal_devices *d);

#endif /* RUN_H */
