/*
 * The platform: the only layer that knows the operating system (compare the Crazyflie's
 * src/platform/). Everything above it (loop, estimator, mixer, failsafe, flight sequence, the
 * navigation-frame parser, the motor packets, the boards' protocols in hal_ardrone2.c) calls
 * these functions and nothing of the OS.
 *
 * platform_linux.c implements it on Linux with a deliberately small set of system calls:
 * open/close/read/write, termios (ioctl), poll, ioctl for the GPIO driver, flock,
 * clock_gettime(CLOCK_MONOTONIC) and clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME), and
 * sigaction for SIGTERM/SIGINT/SIGHUP/SIGQUIT/SIGPIPE. All timing and waiting goes through plat_now, plat_sleep_until
 * and plat_wait_readable (poll with a finite timeout); nothing sleeps any other way.
 * platform_fake.c implements it for the host tests: a virtual clock and scripted devices.
 * Each platform file also names the HALs its build offers (`plat_hals`, declared in hal.h);
 * the target names the platform file (asmcgen/targets.py), the Makefile takes it as PLATFORM.
 */
#ifndef PLATFORM_H
#define PLATFORM_H

#include <stddef.h>
#include <stdint.h>

typedef int64_t plat_ns;   /* nanoseconds of a monotonic clock */

#define PLAT_NS_PER_S 1000000000LL
#define PLAT_STDIN 0       /* the descriptor of the operator channel */

/* Now, on the monotonic clock. */
plat_ns plat_now(void);

/* Sleep until the monotonic clock reads `deadline` (absolute; returns early on a signal). */
void plat_sleep_until(plat_ns deadline);

/* A serial port, raw (no input or output processing), CLOCAL | CREAD, 8N1, at `baud`
 * (115200 or 460800). Returns a descriptor; -1 if the open failed, -2 if the file opened but
 * could not be set up as a serial port (not a terminal, or a speed it refuses); errno says why. */
int plat_serial_open(const char *path, long baud);

/* Wait at most `timeout_ms` (0: do not wait) for `fd` to have bytes to read (or an end of
 * file). Returns 1 if it has, 0 on a timeout, -1 on an error. */
int plat_wait_readable(int fd, int timeout_ms);

/* Read at most n bytes; call only after plat_wait_readable returned 1. Returns the bytes read,
 * 0 at an end of file, -2 if there was nothing after all, -1 on an error. */
long plat_read(int fd, uint8_t *buf, size_t n);

/* Write all n bytes (waiting with poll, at most `timeout_ms` in all, if the port is full).
 * Returns 0, or -1 on an error or a timeout. */
int plat_write(int fd, const uint8_t *buf, size_t n, int timeout_ms);

void plat_close(int fd);

/* The GPIO driver (/dev/gpio, ioctls of magic 'p'). Direction modes: 0 input, 1 output low,
 * 2 output high. Each returns 0, or -1 on an error. */
int plat_gpio_open(const char *path);
int plat_gpio_direction(int fd, int pin, int mode);
int plat_gpio_write(int fd, int pin, int value);
int plat_gpio_read(int fd, int pin, int *value);

/* Take an exclusive lock on `path` (created if absent), held until the process ends.
 * Returns 0 when held, 1 when another process holds it, -1 on an error. */
int plat_lock(const char *path);

/* SIGTERM, SIGINT, SIGHUP, SIGQUIT and SIGPIPE only raise a flag, read by plat_stop_requested. */
void plat_catch_stop_signals(void);
int plat_stop_requested(void);

/* The text of the last error of a platform call (strerror of errno on Linux). */
const char *plat_error(void);

#endif /* PLATFORM_H */
