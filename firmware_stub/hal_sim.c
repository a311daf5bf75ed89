/*
 * The simulation HAL: one input frame per tick on stdin, one output frame per tick on stdout
 * (formats in README.md; little-endian, IEEE-754 doubles). Reading the next frame paces the
 * loop, so a plant on the other end of the pipes runs it in lockstep at any speed.
 */
#include <stdio.h>
#include <string.h>

#include "hal.h"

#define SIM_IN_MAGIC 0x494D5341u   /* "ASMI" */
#define SIM_OUT_MAGIC 0x4F4D5341u  /* "ASMO" */
#define SIM_IN_SIZE (16 + 8 * (FW_N_MEASUREMENT + FW_N_REFERENCE))
#define SIM_OUT_SIZE (16 + 8 * 4 + 2 * 4)
#define SIM_FLAG_ARM 1u

static int sim_open(hal *h, const hal_devices *d)
{
    (void)h;
    (void)d;
    return HAL_OK;
}

static int sim_read(hal *h, hal_inputs *in)
{
    unsigned char b[SIM_IN_SIZE];
    uint32_t magic, flags;
    (void)h;
    if (fread(b, 1, sizeof b, stdin) != sizeof b) {
        return 0;
    }
    memcpy(&magic, b, 4);
    memcpy(&flags, b + 8, 4);
    if (magic != SIM_IN_MAGIC) {
        fprintf(stderr, "hal_sim: bad input frame (magic %08x)\n", (unsigned)magic);
        return -1;
    }
    memcpy(in->y, b + 16, sizeof in->y);
    memcpy(in->ref, b + 16 + sizeof in->y, sizeof in->ref);
    in->has_reference = 1;
    in->arm = (flags & SIM_FLAG_ARM) != 0;
    in->ready = 1;
    in->stale_ticks = 0;
    return 1;
}

static int sim_write(hal *h, const hal_outputs *out)
{
    unsigned char b[SIM_OUT_SIZE];
    uint32_t magic = SIM_OUT_MAGIC;
    (void)h;
    memcpy(b, &magic, 4);
    memcpy(b + 4, &out->tick, 4);
    memcpy(b + 8, &out->status, 4);
    memcpy(b + 12, &out->overruns, 4);
    memcpy(b + 16, out->u, sizeof out->u);
    memcpy(b + 16 + sizeof out->u, out->pwm, sizeof out->pwm);
    if (fwrite(b, 1, sizeof b, stdout) != sizeof b || fflush(stdout) != 0) {
        return -1;
    }
    return 0;
}

static void sim_close(hal *h)
{
    (void)h;
}

static int sim_armed(hal *h, uint32_t *faults)
{
    (void)h;
    (void)faults;
    return 0;
}

hal hal_sim = {"sim", 0, sim_open, sim_read, sim_write, sim_close, sim_armed};
