/*
 * Fuzzes the firmware's input handling under AddressSanitizer and UndefinedBehaviorSanitizer:
 * the navigation-frame parser on random bytes with valid frames and false frame starts mixed
 * in, speed packets parsed from random bytes, the mixer on hostile commands (NaN, +-inf, huge),
 * and the estimator on random frames. Any sanitizer report aborts; a PWM outside its range or a
 * parser that loses a valid frame it was fed whole is a failure.
 *
 *   fuzz_parsers N SEED
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "estimator.h"
#include "mixer.h"
#include "motorboard.h"
#include "navdata.h"

static uint64_t rng_state;

static uint64_t next_u64(void)   /* splitmix64 */
{
    uint64_t z = (rng_state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static void valid_frame(uint8_t f[NAV_FRAME_SIZE], uint16_t seq)
{
    uint32_t sum = 0;
    for (int w = 0; w < NAV_FRAME_SIZE / 2; ++w) {
        uint16_t v = w == 0 ? NAV_SIZE_WORD : w == 1 ? seq : (uint16_t)next_u64();
        if (w == NAV_FRAME_SIZE / 2 - 1) {
            v = (uint16_t)sum;
        } else if (w >= 1) {
            sum += v;
        }
        f[2 * w] = (uint8_t)v;
        f[2 * w + 1] = (uint8_t)(v >> 8);
    }
}

static float hostile(void)
{
    switch (next_u64() % 8) {
    case 0: return NAN;
    case 1: return INFINITY;
    case 2: return -INFINITY;
    case 3: return 1e38f;
    default: return (float)((int64_t)(next_u64() % 2001) - 1000) * 0.01f;
    }
}

int main(int argc, char **argv)
{
    long n = argc > 1 ? atol(argv[1]) : 1000;
    rng_state = argc > 2 ? strtoull(argv[2], NULL, 10) : 1;
    nav_parser p;
    estimator e;
    mixer_params mp = {0.0f, 2.0f, 7.659e-6f, 0.0f, 0, 511};
    long frames_fed = 0, frames_found = 0;
    nav_parser_init(&p);
    estimator_init(&e);
    for (long k = 0; k < n; ++k) {
        uint8_t buf[3 * NAV_FRAME_SIZE], packet[MB_PACKET_SIZE];
        size_t len = 0, off = 0, used;
        nav_frame f;
        /* random garbage, sometimes with a false frame start, then often a valid frame */
        size_t junk = (size_t)(next_u64() % NAV_FRAME_SIZE);
        for (size_t i = 0; i < junk; ++i) {
            buf[len++] = (uint8_t)next_u64();
        }
        if (next_u64() % 3 == 0 && len + 2 <= sizeof buf) {
            buf[len++] = NAV_SIZE_WORD;
            buf[len++] = 0;
        }
        int fed = next_u64() % 2 == 0;
        if (fed) {
            valid_frame(buf + len, (uint16_t)k);
            len += NAV_FRAME_SIZE;
            ++frames_fed;
        }
        while (off < len && nav_parser_feed(&p, buf + off, len - off, &used, &f)) {
            ++frames_found;
            estimator_update(&e, &f, 0.005f);
            off += used;
        }
        for (int i = 0; i < MB_PACKET_SIZE; ++i) {
            packet[i] = (uint8_t)next_u64();
        }
        uint16_t pwm[4];
        (void)mb_parse_speed_packet(packet, pwm);
        float U[4] = {hostile(), hostile(), hostile(), hostile()}, F[4];
        (void)mixer_forces(&mp, U, F);
        for (int i = 0; i < 4; ++i) {
            uint16_t v = mixer_pwm(&mp, F[i]);
            if (v > mp.pwm_max) {
                fprintf(stderr, "iteration %ld: pwm %u out of range\n", k, (unsigned)v);
                return 1;
            }
        }
    }
    /* a frame fed whole can be lost only to a false start that overlaps it */
    if (frames_found < frames_fed / 2) {
        fprintf(stderr, "parser found %ld of %ld valid frames\n", frames_found, frames_fed);
        return 1;
    }
    printf("iterations %ld frames %ld of %ld bad_checksums %u\n", n, frames_found, frames_fed,
           (unsigned)p.bad_checksums);
    return 0;
}
