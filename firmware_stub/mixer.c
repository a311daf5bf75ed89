#include "mixer.h"

#include <math.h>

/* The columns of A^T / 4 for U2, U3, U4: the attitude part of each motor's thrust. */
static const float ATT[4][3] = {
    { 0.25f, -0.25f,  0.25f},   /* F1 */
    {-0.25f, -0.25f, -0.25f},   /* F2 */
    { 0.25f,  0.25f, -0.25f},   /* F3 */
    {-0.25f,  0.25f,  0.25f},   /* F4 */
};

uint32_t mixer_forces(const mixer_params *p, const float U[4], float F[4])
{
    float att[MIX_ROTORS], lo = INFINITY, hi = -INFINITY;
    uint32_t flags = 0;
    for (int i = 0; i < 4; ++i) {
        att[i] = ATT[i][0] * U[1] + ATT[i][1] * U[2] + ATT[i][2] * U[3];
        lo = fminf(lo, att[i]);
        hi = fmaxf(hi, att[i]);
    }
    float span = hi - lo, room = p->f_max - p->f_min;
    if (span > room) {          /* even with the collective at its best the spread cannot fit */
        float s = room / span;
        for (int i = 0; i < 4; ++i) {
            att[i] *= s;
        }
        lo *= s;
        hi *= s;
        flags |= MIX_SATURATED_ATTITUDE;
    }
    /* the collective part c must satisfy f_min <= c + att[i] <= f_max for every motor */
    float c = U[0] / 4.0f;
    float c_lo = p->f_min - lo, c_hi = p->f_max - hi;
    if (c < c_lo) {
        c = c_lo;
        flags |= MIX_SATURATED_COLLECTIVE;
    } else if (c > c_hi) {
        c = c_hi;
        flags |= MIX_SATURATED_COLLECTIVE;
    }
    for (int i = 0; i < 4; ++i) {
        F[i] = c + att[i];
    }
    return flags;
}

void mixer_unmix(const float F[4], float U[4])
{
    U[0] = F[0] + F[1] + F[2] + F[3];
    U[1] = F[0] + F[2] - F[1] - F[3];
    U[2] = F[2] + F[3] - F[0] - F[1];
    U[3] = F[0] + F[3] - F[1] - F[2];
}

uint16_t mixer_pwm(const mixer_params *p, float F)
{
    float pwm;
    if (p->k2 > 0.0f) {
        float disc = p->k1 * p->k1 + 4.0f * p->k2 * fmaxf(F, 0.0f);
        pwm = (sqrtf(disc) - p->k1) / (2.0f * p->k2);
    } else {
        pwm = fmaxf(F, 0.0f) / p->k1;
    }
    /* into [pwm_min, pwm_max]; a NaN gives pwm_min (fmaxf returns its other operand) */
    return (uint16_t)lrintf(fminf(fmaxf(pwm, (float)p->pwm_min), (float)p->pwm_max));
}

float mixer_thrust(const mixer_params *p, uint16_t pwm)
{
    float x = (float)pwm;
    return p->k2 * x * x + p->k1 * x;
}
