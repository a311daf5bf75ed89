#include "estimator.h"

#include <math.h>
#include <string.h>

#include "airframe.h"
#include "fw_config.h"

#define G 9.80665f
#define DEG 0.017453292519943295f
#define AXES 3   /* x, y, z */

void estimator_init(estimator *e)
{
    memset(e, 0, sizeof *e);
    e->sonar_age = FW_SONAR_LOST_FRAMES;   /* no echo yet */
    e->echo_age = FW_SONAR_LOST_FRAMES;
}

void estimator_reseed_altitude(estimator *e)
{
    if (e->echo_age >= FW_SONAR_LOST_FRAMES) {
        return;
    }
    e->z = e->echo_m * cosf(e->phi) * cosf(e->theta);
    e->dz = 0.0f;
    e->sonar_m = e->echo_m;
    e->sonar_valid = 1;
    e->sonar_age = (unsigned)e->echo_age;   /* below FW_SONAR_LOST_FRAMES here */
}

void estimator_body(const estimator *e, const nav_frame *f, float rates[3], float acc[3])
{
    float w[AXES], a[AXES];
    for (int i = 0; i < 3; ++i) {
        w[i] = ((float)f->gyro[i] - e->gyro_bias[i]) / FW_GYRO_LSB_PER_DPS * DEG;
        a[i] = ((float)f->acc[i] - e->acc_bias[i]) / FW_ACC_LSB_PER_G * G;
    }
    airframe_body_from_raw(w, rates);
    airframe_body_from_raw(a, acc);
    acc[2] += G;   /* the calibration took the level reading, +1 g up, as the offset */
}

int estimator_update(estimator *e, const nav_frame *f, float dt)
{
    int echo = nav_sonar_usable(f->ultrasound);
    if (echo) {
        e->echo_m = nav_sonar_height(f->ultrasound);
        e->echo_age = 0;
    } else {
        e->echo_age++;   /* 64 bits: no flight wraps it */
    }
    if (e->calibrated < FW_CALIBRATION_SAMPLES) {
        if (echo) {
            e->sonar_m = nav_sonar_height(f->ultrasound);
            e->sonar_valid = 1;
            e->sonar_age = 0;
        }   /* running mean of the samples at rest */
        float n = (float)(++e->calibrated);
        for (int i = 0; i < 3; ++i) {
            e->gyro_bias[i] += ((float)f->gyro[i] - e->gyro_bias[i]) / n;
            e->acc_bias[i] += ((float)f->acc[i] - e->acc_bias[i]) / n;
        }
        if (e->sonar_valid) {
            e->z = e->sonar_m;
        }
        return 0;
    }
    float w[AXES], a[AXES];
    estimator_body(e, f, w, a);
    /* eq. (14): Euler-angle rates from body rates (Z-Y-X angles) */
    float sp = sinf(e->phi), cp = cosf(e->phi), ct = cosf(e->theta), tt = tanf(e->theta);
    e->dphi = w[0] + sp * tt * w[1] + cp * tt * w[2];
    e->dtheta = cp * w[1] - sp * w[2];
    e->dpsi = (sp * w[1] + cp * w[2]) / ct;
    /* gravity seen in the body frame: g (-sin theta, sin phi cos theta, cos phi cos theta) */
    float horizontal = sqrtf(a[0] * a[0] + a[1] * a[1]);
    /* the angle of the specific force from body z beyond FW_ACC_TILT_RAD, counted only while
     * the force is large enough (above 0.5 g) to have a direction: not in a free fall */
    int sideways = horizontal * horizontal + a[2] * a[2] > 0.25f * G * G
                   && atan2f(horizontal, a[2]) > FW_ACC_TILT_RAD;
    e->acc_tilt_frames = sideways ? e->acc_tilt_frames + 1 : 0;
    float phi_acc = atan2f(a[1], a[2]);
    float theta_acc = atan2f(-a[0], sqrtf(a[1] * a[1] + a[2] * a[2]));
    e->phi = FW_COMPLEMENTARY_ALPHA * (e->phi + dt * e->dphi)
             + (1.0f - FW_COMPLEMENTARY_ALPHA) * phi_acc;
    e->theta = FW_COMPLEMENTARY_ALPHA * (e->theta + dt * e->dtheta)
               + (1.0f - FW_COMPLEMENTARY_ALPHA) * theta_acc;
    e->psi += dt * e->dpsi;
    /* vertical acceleration: the body specific force rotated to the vertical, minus gravity */
    float az = -sinf(e->theta) * a[0] + sinf(e->phi) * cosf(e->theta) * a[1]
               + cosf(e->phi) * cosf(e->theta) * a[2] - G;
    e->z += dt * e->dz + 0.5f * dt * dt * az;
    e->dz += dt * az;
    /* frames since the last accepted echo, counted in navboard periods (saturating) */
    unsigned periods = (unsigned)(dt / FW_NAV_PERIOD_S + 0.5f);
    /* mutation: equivalent (comparison, constant): where the count saturates, far above the
     * FW_SONAR_LOST_FRAMES it is compared with, only keeps it from wrapping */
    e->sonar_age = e->sonar_age > 0xFFFF0000u ? e->sonar_age : e->sonar_age + periods;
    if (echo) {
        float h = nav_sonar_height(f->ultrasound);
        float r = h * cosf(e->phi) * cosf(e->theta) - e->z;
        /* innovation gate: an echo farther than FW_SONAR_GATE_M from the estimate is a wrong
         * reading (a second echo, a surface passing under, a glitch), not a correction; it is
         * counted and changes nothing, so a short burst of them cannot drive the estimate */
        if (fabsf(r) <= FW_SONAR_GATE_M) {
            e->z += FW_ALT_GAIN_Z * r;
            e->dz += FW_ALT_GAIN_DZ * r;
            e->sonar_m = h;
            e->sonar_valid = 1;
            e->sonar_age = 0;
        } else {
            e->sonar_gated++;
        }
    }
    return 1;
}
