/*
 * The firmware: the generated controller in a fixed-rate loop, between a HAL and the motors.
 *
 *   firmware [--hal sim|ardrone2] [--ticks N]   run the loop (default: the drone, forever)
 *   firmware --bench N [--no-step]              N controller steps on fixed inputs, no I/O
 *   firmware --loop-test N [--work-us U]        N ticks of the bare loop, U us of work each
 *
 * Each tick: read the inputs; arm or disarm; check them (failsafe); step the controller while
 * armed; mix U1..U4 to motor commands, or zeros when the motors must not turn; write.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "controller.h"
#include "failsafe.h"
#include "fw_config.h"
#include "hal.h"
#include "loop.h"
#include "mixer.h"

typedef CTRL(real) real;

static mixer_params motor_params(void)
{
    mixer_params p = {0.0f, 0.0f, (float)FW_THRUST_K2, (float)FW_THRUST_K1, FW_PWM_MIN,
                      FW_PWM_MAX};
    p.f_min = mixer_thrust(&p, p.pwm_min);
    p.f_max = mixer_thrust(&p, p.pwm_max);
    return p;
}

static void load_inputs(const hal_inputs *in, CTRL(measurement) *y, CTRL(reference) *r)
{
    const double *m = in->y, *d = in->ref;
    y->z = (real)m[0]; y->phi = (real)m[1]; y->theta = (real)m[2]; y->psi = (real)m[3];
    y->dz = (real)m[4]; y->dphi = (real)m[5]; y->dtheta = (real)m[6]; y->dpsi = (real)m[7];
    r->z = (real)d[0]; r->phi = (real)d[1]; r->theta = (real)d[2]; r->psi = (real)d[3];
    r->dz = (real)d[4]; r->dphi = (real)d[5]; r->dtheta = (real)d[6]; r->dpsi = (real)d[7];
    r->ddz = (real)d[8]; r->ddphi = (real)d[9]; r->ddtheta = (real)d[10]; r->ddpsi = (real)d[11];
}

static int run(hal *h, uint64_t max_ticks)
{
    CTRL(state) state;
    CTRL(measurement) y;
    CTRL(reference) ref;
    CTRL(command) u;
    failsafe fs;
    fw_loop loop;
    const mixer_params mp = motor_params();
    int rc = 0;

    if (h->open(h) < 0) {
        return 1;
    }
    CTRL(initialize)(&state);
    failsafe_init(&fs);
    loop_start(&loop, (long)((double)CTRL_CONST(SAMPLE_TIME) * 1e9 + 0.5));
    for (uint32_t tick = 0; max_ticks == 0 || tick < max_ticks; ++tick) {
        hal_inputs in;
        hal_outputs out;
        uint32_t faults = 0;
        memset(&in, 0, sizeof in);
        memset(&out, 0, sizeof out);
        rc = h->read(h, &in);
        if (rc <= 0) {
            break;
        }
        out.tick = tick;
        if (failsafe_arm(&fs, in.arm)) {
            CTRL(initialize)(&state);   /* every flight starts from the initial estimates */
        }
        if (in.nav_age > FW_STALE_NAVDATA_S) {
            faults |= FW_STATUS_STALE_NAVDATA;
        }
        if (!failsafe_all_finite(in.y, FW_N_MEASUREMENT)
            || !failsafe_all_finite(in.ref, FW_N_REFERENCE)) {
            faults |= FW_STATUS_NONFINITE;
        }
        if (fs.armed && in.ready && faults == 0 && fs.faults == 0) {
            load_inputs(&in, &y, &ref);
            uint32_t status = CTRL(step)(&state, &y, &ref, &u);
            out.status |= status & 0xFFFFu;
            /* the controller held its command on a non-finite value: a fault; its other bits
             * (tilt floor, saturation) report a guard that acted and keep the motors running */
            if (status & CTRL_CONST(STATUS_NONFINITE)) {
                faults |= FW_STATUS_CONTROLLER;
            }
            out.u[0] = (double)u.U1; out.u[1] = (double)u.U2;
            out.u[2] = (double)u.U3; out.u[3] = (double)u.U4;
            if (!failsafe_all_finite(out.u, 4)) {
                faults |= FW_STATUS_NONFINITE;
            }
        }
        if (failsafe_check(&fs, faults) && in.ready) {
            float U[4] = {(float)out.u[0], (float)out.u[1], (float)out.u[2], (float)out.u[3]};
            float F[4];
            if (mixer_forces(&mp, U, F) != 0) {
                out.status |= FW_STATUS_SATURATED;
            }
            for (int i = 0; i < 4; ++i) {
                out.pwm[i] = mixer_pwm(&mp, F[i]);
            }
        }
        out.status |= fs.faults | (fs.armed ? FW_STATUS_ARMED : 0u);
        out.overruns = loop.overruns;
        if (h->write(h, &out) < 0) {
            rc = -1;
            break;
        }
        if (h->paced) {
            loop_wait(&loop);
        }
    }
    h->close(h);
    return rc < 0 ? 1 : 0;
}

/* Controller steps on fixed inputs, for counting instructions per step: the measurement moves a
 * little each step so that no step is the same as the one before. With `with_step` 0 the same
 * loop runs without the step, so that the difference of two counts is the step's alone. */
static int bench(long steps, int with_step)
{
    CTRL(state) state;
    CTRL(measurement) y;
    CTRL(reference) ref;
    CTRL(command) u;
    hal_inputs in;
    double sum = 0.0;
    memset(&in, 0, sizeof in);
    in.ref[0] = 1.0; in.ref[1] = 0.1; in.ref[2] = 0.1; in.ref[3] = 0.1;
    CTRL(initialize)(&state);
    for (long k = 0; k < steps; ++k) {
        in.y[0] = 0.001 * (double)(k % 97);
        in.y[1] = 0.0005 * (double)(k % 89);
        load_inputs(&in, &y, &ref);
        if (with_step) {
            (void)CTRL(step)(&state, &y, &ref, &u);
        } else {
            u.U1 = y.z; u.U2 = y.phi; u.U3 = ref.theta; u.U4 = ref.psi;
        }
        sum += (double)u.U1 + (double)u.U2 + (double)u.U3 + (double)u.U4;
    }
    printf("bench %ld steps, checksum %.17g\n", steps, sum);
    return 0;
}

static int loop_test(long ticks, long work_us)
{
    fw_loop loop;
    double t0 = loop_now();
    loop_start(&loop, (long)((double)CTRL_CONST(SAMPLE_TIME) * 1e9 + 0.5));
    for (long k = 0; k < ticks; ++k) {
        double until = loop_now() + 1e-6 * (double)work_us;
        while (loop_now() < until) {   /* the tick's work */
        }
        loop_wait(&loop);
    }
    printf("loop %ld ticks, period %.9f s, elapsed %.6f s, overruns %u\n", ticks,
           (double)CTRL_CONST(SAMPLE_TIME), loop_now() - t0, (unsigned)loop.overruns);
    return 0;
}

static void usage(const char *argv0)
{
    fprintf(stderr, "usage: %s [--hal sim|ardrone2] [--ticks N] | --bench N [--no-step] | "
            "--loop-test N [--work-us U]\n", argv0);
}

int main(int argc, char **argv)
{
    hal *h = &hal_ardrone2;
    long ticks = 0, bench_steps = -1, loop_ticks = -1, work_us = 0;
    int with_step = 1;
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(a, "--no-step") == 0) {
            with_step = 0;
            continue;
        }
        if (strcmp(a, "--hal") == 0 && v) {
            h = strcmp(v, "sim") == 0 ? &hal_sim : strcmp(v, "ardrone2") == 0 ? &hal_ardrone2 : NULL;
        } else if (strcmp(a, "--ticks") == 0 && v) {
            ticks = atol(v);
        } else if (strcmp(a, "--bench") == 0 && v) {
            bench_steps = atol(v);
        } else if (strcmp(a, "--loop-test") == 0 && v) {
            loop_ticks = atol(v);
        } else if (strcmp(a, "--work-us") == 0 && v) {
            work_us = atol(v);
        } else {
            usage(argv[0]);
            return 2;
        }
        ++i;
        if (h == NULL) {
            usage(argv[0]);
            return 2;
        }
    }
    if (bench_steps >= 0) {
        return bench(bench_steps, with_step);
    }
    if (loop_ticks >= 0) {
        return loop_test(loop_ticks, work_us);
    }
    return run(h, (uint64_t)(ticks > 0 ? ticks : 0));
}
