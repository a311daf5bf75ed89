/*
 * Steps one implementation of a controller many times on moving inputs; the implementation is
 * chosen when compiling (-DIMPL=0 generated, 1 hand-written, 2 CasADi's), one binary each, so
 * that no per-step dispatch is timed with it:
 *   harness-IMPL N           N steps (for callgrind: run N and 0, subtract)
 *   harness-IMPL N time R    R repeats of N steps, the fastest's ns per step
 * Prints a checksum of the commands so that no implementation's work can be optimized away,
 * and so that they can be checked to compute the same.
 *
 * Built with -DCONTROLLER=<name>_ -DCONTROLLER_HEADER='"<name>.h"' -DNSTATE=<state size>, and
 * -DREAL_IS_FLOAT for a float controller; -DWITH_HAND adds the hand-written ASMC law of
 * asmc_hand.c (for the shipped asmc.toml only; needed by IMPL=1).
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include CONTROLLER_HEADER

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define CTRL(sym) CAT(CONTROLLER, sym)

typedef CTRL(real) real;
typedef CTRL(state) state_t;
typedef CTRL(measurement) measurement_t;
typedef CTRL(reference) reference_t;
typedef CTRL(command) command_t;

#ifdef WITH_HAND
uint32_t hand_step(state_t *st, const measurement_t *y, const reference_t *r, command_t *u);
#endif
/* CasADi's Function.generate of the same law, in double:
 * (y[8], ref[12], x[NSTATE]) -> (u[4], x_next[NSTATE]) */
int law(const double **arg, double **res, long long *iw, double *w, int mem);

static double casadi_w[4096];
static long long casadi_iw[64];

/* The law's state arrays lead the state struct, NSTATE reals in all. */
static uint32_t casadi_step(state_t *st, const measurement_t *y, const reference_t *r, command_t *u)
{
    double x[NSTATE + 1], xn[NSTATE + 1];
#ifdef REAL_IS_FLOAT
    double yd[8], rd[12], ud[4];
    const real *ys = (const real *)y, *rs = (const real *)r;
    real *xs = (real *)st, *us = (real *)u;
    for (int i = 0; i < 8; ++i) yd[i] = (double)ys[i];
    for (int i = 0; i < 12; ++i) rd[i] = (double)rs[i];
    for (int i = 0; i < NSTATE; ++i) x[i] = (double)xs[i];
    const double *arg[3] = {yd, rd, x};
    double *res[2] = {ud, xn};
    law(arg, res, casadi_iw, casadi_w, 0);
    for (int i = 0; i < 4; ++i) us[i] = (real)ud[i];
    for (int i = 0; i < NSTATE; ++i) xs[i] = (real)xn[i];
#else
    memcpy(x, st, NSTATE * sizeof(double));
    const double *arg[3] = {&y->z, &r->z, x};
    double *res[2] = {&u->U1, xn};
    law(arg, res, casadi_iw, casadi_w, 0);
    memcpy(st, xn, NSTATE * sizeof(double));
#endif
    return 0;
}

#if IMPL == 0
#define STEP CTRL(step)
#elif IMPL == 1
#define STEP hand_step
#else
#define STEP casadi_step
#endif

static double run(long n)
{
    state_t st;
    measurement_t y;
    reference_t r;
    command_t u;
    double sum = 0.0;
    memset(&y, 0, sizeof y);
    memset(&r, 0, sizeof r);
    r.z = 8.0; r.phi = r.theta = r.psi = 0.5;
    CTRL(initialize)(&st);
    for (long k = 0; k < n; ++k) {
        y.z = (real)(0.001 * (double)(k & 1023));
        y.phi = (real)(0.0005 * (double)(k & 511));
        y.dpsi = (real)(0.01 * (double)(k & 7));
        (void)STEP(&st, &y, &r, &u);
        sum += (double)u.U1 + (double)u.U2 + (double)u.U3 + (double)u.U4;
    }
    return sum;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, z = *(const double *)b;
    return (x > z) - (x < z);
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: %s N [time R]\n", argv[0]);
        return 2;
    }
    long n = atol(argv[1]);
    if (argc >= 4 && strcmp(argv[2], "time") == 0) {
        int reps = atoi(argv[3]);
        double t[64];
        for (int i = 0; i < reps && i < 64; ++i) {
            struct timespec a, b;
            clock_gettime(CLOCK_MONOTONIC, &a);
            volatile double s = run(n);
            (void)s;
            clock_gettime(CLOCK_MONOTONIC, &b);
            t[i] = ((double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec)) / (double)n;
        }
        qsort(t, (size_t)reps, sizeof t[0], cmp);
        printf("%.3f\n", t[0]);   /* the minimum: the least disturbed by other work */
        return 0;
    }
    printf("%.17g\n", run(n));
    return 0;
}
