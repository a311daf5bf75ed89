/*
 * Steps one implementation of the ASMC law many times on moving inputs; the implementation is
 * chosen when compiling (-DIMPL=0 generated, 1 hand-written, 2 CasADi's), one binary each, so
 * that no per-step dispatch is timed with it:
 *   harness-IMPL N           N steps (for callgrind: run N and 0, subtract)
 *   harness-IMPL N time R    R repeats of N steps, the fastest's ns per step
 * Prints a checksum of the commands so that no implementation's work can be optimized away,
 * and so that the three can be checked to compute the same.
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "asmc.h"

uint32_t hand_step(asmc_state *st, const asmc_measurement *y, const asmc_reference *r,
                   asmc_command *u);
/* CasADi's Function.generate of the same law: (y[8], ref[12], x[12]) -> (u[4], x_next[12]) */
int law(const double **arg, double **res, long long *iw, double *w, int mem);

static double casadi_w[4096];
static long long casadi_iw[64];

static void casadi_step(asmc_state *st, const asmc_measurement *y, const asmc_reference *r,
                        asmc_command *u)
{
    double x[12], xn[12];
    memcpy(x, st->beta, sizeof st->beta);
    memcpy(x + 8, st->delta, sizeof st->delta);
    const double *arg[3] = {&y->z, &r->z, x};
    double *res[2] = {&u->U1, xn};
    law(arg, res, casadi_iw, casadi_w, 0);
    memcpy(st->beta, xn, sizeof st->beta);
    memcpy(st->delta, xn + 8, sizeof st->delta);
}

#if IMPL == 0
#define STEP asmc_step
#elif IMPL == 1
#define STEP hand_step
#else
#define STEP casadi_step
#endif

static double run(long n)
{
    asmc_state st;
    asmc_measurement y;
    asmc_reference r;
    asmc_command u;
    double sum = 0.0;
    memset(&y, 0, sizeof y);
    memset(&r, 0, sizeof r);
    r.z = 8.0; r.phi = r.theta = r.psi = 0.5;
    asmc_initialize(&st);
    for (long k = 0; k < n; ++k) {
        y.z = 0.001 * (double)(k & 1023);
        y.phi = 0.0005 * (double)(k & 511);
        y.dpsi = 0.01 * (double)(k & 7);
        STEP(&st, &y, &r, &u);
        sum += u.U1 + u.U2 + u.U3 + u.U4;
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
