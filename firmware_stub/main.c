/*
 * asmc-firmware: the generated controller in a fixed-rate loop, between a HAL and the motors.
 * The command line (README.md, "Running it"); everything else is in run.c.
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "controller.h"
#include "fw_config.h"
#include "hal.h"
#include "loop.h"
#include "run.h"

static const char USAGE[] =
    "usage: asmc-firmware [--hal NAME] [--motors PATH] [--navboard PATH] [--gpio PATH]\n"
    "                     [--lock PATH] [--ticks N] [--alt METRES] [--log PATH]\n"
    "       asmc-firmware --motor-test [--motors PATH] [--navboard PATH] [--gpio PATH] [--lock PATH]\n"
    "       asmc-firmware --bench N [--no-step] | --loop-test N [--work-us U]\n"
    "  --hal NAME: one of this build's HALs, listed below (the platform's choice; the first is\n"
    "      the default). ardrone2: the drone's boards; operator commands on standard input:\n"
    "      a arms, d disarms, l lands (space, newline, carriage return ignored).\n"
    "      sim: one input frame per tick on stdin, one output frame on stdout (PIL)\n"
    "  --motors, --navboard, --gpio, --lock: default /dev/ttyO0, /dev/ttyO1, /dev/gpio,\n"
    "      /tmp/asmc-firmware.lock\n"
    "  --ticks N: stop after N ticks; 0 or none: run until SIGTERM, SIGINT, SIGHUP,\n"
    "             SIGQUIT or SIGPIPE\n"
    "  --alt METRES: the altitude the flight sequence climbs to after the arm (default 1.0,\n"
    "      at most 2.0: the sonar is used below 2.2 m)\n"
    "  --log PATH: one CSV line per tick (tick, armed, status, 8 measured states, U1..U4,\n"
    "      PWM of board motors 1..4)\n"
    "  --motor-test: PROPS-OFF bench tool, no arming: board motors 1, 2, 3, 4 in turn at a low\n"
    "      PWM for 1 s each, then all 0, exit\n"
    "  --bench N [--no-step]: N controller steps on fixed inputs (instruction counts)\n"
    "  --loop-test N [--work-us U]: N ticks of the bare loop with U us of work each\n";

static int bad(const char *what, const char *value)
{
    if (value) {
        fprintf(stderr, "asmc-firmware: %s: '%s' (--help for the usage)\n", what, value);
    } else {
        fprintf(stderr, "asmc-firmware: %s (--help for the usage)\n", what);
    }
    return 2;
}

/* The HAL of this build named `name`, or NULL. */
static hal *find_hal(const char *name)
{
    for (hal *const *h = plat_hals; *h != NULL; ++h) {
        if (strcmp((*h)->name, name) == 0) {
            return *h;
        }
    }
    return NULL;
}

static void print_hals(FILE *out)
{
    fputs("HALs of this build:", out);
    for (hal *const *h = plat_hals; *h != NULL; ++h) {
        fprintf(out, " %s", (*h)->name);
    }
    fputc('\n', out);
}

static int takes_value(const char *flag)
{
    static const char *const FLAGS[] = {"--hal", "--ticks", "--bench", "--loop-test", "--work-us",
                                        "--alt", "--motors", "--navboard", "--gpio", "--lock",
                                        "--log"};
    for (size_t i = 0; i < sizeof FLAGS / sizeof FLAGS[0]; ++i) {
        if (strcmp(flag, FLAGS[i]) == 0) {
            return 1;
        }
    }
    return 0;
}

static int parse_count(const char *s, long *out)
{
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (errno != 0 || end == s || *end != '\0' || v < 0) {
        return -1;
    }
    *out = v;
    return 0;
}

/* Controller steps on fixed inputs, for counting instructions per step: the measurement moves a
 * little each step so that no step is the same as the one before. With `with_step` 0 the same
 * loop runs without the step, so that the difference of two counts is the step's alone. */
static int bench(long steps, int with_step)
{
    typedef CTRL(real) real;
    CTRL(state) state;
    CTRL(measurement) y;
    CTRL(reference) ref;
    CTRL(command) u;
    double m[FW_N_MEASUREMENT] = {0}, d[FW_N_REFERENCE] = {0};
    double sum = 0.0;
    d[0] = 1.0; d[1] = 0.1; d[2] = 0.1; d[3] = 0.1;
    CTRL(initialize)(&state);
    for (long k = 0; k < steps; ++k) {
        m[0] = 0.001 * (double)(k % 97);
        m[1] = 0.0005 * (double)(k % 89);
        /* every field converted each step, as the flight loop does */
        y.z = (real)m[0]; y.phi = (real)m[1]; y.theta = (real)m[2]; y.psi = (real)m[3];
        y.dz = (real)m[4]; y.dphi = (real)m[5]; y.dtheta = (real)m[6]; y.dpsi = (real)m[7];
        ref.z = (real)d[0]; ref.phi = (real)d[1]; ref.theta = (real)d[2]; ref.psi = (real)d[3];
        ref.dz = (real)d[4]; ref.dphi = (real)d[5]; ref.dtheta = (real)d[6];
        ref.dpsi = (real)d[7]; ref.ddz = (real)d[8]; ref.ddphi = (real)d[9];
        ref.ddtheta = (real)d[10]; ref.ddpsi = (real)d[11];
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
    loop_start(&loop, (plat_ns)((double)CTRL_CONST(SAMPLE_TIME) * 1e9 + 0.5));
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

int main(int argc, char **argv)
{
    hal *h = plat_hals[0];
    hal_devices dev = {"/dev/ttyO0", "/dev/ttyO1", "/dev/gpio", "/tmp/asmc-firmware.lock"};
    fw_options opt = {0, FW_DEFAULT_ALT_M, NULL};
    long ticks = 0, bench_steps = -1, loop_ticks = -1, work_us = 0;
    int with_step = 1, motor_test = 0;
    const char *log_path = NULL;
    const char *not_for_test = NULL;   /* a flag the motor test would ignore */
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
            fputs(USAGE, stdout);
            print_hals(stdout);
            return 0;
        }
        if (strcmp(a, "--no-step") == 0) {
            with_step = 0;
            not_for_test = a;
            continue;
        }
        if (strcmp(a, "--motor-test") == 0) {
            motor_test = 1;
            continue;
        }
        if (!takes_value(a)) {
            return bad(strncmp(a, "--", 2) == 0 ? "unknown flag" : "unknown argument", a);
        }
        if (v == NULL) {
            return bad("missing value after", a);
        }
        ++i;
        if (strcmp(a, "--motors") != 0 && strcmp(a, "--navboard") != 0
            && strcmp(a, "--gpio") != 0 && strcmp(a, "--lock") != 0 && strcmp(a, "--hal") != 0) {
            not_for_test = a;
        }
        if (strcmp(a, "--hal") == 0) {
            h = find_hal(v);
            if (h == NULL) {
                return bad("bad value for --hal (not a HAL of this build; see --help)", v);
            }
        } else if (strcmp(a, "--ticks") == 0) {
            if (parse_count(v, &ticks) < 0) {
                return bad("bad value for --ticks", v);
            }
        } else if (strcmp(a, "--bench") == 0) {
            if (parse_count(v, &bench_steps) < 0) {
                return bad("bad value for --bench", v);
            }
        } else if (strcmp(a, "--loop-test") == 0) {
            if (parse_count(v, &loop_ticks) < 0) {
                return bad("bad value for --loop-test", v);
            }
        } else if (strcmp(a, "--work-us") == 0) {
            if (parse_count(v, &work_us) < 0) {
                return bad("bad value for --work-us", v);
            }
        } else if (strcmp(a, "--alt") == 0) {
            char *end;
            opt.alt = strtod(v, &end);
            if (end == v || *end != '\0' || !(opt.alt > 0.0 && opt.alt <= 2.0)) {
                return bad("bad value for --alt (metres, above 0 and at most 2.0)", v);
            }
        } else if (strcmp(a, "--motors") == 0) {
            dev.motors = v;
        } else if (strcmp(a, "--navboard") == 0) {
            dev.navboard = v;
        } else if (strcmp(a, "--gpio") == 0) {
            dev.gpio = v;
        } else if (strcmp(a, "--lock") == 0) {
            dev.lock = v;
        } else {   /* --log */
            log_path = v;
        }
    }
    if (motor_test && not_for_test) {
        return bad("--motor-test takes only --motors, --navboard, --gpio, --lock; not",
                   not_for_test);
    }
    if (bench_steps >= 0) {
        return bench(bench_steps, with_step);
    }
    if (loop_ticks >= 0) {
        return loop_test(loop_ticks, work_us);
    }
    if (motor_test) {
        if (!h->paced) {   /* frames, not boards: no motor to turn */
            return bad("--motor-test needs a HAL that drives the boards, not", h->name);
        }
        return fw_motor_test(h, &dev);
    }
    /* checked here without truncating ("a"): the running instance may be writing this file;
     * fw_run truncates it only once it holds the lock */
    FILE *probe = log_path ? fopen(log_path, "a") : NULL;
    if (log_path && probe == NULL) {
        fprintf(stderr, "asmc-firmware: --log %s: cannot open it\n", log_path);
        return 2;
    }
    if (probe) {
        fclose(probe);
    }
    opt.log_path = log_path;
    opt.max_ticks = (uint64_t)ticks;
    return fw_run(h, &dev, &opt);
}
