/*
 * Fuzzes a generated step function: N steps on random and adversarial measurements and
 * references (NaN, +-inf, subnormals, huge values, angles near +-pi/2, signed zeros), built with
 * AddressSanitizer and UndefinedBehaviorSanitizer. With the non-finite guard on, the state and
 * the command must stay finite after every step; any sanitizer report aborts.
 *
 *   fuzz_step N SEED     prints "steps N nonfinite_status K" and exits 0, or 1 on a violation
 *
 * Built with -DCONTROLLER=<name>_ -DCONTROLLER_HEADER='"<name>.h"' like the firmware.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include CONTROLLER_HEADER

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define CTRL(sym) CAT(CONTROLLER, sym)

typedef CTRL(real) real;

static uint64_t rng_state;

static uint64_t next_u64(void)   /* splitmix64 */
{
    uint64_t z = (rng_state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static double uniform(void)
{
    return (double)(next_u64() >> 11) * 0x1.0p-53;
}

/* A value that is usually ordinary and sometimes hostile. */
static real value(void)
{
    const double pi_2 = 1.5707963267948966;
    switch (next_u64() % 16) {
    case 0: return (real)NAN;
    case 1: return (real)INFINITY;
    case 2: return (real)-INFINITY;
    case 3: return (real)(uniform() < 0.5 ? -1e-310 : 1e-310) * (real)uniform();   /* subnormal */
    case 4: return (real)((uniform() < 0.5 ? -1.0 : 1.0) * pow(10.0, 30.0 + 8.0 * uniform()));
    case 5: return (real)((uniform() < 0.5 ? -pi_2 : pi_2) + 1e-7 * (uniform() - 0.5));
    case 6: return (real)(uniform() < 0.5 ? -0.0 : 0.0);
    default: return (real)(20.0 * (uniform() - 0.5));
    }
}

static int finite_all(const real *v, size_t n)
{
    for (size_t i = 0; i < n; ++i) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

int main(int argc, char **argv)
{
    long n = argc > 1 ? atol(argv[1]) : 1000;
    rng_state = argc > 2 ? strtoull(argv[2], NULL, 10) : 1;
    CTRL(state) st;
    CTRL(measurement) y;
    CTRL(reference) r;
    CTRL(command) u;
    long nonfinite = 0;
    CTRL(initialize)(&st);
    for (long k = 0; k < n; ++k) {
        real *yv = &y.z, *rv = &r.z;
        int hostile = next_u64() % 4 == 0;   /* a quarter of the steps get hostile values */
        for (size_t i = 0; i < sizeof y / sizeof(real); ++i) {
            yv[i] = hostile ? value() : (real)(2.0 * (uniform() - 0.5));
        }
        for (size_t i = 0; i < sizeof r / sizeof(real); ++i) {
            rv[i] = hostile ? value() : (real)(uniform() - 0.5);
        }
        uint32_t status = CTRL(step)(&st, &y, &r, &u);
        if (status & 1u) {
            ++nonfinite;
        }
        if (!finite_all((const real *)&st, sizeof st / sizeof(real))
            || !finite_all(&u.U1, 4)) {
            fprintf(stderr, "step %ld: non-finite state or command (status %u)\n", k,
                    (unsigned)status);
            return 1;
        }
        if (next_u64() % 5000 == 0) {
            CTRL(initialize)(&st);
        }
    }
    printf("steps %ld nonfinite_status %ld\n", n, nonfinite);
    return 0;
}
