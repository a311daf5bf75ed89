#include "run.h"

#include <stdbool.h>
#include <string.h>

#include "airframe.h"
#include "controller.h"
#include "failsafe.h"
#include "fw_config.h"
#include "loop.h"
#include "mixer.h"
#include "platform.h"
#include "sequence.h"

/* The thrust curve and the PWM cap come from the configuration's [motors] table, the rotor
 * range from vehicle.thrust_min/thrust_max (which the configuration checks against the curve
 * at pwm_max; without thrust_max, the curve at the PWM limits). */
#if !defined(FW_THRUST_K2) || !defined(FW_THRUST_K1) || !defined(FW_PWM_MAX)
#error "build with -DFW_THRUST_K2=... -DFW_THRUST_K1=... -DFW_PWM_MAX=... (asmcgen build passes the configuration's [motors] table)"
#endif
#if !defined(FW_THRUST_MIN) || !defined(FW_THRUST_MAX)
#error "build with -DFW_THRUST_MIN=... -DFW_THRUST_MAX=... (asmcgen build passes the vehicle's rotor range)"
#endif

typedef CTRL(real) real;

mixer_params fw_motor_params(void)
{
    /* the mixer's attitude priority keeps every rotor in [thrust_min, thrust_max] */
    mixer_params p = {(float)FW_THRUST_MIN, (float)FW_THRUST_MAX, (float)FW_THRUST_K2,
                      (float)FW_THRUST_K1, FW_PWM_MIN, FW_PWM_MAX};
    return p;
}

static void load_inputs(const double *m, const double *d, CTRL(measurement) *y,
                        CTRL(reference) *r)
{
    y->z = (real)m[0]; y->phi = (real)m[1]; y->theta = (real)m[2]; y->psi = (real)m[3];
    y->dz = (real)m[4]; y->dphi = (real)m[5]; y->dtheta = (real)m[6]; y->dpsi = (real)m[7];
    r->z = (real)d[0]; r->phi = (real)d[1]; r->theta = (real)d[2]; r->psi = (real)d[3];
    r->dz = (real)d[4]; r->dphi = (real)d[5]; r->dtheta = (real)d[6]; r->dpsi = (real)d[7];
    r->ddz = (real)d[8]; r->ddphi = (real)d[9]; r->ddtheta = (real)d[10]; r->ddpsi = (real)d[11];
}

static int open_status(int rc)
{
    return rc == HAL_BUSY ? 2 : rc == HAL_STOPPED ? 0 : 1;
}

static plat_ns period(void)
{
    return (plat_ns)((double)CTRL_CONST(SAMPLE_TIME) * (double)PLAT_NS_PER_S + 0.5);
}

/* The operator's commands of a tick, in order. Returns 1 if the controller must be
 * re-initialized (a fresh arm). */
static int apply_commands(const op_commands *ops, failsafe *fs, flight *fl)
{
    int fresh = 0;
    for (int i = 0; i < ops->count; ++i) {
        switch (ops->commands[i]) {
        case OP_ARM:
            /* the flight is idle: every way of disarming leaves it so (d, l before the
             * take-off, the end of a landing, no altitude on the ground) */
            if (failsafe_arm(fs)) {
                fresh = 1;
                fprintf(stderr, "asmc-firmware: armed\n");
            }
            break;
        case OP_DISARM:
            if (fs->armed) {
                fprintf(stderr, "asmc-firmware: disarmed\n");
            }
            failsafe_disarm(fs);
            flight_reset(fl);
            break;
        default:   /* OP_LAND */
            if (fl->phase == FLIGHT_CLIMB || fl->phase == FLIGHT_HOLD) {
                flight_land(fl);
                fprintf(stderr, "asmc-firmware: landing\n");
            } else if (fl->phase == FLIGHT_IDLE && fs->armed) {
                /* not flying yet: nothing to land (a landing under way goes on) */
                failsafe_disarm(fs);
                fprintf(stderr, "asmc-firmware: disarmed (land before take-off)\n");
            }
            break;
        }
    }
    return fresh;
}

static void log_tick(FILE *log, const hal_inputs *in, const hal_outputs *out, int armed)
{
    fprintf(log, "%u,%d,0x%08x", (unsigned)out->tick, armed, (unsigned)out->status);
    for (int i = 0; i < FW_N_MEASUREMENT; ++i) {
        fprintf(log, ",%.9g", in->y[i]);
    }
    for (int i = 0; i < 4; ++i) {
        fprintf(log, ",%.9g", out->u[i]);
    }
    for (int i = 0; i < 4; ++i) {
        fprintf(log, ",%u", (unsigned)out->pwm[i]);
    }
    fputc('\n', log);
}

int fw_run(hal *h, const hal_devices *d, const fw_options *o)
{
    CTRL(state) state;
    CTRL(measurement) y;
    CTRL(reference) ref;
    CTRL(command) u;
    failsafe fs;
    flight fl;
    fw_loop loop;
    const mixer_params mp = fw_motor_params();
    int rc = HAL_OK, status = 0;

    plat_catch_stop_signals();
    if ((rc = h->open(h, d)) != HAL_OK) {
        h->close(h);
        return open_status(rc);
    }
    FILE *log = NULL;   /* opened after the lock: a refused second instance truncates nothing */
    if (o->log_path && (log = fopen(o->log_path, "w")) == NULL) {
        fprintf(stderr, "asmc-firmware: --log %s: cannot open it: %s\n", o->log_path,
                plat_error());
        h->close(h);
        return 2;
    }
    CTRL(initialize)(&state);
    failsafe_init(&fs);
    flight_init(&fl, o->alt, (double)CTRL_CONST(SAMPLE_TIME));
    if (log) {
        fprintf(log, "tick,armed,status,z,phi,theta,psi,dz,dphi,dtheta,dpsi,"
                "U1,U2,U3,U4,pwm1,pwm2,pwm3,pwm4\n");
    }
    loop_start(&loop, period());
    for (uint32_t tick = 0; o->max_ticks == 0 || tick < o->max_ticks; ++tick) {
        hal_inputs in;
        hal_outputs out;
        double r[FW_N_REFERENCE];
        uint32_t faults = 0;
        bool fly = true;   /* the sim HAL: its frames say when to fly */
        memset(&in, 0, sizeof in);
        memset(&out, 0, sizeof out);
        rc = h->read(h, &in);
        if (rc <= 0 || plat_stop_requested()) {
            status = rc < 0 ? 1 : 0;
            break;
        }
        out.tick = tick;
        if (in.has_reference) {   /* the simulation HAL: reference and arming come with it */
            if (failsafe_request(&fs, in.arm)) {
                CTRL(initialize)(&state);   /* every flight starts from the initial estimates */
            }
            memcpy(r, in.ref, sizeof r);
        } else {                  /* the drone: the operator and the flight sequence */
            int fresh = apply_commands(&in.ops, &fs, &fl);
            if (fresh) {
                CTRL(initialize)(&state);
                if (h->armed(h, &in.faults) < 0) {
                    status = 1;
                    break;
                }
            }
            /* read only once ready: the take-off waits for it, and a flight follows it */
            int alt_lost = failsafe_altitude_lost(in.sonar_age, in.y[0]);
            /* the take-off waits one tick after a fresh arm: the HAL re-seeds the altitude then */
            if (fs.armed && !fresh && in.ready && fs.faults == 0 && fl.phase == FLIGHT_IDLE) {
                if (alt_lost) {   /* no trusted altitude on the ground: do not take off */
                    failsafe_disarm(&fs);
                    fprintf(stderr, "asmc-firmware: no sonar echo accepted for %u frames: "
                            "not taking off, disarmed\n", in.sonar_age);
                } else {
                    flight_start(&fl, in.y[0], in.y[3]);
                }
            } else if (alt_lost && (fl.phase == FLIGHT_CLIMB || fl.phase == FLIGHT_HOLD)) {
                flight_land(&fl);
                fprintf(stderr, "asmc-firmware: tick %u: altitude lost (%u frames without an "
                        "accepted sonar echo, estimate %.2f m): landing\n", (unsigned)tick,
                        in.sonar_age, in.y[0]);
            }
            memset(r, 0, sizeof r);
            fly = fl.phase != FLIGHT_IDLE;
            if (fly && flight_step(&fl, in.sonar_valid, in.sonar_m, r)) {
                failsafe_disarm(&fs);   /* disarmed: neither steps nor mixes below */
                fprintf(stderr, "asmc-firmware: landed, disarmed\n");
            }
            /* the estimator counts tilted frames only once calibrated: 0 until ready */
            faults |= failsafe_sensor_faults(in.stale_ticks, in.y[1], in.y[2], in.acc_tilt_frames);
        }
        faults |= in.faults;
        if (!failsafe_all_finite(in.y, FW_N_MEASUREMENT) || !failsafe_all_finite(r, FW_N_REFERENCE)) {
            faults |= FW_STATUS_NONFINITE;
        }
        if (fs.armed && in.ready && fly && faults == 0 && fs.faults == 0) {
            load_inputs(in.y, r, &y, &ref);
            uint32_t st = CTRL(step)(&state, &y, &ref, &u);
            out.status |= st & 0xFFFFu;
            /* the controller held its command on a non-finite value: a fault; its other bits
             * (tilt floor, saturation) report a guard that acted and keep the motors running */
            if (st & CTRL_CONST(STATUS_NONFINITE)) {
                faults |= FW_STATUS_CONTROLLER;
            }
            out.u[0] = (double)u.U1; out.u[1] = (double)u.U2;
            out.u[2] = (double)u.U3; out.u[3] = (double)u.U4;
            if (!failsafe_all_finite(out.u, 4)) {
                faults |= FW_STATUS_NONFINITE;
            }
        }
        uint32_t latched_before = fs.faults;
        if (failsafe_check(&fs, faults) && in.ready && fly) {
            float U[MIX_ROTORS] = {(float)out.u[0], (float)out.u[1], (float)out.u[2],
                                   (float)out.u[3]};
            float F[MIX_ROTORS];
            uint16_t rotor_pwm[MIX_ROTORS];
            if (mixer_forces(&mp, U, F) != 0) {
                out.status |= FW_STATUS_SATURATED;
            }
            for (int i = 0; i < 4; ++i) {
                rotor_pwm[i] = mixer_pwm(&mp, F[i]);   /* the paper's rotor i + 1 */
            }
            airframe_to_board(rotor_pwm, out.pwm);
        }
        if (fs.faults != latched_before && fs.armed) {
            fprintf(stderr, "asmc-firmware: tick %u: fault 0x%08x, motors stopped until d then a\n",
                    (unsigned)tick, (unsigned)fs.faults);
        }
        out.status |= fs.faults | (fs.armed ? FW_STATUS_ARMED : 0u)
                      | (in.ready ? 0u : FW_STATUS_CALIBRATING)
                      | (fl.phase == FLIGHT_LAND ? FW_STATUS_LANDING : 0u);
        /* mutation: equivalent (statement): only the sim HAL sends the count, and it is not
         * paced (its input paces it): loop_wait never runs, the count stays 0 */
        out.overruns = loop.overruns;
        if (h->write(h, &out) < 0) {
            fprintf(stderr, "asmc-firmware: writing to the motors failed\n");
            status = 1;
            break;
        }
        if (log) {
            log_tick(log, &in, &out, fs.armed);
        }
        if (h->paced) {
            loop_wait(&loop);
        }
    }
    h->close(h);
    if (log) {
        fclose(log);
    }
    return status;
}

int fw_motor_test(hal *h, const hal_devices *d)
{
    fw_loop loop;
    int rc, status = 0;
    plat_catch_stop_signals();
    if ((rc = h->open(h, d)) != HAL_OK) {
        h->close(h);
        return open_status(rc);
    }
    fprintf(stderr, "asmc-firmware: motor test, PROPELLERS OFF: board motors 1, 2, 3, 4 in turn "
            "at PWM %d for %d ticks each\n", FW_MOTOR_TEST_PWM, FW_MOTOR_TEST_TICKS);
    loop_start(&loop, period());
    for (uint32_t tick = 0; tick <= 4u * FW_MOTOR_TEST_TICKS; ++tick) {
        hal_inputs in;
        hal_outputs out;
        memset(&in, 0, sizeof in);
        memset(&out, 0, sizeof out);
        if (h->read(h, &in) < 0) {
            status = 1;
            break;
        }
        if (plat_stop_requested()) {
            break;
        }
        if (in.faults & FW_STATUS_CUTOUT) {
            fprintf(stderr, "asmc-firmware: motor test: the cut-out line tripped at tick %u\n",
                    (unsigned)tick);
            status = 1;
            break;
        }
        unsigned m = tick / FW_MOTOR_TEST_TICKS;   /* 4: the final tick, all at 0 */
        if (m < 4) {
            out.pwm[m] = FW_MOTOR_TEST_PWM;
        }   /* (no tick number: only the sim HAL sends one, and it cannot run the test) */
        if (h->write(h, &out) < 0) {
            status = 1;
            break;
        }
        loop_wait(&loop);
    }
    h->close(h);
    return status;
}
