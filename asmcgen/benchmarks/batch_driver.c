/*
 * Runs one batch loop of a compiled runner on fixed data, for callgrind:
 *   batch-driver LIB.so FUNCTION DATA STEPS
 * DATA holds, as doubles: n, NV, ND, then vehicles (n x NV), disturbances (n x ND x 3), the
 * reference generator (17 numbers: Generator.packed of asmcgen/reference.py, no waypoints) and
 * the divergence bounds (4). Prints the sum of the results, so that the two counts subtracted
 * (STEPS and 0) are of the same work.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>

typedef void batch_fn(long n, long steps, long window_start, const double *vehicles,
                      const double *dist, const double *ref, const double *bounds, double *out);

int main(int argc, char **argv)
{
    if (argc != 5) {
        fprintf(stderr, "usage: %s LIB.so FUNCTION DATA STEPS\n", argv[0]);
        return 2;
    }
    void *lib = dlopen(argv[1], RTLD_NOW);
    if (lib == NULL) {
        fprintf(stderr, "%s\n", dlerror());
        return 1;
    }
    batch_fn *fn;
    *(void **)&fn = dlsym(lib, argv[2]);
    FILE *f = fopen(argv[3], "rb");
    double head[3];
    if (fn == NULL || f == NULL || fread(head, sizeof head[0], 3, f) != 3) {
        fprintf(stderr, "cannot read %s or find %s\n", argv[3], argv[2]);
        return 1;
    }
    const long n = (long)head[0], nv = (long)head[1], nd = (long)head[2];
    const size_t count = (size_t)(n * nv + n * nd * 3 + 17 + 4);
    double *data = malloc(count * sizeof *data), *out = malloc((size_t)n * 18 * sizeof *out);
    if (data == NULL || out == NULL || fread(data, sizeof *data, count, f) != count) {
        fprintf(stderr, "%s: short\n", argv[3]);
        return 1;
    }
    fclose(f);
    const double *vehicles = data, *dist = data + n * nv, *ref = dist + n * nd * 3;
    fn(n, atol(argv[4]), 0, vehicles, dist, ref, ref + 17, out);
    double sum = 0.0;
    for (long i = 0; i < n * 18; ++i) {
        sum += out[i];
    }
    printf("%.17g\n", sum);
    return 0;
}
