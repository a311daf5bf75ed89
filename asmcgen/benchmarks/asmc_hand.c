/*
 * The paper's ASMC law (eqs. 17-42, saturation of Remark 1) written by hand in plain C, with
 * Tables 1-2 as constants: the benchmark the generated code is measured against. Same API and
 * same semantics as the generated asmc_step of the shipped asmc.toml.
 */
#include <math.h>
#include <stdint.h>

#include "asmc.h"

static double sat(double x)
{
    return x > 1.0 ? 1.0 : (x < -1.0 ? -1.0 : x);
}

uint32_t hand_step(asmc_state *st, const asmc_measurement *y, const asmc_reference *r,
                   asmc_command *u)
{
    const double g = 9.8, Ts = 0.001, Phi = 0.05;
    double *b = st->beta, *d = st->delta;

    /* altitude: eqs. (17)-(19) */
    double e = r->z - y->z, de = r->dz - y->dz;
    double s = 1.0 * e + de, w = 1.0 * de + r->ddz + g;
    u->U1 = (b[0] * w + b[1] * y->dz + d[0] * sat(s / Phi) + 1000.0 * s)
            / (cos(y->phi) * cos(y->theta));
    b[0] += Ts * 4.0 * s * w;
    b[1] += Ts * 0.005 * s * y->dz;
    d[0] += Ts * 1.2 * fabs(s);

    /* roll: eqs. (28)-(30) */
    e = r->phi - y->phi; de = r->dphi - y->dphi;
    s = 4.0 * e + de; w = 4.0 * de + r->ddphi;
    double p = y->dtheta * y->dpsi;
    u->U2 = d[1] * sat(s / Phi) + 20.0 * s + b[2] * w - b[3] * p;
    b[2] += Ts * 3.2 * s * w;
    b[3] -= Ts * 10.0 * s * p;
    d[1] += Ts * 1.0 * fabs(s);

    /* pitch: eqs. (39)-(40) */
    e = r->theta - y->theta; de = r->dtheta - y->dtheta;
    s = 4.0 * e + de; w = 4.0 * de + r->ddtheta;
    p = y->dphi * y->dpsi;
    u->U3 = d[2] * sat(s / Phi) + 20.0 * s + b[4] * w - b[5] * p;
    b[4] += Ts * 3.2 * s * w;
    b[5] -= Ts * 15.0 * s * p;
    d[2] += Ts * 1.0 * fabs(s);

    /* yaw: eqs. (41)-(42) */
    e = r->psi - y->psi; de = r->dpsi - y->dpsi;
    s = 4.0 * e + de; w = 4.0 * de + r->ddpsi;
    p = y->dphi * y->dtheta;
    u->U4 = d[3] * sat(s / Phi) + 1000.0 * s + b[6] * w - b[7] * p;
    b[6] += Ts * 220.0 * s * w;
    b[7] -= Ts * 1.0 * s * p;
    d[3] += Ts * 1.2 * fabs(s);
    return 0;
}
