#include <stdarg.h>
#include <sys/ioctl.h>
/* GPIO 'p' ioctls answered here (qemu-user refuses them); everything else goes to the kernel */
int __real_ioctl(int fd, unsigned long req, ...);
int __wrap_ioctl(int fd, unsigned long req, ...)
{
    va_list ap;
    va_start(ap, req);
    void *arg = va_arg(ap, void *);
    va_end(ap);
    if (((req >> 8) & 0xff) == 'p') {
        if ((req & 0xff) == 1) {
            ((int *)arg)[1] = 0;
        }
        return 0;
    }
    return __real_ioctl(fd, req, arg);
}
