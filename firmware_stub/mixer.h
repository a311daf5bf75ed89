/*
 * From the control inputs U1..U4 to motor commands and back.
 *
 * The paper's allocation (eq. 5 and the definitions below eq. 11) is U = A F with
 *     U1 = F1 + F2 + F3 + F4,  U2 = F1 + F3 - F2 - F4,
 *     U3 = F3 + F4 - F1 - F2,  U4 = F1 + F4 - F2 - F3,
 * whose rows are orthogonal with norm^2 4, so F = A^T U / 4.
 *
 * When a motor would leave [F_min, F_max], attitude keeps priority over collective thrust: the
 * attitude part of F (from U2..U4) is kept and the collective part (U1/4) moves as little as
 * needed; only if the attitude part alone spans more than F_max - F_min is it scaled down.
 */
#ifndef MIXER_H
#define MIXER_H

#include <stdint.h>

typedef struct {
    float f_min, f_max;      /* N, per motor */
    float k2, k1;            /* thrust curve F = k2 pwm^2 + k1 pwm */
    uint16_t pwm_min, pwm_max;
} mixer_params;

#define MIX_ROTORS 4                /* F1..F4, the paper's rotors 1-4 */
#define MIX_SATURATED_COLLECTIVE 1u  /* U1 was changed to fit the motors */
#define MIX_SATURATED_ATTITUDE 2u    /* U2..U4 were scaled down as well */

/* Motor thrusts F1..F4 for U1..U4; returns the MIX_SATURATED_* bits that applied. */
uint32_t mixer_forces(const mixer_params *p, const float U[4], float F[4]);

/* U = A F: the inputs that thrusts F1..F4 produce. */
void mixer_unmix(const float F[4], float U[4]);

/* PWM command of one motor for thrust F (the inverse of the thrust curve), clamped. */
uint16_t mixer_pwm(const mixer_params *p, float F);

/* Thrust of one motor at a PWM command. */
float mixer_thrust(const mixer_params *p, uint16_t pwm);

#endif /* MIXER_H */
