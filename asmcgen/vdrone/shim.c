/* The virtual AR.Drone 2.0's interposer: the firmware's GPIO ioctls and its clock, answered by
 * the emulator (asmcgen/vdrone) over an inherited socket.
 *
 * Built two ways from this one file:
 *  - host: an LD_PRELOAD library (-DVDRONE_PRELOAD) that defines ioctl, clock_gettime,
 *    clock_nanosleep and poll, and reaches libc's own through dlsym(RTLD_NEXT); it also
 *    defines open/openat/fcntl to strip O_NONBLOCK from the navboard port on request, as the
 *    real /dev/ttyO1 ignores it (fact: ardrone2.md, "O_NONBLOCK does not work on this port");
 *  - ARM: an object for a *test link* of the static firmware with -Wl,--wrap=SYMBOL, which
 *    defines __wrap_SYMBOL and calls __real_SYMBOL (qemu-user refuses the 'p' ioctls and
 *    LD_PRELOAD cannot reach a static binary).
 *
 * Protocol (little-endian on both machines): a request of 24 bytes
 *   int32 op, int32 a, int32 b, int32 pad, int64 t
 * answered by 16 bytes
 *   int32 status, int32 value, int64 t (the virtual time now, in ns).
 * Without VDRONE_FD in the environment every call goes to the real function.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/types.h>
#include <time.h>
#include <unistd.h>
#include <sys/syscall.h>

enum { OP_HELLO = 1, OP_GPIO_DIR = 2, OP_GPIO_READ = 3, OP_GPIO_WRITE = 4, OP_ADVANCE = 5 };
enum { FLAG_VIRTUAL_CLOCK = 1, FLAG_STRIP_NONBLOCK = 2 };

struct request { int32_t op, a, b, pad; int64_t t; };
struct reply { int32_t status, value; int64_t t; };

#ifdef VDRONE_PRELOAD
#include <dlfcn.h>
#define WRAP(f) f
static int (*real_ioctl)(int, unsigned long, void *);
static int (*real_clock_gettime)(clockid_t, struct timespec *);
static int (*real_clock_nanosleep)(clockid_t, int, const struct timespec *, struct timespec *);
static int (*real_poll)(struct pollfd *, nfds_t, int);
#define REAL(f) real_##f
static void resolve(void)
{
    if (!real_poll) {
        real_ioctl = (int (*)(int, unsigned long, void *))dlsym(RTLD_NEXT, "ioctl");
        real_clock_gettime = (int (*)(clockid_t, struct timespec *))dlsym(RTLD_NEXT, "clock_gettime");
        real_clock_nanosleep = (int (*)(clockid_t, int, const struct timespec *, struct timespec *))
            dlsym(RTLD_NEXT, "clock_nanosleep");
        real_poll = (int (*)(struct pollfd *, nfds_t, int))dlsym(RTLD_NEXT, "poll");
    }
}
#else
#define WRAP(f) __wrap_##f
#define REAL(f) __real_##f
int __real_ioctl(int, unsigned long, void *);
int __real_clock_gettime(clockid_t, struct timespec *);
int __real_clock_nanosleep(clockid_t, int, const struct timespec *, struct timespec *);
int __real_poll(struct pollfd *, nfds_t, int);
static void resolve(void) {}
#endif

static int link_fd = -2;     /* -2: not looked up yet; -1: no emulator */
static int flags;
static int64_t now_ns;       /* the virtual clock: moves only when the emulator says so */

/* Raw system calls for the link, so that nothing here re-enters a wrapped function. */
static int xfer(const struct request *rq, struct reply *rp)
{
    const char *p = (const char *)rq;
    size_t n = 0;
    while (n < sizeof *rq) {
        long w = syscall(SYS_write, link_fd, p + n, sizeof *rq - n);
        if (w <= 0) { if (w < 0 && errno == EINTR) continue; _exit(111); }
        n += (size_t)w;
    }
    char *q = (char *)rp;
    n = 0;
    while (n < sizeof *rp) {
        long r = syscall(SYS_read, link_fd, q + n, sizeof *rp - n);
        if (r <= 0) { if (r < 0 && errno == EINTR) continue; _exit(111); }  /* emulator gone */
        n += (size_t)r;
    }
    if (flags & FLAG_VIRTUAL_CLOCK) now_ns = rp->t;
    return rp->status;
}

static int linked(void)
{
    if (link_fd == -2) {
        resolve();
        const char *s = getenv("VDRONE_FD");
        link_fd = s ? atoi(s) : -1;
        if (link_fd >= 0) {
            struct request rq = { OP_HELLO, (int32_t)getpid(), 0, 0, 0 };
            struct reply rp;
            flags = FLAG_VIRTUAL_CLOCK;           /* so that the first reply sets the clock */
            xfer(&rq, &rp);
            flags = rp.value;
            now_ns = rp.t;
        }
    }
    return link_fd >= 0;
}

static int virtual_clock(clockid_t id)
{
    return linked() && (flags & FLAG_VIRTUAL_CLOCK) &&
           (id == CLOCK_MONOTONIC || id == CLOCK_MONOTONIC_RAW || id == CLOCK_BOOTTIME);
}

/* Let the emulator run up to `t` (or until it delivers a byte, when `until_delivery`). */
static void advance(int64_t t, int until_delivery)
{
    struct request rq = { OP_ADVANCE, until_delivery, 0, 0, t };
    struct reply rp;
    xfer(&rq, &rp);
}

int WRAP(ioctl)(int fd, unsigned long request, ...)
{
    va_list ap;
    va_start(ap, request);
    void *arg = va_arg(ap, void *);
    va_end(ap);
    resolve();
    /* The 'p' ioctls of /dev/gpio: direction _IOW('p',0), read _IOWR('p',1), write _IOW('p',2),
     * each on struct { int pin; int value; } (fact: ardrone2.md). */
    if (((request >> 8) & 0xff) == 'p' && linked()) {
        int *pv = (int *)arg;
        unsigned nr = request & 0xff;
        struct request rq = { 0, pv[0], pv[1], 0, 0 };
        struct reply rp;
        if (nr == 0) rq.op = OP_GPIO_DIR;
        else if (nr == 1) rq.op = OP_GPIO_READ;
        else if (nr == 2) rq.op = OP_GPIO_WRITE;
        else { errno = EINVAL; return -1; }
        int st = xfer(&rq, &rp);
        if (st != 0) { errno = -st; return -1; }
        if (nr == 1) pv[1] = rp.value;
        return 0;
    }
    return REAL(ioctl)(fd, request, arg);
}

int WRAP(clock_gettime)(clockid_t id, struct timespec *ts)
{
    resolve();
    if (!virtual_clock(id)) return REAL(clock_gettime)(id, ts);
    ts->tv_sec = (time_t)(now_ns / 1000000000);
    ts->tv_nsec = (long)(now_ns % 1000000000);
    return 0;
}

int WRAP(clock_nanosleep)(clockid_t id, int fl, const struct timespec *req, struct timespec *rem)
{
    resolve();
    if (!virtual_clock(id)) return REAL(clock_nanosleep)(id, fl, req, rem);
    int64_t t = (int64_t)req->tv_sec * 1000000000 + req->tv_nsec;
    if (!(fl & TIMER_ABSTIME)) t += now_ns;
    if (t > now_ns) advance(t, 0);
    else advance(now_ns, 0);          /* still let the emulator see what was written */
    return 0;
}

int WRAP(poll)(struct pollfd *fds, nfds_t n, int timeout_ms)
{
    resolve();
    if (!linked() || !(flags & FLAG_VIRTUAL_CLOCK)) return REAL(poll)(fds, n, timeout_ms);
    int r = REAL(poll)(fds, n, 0);
    if (r != 0) return r;
    advance(now_ns, 1);               /* what is due now, after the bytes just written */
    r = REAL(poll)(fds, n, 0);
    if (r != 0 || timeout_ms == 0) return r;
    /* An infinite wait is given 60 virtual seconds: the emulator's run ends long before. */
    int64_t deadline = now_ns + (timeout_ms < 0 ? 60000LL : (int64_t)timeout_ms) * 1000000;
    while (now_ns < deadline) {
        advance(deadline, 1);
        r = REAL(poll)(fds, n, 0);
        if (r != 0) return r;
    }
    return 0;
}

#ifdef VDRONE_PRELOAD
/* Strip O_NONBLOCK from the navboard port (VDRONE_STRIP_NONBLOCK=PATH) at open and fcntl. */
static int strip_fd = -1;

static int is_strip_path(const char *path)
{
    if (!linked() || !(flags & FLAG_STRIP_NONBLOCK)) return 0;
    const char *s = getenv("VDRONE_STRIP_PATH");
    return s && path && strcmp(s, path) == 0;
}

#define DEFINE_OPEN(name)                                                        \
int name(const char *path, int fl, ...)                                          \
{                                                                                \
    static int (*real)(const char *, int, ...);                                  \
    if (!real) real = (int (*)(const char *, int, ...))dlsym(RTLD_NEXT, #name);  \
    mode_t mode = 0;                                                             \
    if (fl & (O_CREAT | O_TMPFILE)) {                                            \
        va_list ap; va_start(ap, fl); mode = va_arg(ap, mode_t); va_end(ap);     \
    }                                                                            \
    int strip = is_strip_path(path);                                             \
    int fd = real(path, strip ? (fl & ~O_NONBLOCK) : fl, mode);                  \
    if (strip && fd >= 0) strip_fd = fd;                                         \
    return fd;                                                                   \
}
DEFINE_OPEN(open)
DEFINE_OPEN(open64)

#define DEFINE_OPENAT(name)                                                          \
int name(int dirfd, const char *path, int fl, ...)                                   \
{                                                                                    \
    static int (*real)(int, const char *, int, ...);                                 \
    if (!real) real = (int (*)(int, const char *, int, ...))dlsym(RTLD_NEXT, #name); \
    mode_t mode = 0;                                                                 \
    if (fl & (O_CREAT | O_TMPFILE)) {                                                \
        va_list ap; va_start(ap, fl); mode = va_arg(ap, mode_t); va_end(ap);         \
    }                                                                                \
    int strip = is_strip_path(path);                                                 \
    int fd = real(dirfd, path, strip ? (fl & ~O_NONBLOCK) : fl, mode);               \
    if (strip && fd >= 0) strip_fd = fd;                                             \
    return fd;                                                                       \
}
DEFINE_OPENAT(openat)
DEFINE_OPENAT(openat64)

#define DEFINE_FCNTL(name)                                                        \
int name(int fd, int cmd, ...)                                                    \
{                                                                                 \
    static int (*real)(int, int, ...);                                            \
    if (!real) real = (int (*)(int, int, ...))dlsym(RTLD_NEXT, #name);            \
    va_list ap; va_start(ap, cmd); long arg = va_arg(ap, long); va_end(ap);       \
    if (cmd == F_SETFL && fd >= 0 && fd == strip_fd) arg &= ~(long)O_NONBLOCK;    \
    return real(fd, cmd, arg);                                                    \
}
DEFINE_FCNTL(fcntl)
DEFINE_FCNTL(fcntl64)
#endif
