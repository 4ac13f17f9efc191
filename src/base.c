/* base.c: what every module uses: status codes, error messages, the clock. */
#define _POSIX_C_SOURCE 200809L
#include <stdarg.h>
#include <stdio.h>
#include <time.h>

#include "internal.h"

nb_status nb_fail(nb_err *err, nb_status s, const char *fmt, ...)
{
    if (err) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
    }
    return s;
}

const char *nb_status_string(nb_status s)
{
    switch (s) {
    case NB_OK: return "ok";
    case NB_ERR_ARG: return "bad argument";
    case NB_ERR_IO: return "input/output error";
    case NB_ERR_FORMAT: return "bad file format";
    case NB_ERR_NOT_FOUND: return "not found";
    case NB_ERR_UNSUPPORTED: return "not supported";
    case NB_ERR_NOMEM: return "out of memory";
    }
    return "unknown status";
}

const char *nb_version(void)
{
    return NB_VERSION;
}

const char *nb_built_with(void)
{
    return NB_BUILT_WITH;
}

double nb_clock_ms(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
}
