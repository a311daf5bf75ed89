/*
 * The platform for the host tests: a virtual clock and scripted devices, so that the drone
 * HAL and the loop above it run unchanged from pytest (tests/test_firmware.py), without ptys,
 * ioctls or real time. The test installs hooks (cffi callbacks) that see every open, write,
 * GPIO call and every step of the clock, and it queues the bytes each descriptor will read.
 * It also counts what a real port would punish: a read with no poll before it, a poll that
 * could wait forever.
 */
#include "platform.h"

#include <string.h>

#include "hal.h"

#define FAKE_FDS 8
#define FAKE_QUEUE 65536

typedef struct {
    int (*on_open)(const char *path);                            /* fd (3..7) or -1 */
    int (*on_write)(int fd, const uint8_t *buf, size_t n);       /* 0 or -1 */
    int (*on_gpio)(int op, int pin, int value);                  /* op 0 direction, 1 read,
                                                                    2 write; read: the value */
    void (*on_time)(plat_ns now);                                /* the clock moved */
} fake_hooks;

typedef struct {
    uint32_t unpolled_reads;     /* reads not preceded by a poll that said readable */
    uint32_t unbounded_polls;    /* polls with a negative (infinite) timeout */
    uint32_t sleeps;             /* plat_sleep_until calls */
    uint64_t consumed[FAKE_FDS]; /* bytes read per descriptor */
} fake_stats;

static fake_hooks hooks;
static fake_stats stats;
static plat_ns clock_now = 0;
static uint8_t queue[FAKE_FDS][FAKE_QUEUE];
static size_t queued[FAKE_FDS];
static int eof[FAKE_FDS], polled[FAKE_FDS];
static int lock_busy = 0, stop = 0;

void fake_reset(const fake_hooks *h, plat_ns start);
void fake_push(int fd, const uint8_t *buf, size_t n);
void fake_end_input(int fd);
size_t fake_queued(int fd);
void fake_set_lock_busy(int busy);
void fake_request_stop(void);
plat_ns fake_now(void);
const fake_stats *fake_get_stats(void);

void fake_reset(const fake_hooks *h, plat_ns start)
{
    hooks = *h;
    memset(&stats, 0, sizeof stats);
    memset(queued, 0, sizeof queued);
    memset(eof, 0, sizeof eof);
    memset(polled, 0, sizeof polled);
    clock_now = start;
    lock_busy = 0;
    stop = 0;
}

static int valid(int fd)
{
    return fd >= 0 && fd < FAKE_FDS;
}

void fake_push(int fd, const uint8_t *buf, size_t n)
{
    if (!valid(fd)) {
        return;
    }
    if (n > FAKE_QUEUE - queued[fd]) {   /* a full port drops what does not fit */
        n = FAKE_QUEUE - queued[fd];
    }
    memcpy(queue[fd] + queued[fd], buf, n);
    queued[fd] += n;
}

void fake_end_input(int fd)
{
    if (valid(fd)) {
        eof[fd] = 1;
    }
}

size_t fake_queued(int fd)
{
    return valid(fd) ? queued[fd] : 0;
}

void fake_set_lock_busy(int busy)
{
    lock_busy = busy;
}

void fake_request_stop(void)
{
    stop = 1;
}

plat_ns fake_now(void)
{
    return clock_now;
}

const fake_stats *fake_get_stats(void)
{
    return &stats;
}

static void advance(plat_ns to)
{
    if (to > clock_now) {
        clock_now = to;
    }
    if (hooks.on_time) {
        hooks.on_time(clock_now);
    }
}

plat_ns plat_now(void)
{
    return clock_now;
}

void plat_sleep_until(plat_ns deadline)
{
    stats.sleeps++;
    advance(deadline);
}

int plat_serial_open(const char *path, long baud)
{
    (void)baud;
    return hooks.on_open ? hooks.on_open(path) : -1;
}

int plat_wait_readable(int fd, int timeout_ms)
{
    if (!valid(fd)) {
        return -1;
    }
    if (timeout_ms < 0) {
        stats.unbounded_polls++;
        return -1;
    }
    if (queued[fd] == 0 && !eof[fd] && timeout_ms > 0) {
        advance(clock_now + (plat_ns)timeout_ms * 1000000);
    }
    polled[fd] = queued[fd] > 0 || eof[fd];
    return polled[fd];
}

long plat_read(int fd, uint8_t *buf, size_t n)
{
    if (!valid(fd)) {
        return -1;
    }
    if (!polled[fd]) {
        stats.unpolled_reads++;
    }
    polled[fd] = 0;
    if (queued[fd] == 0) {
        return eof[fd] ? 0 : -2;
    }
    if (n > queued[fd]) {
        n = queued[fd];
    }
    memcpy(buf, queue[fd], n);
    memmove(queue[fd], queue[fd] + n, queued[fd] - n);
    queued[fd] -= n;
    stats.consumed[fd] += n;
    return (long)n;
}

int plat_write(int fd, const uint8_t *buf, size_t n, int timeout_ms)
{
    (void)timeout_ms;
    return hooks.on_write ? hooks.on_write(fd, buf, n) : -1;
}

void plat_close(int fd)
{
    (void)fd;
}

int plat_gpio_open(const char *path)
{
    return hooks.on_open ? hooks.on_open(path) : -1;
}

int plat_gpio_direction(int fd, int pin, int mode)
{
    (void)fd;
    return hooks.on_gpio ? (hooks.on_gpio(0, pin, mode) < 0 ? -1 : 0) : -1;
}

int plat_gpio_write(int fd, int pin, int value)
{
    (void)fd;
    return hooks.on_gpio ? (hooks.on_gpio(2, pin, value) < 0 ? -1 : 0) : -1;
}

int plat_gpio_read(int fd, int pin, int *value)
{
    (void)fd;
    int v = hooks.on_gpio ? hooks.on_gpio(1, pin, 0) : -1;
    if (v < 0) {
        return -1;
    }
    *value = v;
    return 0;
}

int plat_lock(const char *path)
{
    (void)path;
    return lock_busy ? 1 : 0;
}

void plat_catch_stop_signals(void)
{
}

int plat_stop_requested(void)
{
    return stop;
}

const char *plat_error(void)
{
    return "fake device error";
}

/* The HALs of the Linux build, which the host tests drive through fw_main. */
hal *const plat_hals[] = {&hal_ardrone2, &hal_sim, NULL};
