#include "sequence.h"

#include <math.h>
#include <string.h>

#include "fw_config.h"

void op_clear(op_commands *out)
{
    memset(out, 0, sizeof *out);
}

void op_parser_init(op_parser *p)
{
    memset(p, 0, sizeof *p);
}

static void ignore(op_commands *out, uint8_t first)
{
    if (out->ignored++ == 0) {
        out->first_ignored = first;
    }
}

static void push(op_commands *out, char c)
{
    if (out->count < OP_MAX_COMMANDS) {
        out->commands[out->count++] = c;
    } else {
        ignore(out, (uint8_t)c);
    }
}

void op_end_of_input(op_parser *p, op_commands *out)
{
    if (p->len == 1 && (p->first == OP_ARM || p->first == OP_LAND)) {
        push(out, (char)p->first);
    } else if (p->len > 0 && p->first != OP_DISARM) {   /* a token that held a `d` disarmed */
        ignore(out, p->first);
    }
    p->len = 0;
}

void op_parse(op_parser *p, const uint8_t *bytes, size_t n, op_commands *out)
{
    for (size_t i = 0; i < n; ++i) {
        uint8_t b = bytes[i];
        if (b == OP_DISARM) {
            /* whatever came before in this tick ends disarmed anyway: the list restarts, so
             * the disarm is never the command that finds the list full */
            out->count = 0;
            out->commands[out->count++] = OP_DISARM;
            p->first = OP_DISARM;   /* the token is a disarm now, whatever it held before */
            ++p->len;
        } else if (b == ' ' || b == '\n' || b == '\r') {
            op_end_of_input(p, out);
        } else {
            if (p->len == 0) {
                p->first = b;
            }
            ++p->len;
        }
    }
}

void flight_init(flight *f, double target_m, double dt)
{
    memset(f, 0, sizeof *f);
    f->target = target_m;
    f->dt = dt;
}

void flight_reset(flight *f)
{
    f->phase = FLIGHT_IDLE;
}

/* The climb starts from the measured altitude; from at or above the target its first step
 * holds the target. The landing's counters are zeroed by flight_land, the only way into it. */
void flight_start(flight *f, double z, double psi)
{
    f->phase = FLIGHT_CLIMB;
    f->z_ref = fmin(z, f->target);
    f->psi_ref = psi;
}

void flight_land(flight *f)
{
    if (f->phase == FLIGHT_CLIMB || f->phase == FLIGHT_HOLD) {
        f->phase = FLIGHT_LAND;
        f->ground_ticks = 0;
        f->floor_ticks = 0;
    }
}

int flight_step(flight *f, int sonar_valid, double sonar_m, double ref[12])
{
    double dz = 0.0;
    if (f->phase == FLIGHT_CLIMB) {
        f->z_ref += FW_CLIMB_RATE * f->dt;
        dz = FW_CLIMB_RATE;
        if (f->z_ref >= f->target) {
            f->z_ref = f->target;
            f->phase = FLIGHT_HOLD;
            dz = 0.0;   /* equivalent mutant: -0.0 compares and computes as 0 in every use */
        }
    } else if (f->phase == FLIGHT_LAND) {
        if (f->z_ref > FW_LAND_FLOOR_M) {
            f->z_ref -= FW_LAND_RATE * f->dt;
            dz = -FW_LAND_RATE;
        } else {
            f->z_ref = FW_LAND_FLOOR_M;
            f->floor_ticks++;
        }
        f->ground_ticks = sonar_valid && sonar_m < FW_GROUND_M ? f->ground_ticks + 1 : 0;
    }
    memset(ref, 0, 12 * sizeof ref[0]);
    ref[0] = f->z_ref;
    ref[3] = f->psi_ref;
    ref[4] = dz;
    if (f->phase == FLIGHT_LAND
        && (f->ground_ticks >= FW_GROUND_TICKS || f->floor_ticks >= FW_LAND_TIMEOUT_TICKS)) {
        flight_reset(f);
        return 1;
    }
    return 0;
}
