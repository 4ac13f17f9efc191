/* numbers.c: the command line's one reader of numbers, and the lists of
 * them that perf/'s options take ("1,2,5-7", "0,0.5,1", "640x480,1280x720"):
 * every option's number goes through nb_cli_number (cli.h has the rules).
 * No state.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"

const char *nb_cli_number(const char *s, int whole, double *out)
{
    const char *p = s;
    p += *p == '+' || *p == '-';
    const char *digits = p;
    while (*p >= '0' && *p <= '9')
        p++;
    int any = p > digits;
    if (!whole && *p == '.') {
        const char *frac = ++p;
        while (*p >= '0' && *p <= '9')
            p++;
        any |= p > frac;
    }
    if (!any)
        return s;
    if (!whole && (*p == 'e' || *p == 'E')) {
        const char *e = p + 1;
        e += *e == '+' || *e == '-';
        const char *ed = e;
        while (*e >= '0' && *e <= '9')
            e++;
        if (e > ed)
            p = e;
    }
    /* the span is plain decimal: strtod reads just it (no hex, no inf, no
     * spaces); an underflow (a denormal, or 0) is a number, an overflow
     * is not finite */
    char buf[128];
    if ((size_t)(p - s) >= sizeof buf)
        return s;
    memcpy(buf, s, (size_t)(p - s));
    buf[p - s] = '\0';
    errno = 0;
    const double x = strtod(buf, NULL);
    if (!isfinite(x) || (whole && fabs(x) > 9007199254740992.0))
        return s;
    *out = x;
    return p;
}

int nb_cli_int_list(const char *s, int *out, int max)
{
    int n = 0;
    while (*s) {
        double x, y;
        const char *end = nb_cli_number(s, 1, &x);
        if (end == s || *s == '-' || *s == '+' || x > INT_MAX)
            return -1;
        long a = (long)x, b = a;
        if (*end == '-') {
            const char *from = end + 1;
            end = nb_cli_number(from, 1, &y);
            if (end == from || *from == '-' || *from == '+' || y < a || y > INT_MAX)
                return -1;
            b = (long)y;
        }
        if (*end && *end != ',')
            return -1;
        for (long v = a; v <= b; v++) {
            if (n == max || v > INT_MAX)
                return -1;
            out[n++] = (int)v;
        }
        s = *end ? end + 1 : end;
    }
    return n > 0 ? n : -1;
}

int nb_cli_int_list_in(const char *s, int *out, int max, int lo, int hi)
{
    const int n = nb_cli_int_list(s, out, max);
    for (int i = 0; i < n; i++)
        if (out[i] < lo || out[i] > hi)
            return -1;
    return n;
}

int nb_cli_real_list(const char *s, double *out, int max)
{
    int n = 0;
    while (*s) {
        double v = 0;
        const char *end = nb_cli_number(s, 0, &v);
        if (end == s || !(v >= 0) || (*end && *end != ',') || n == max)
            return -1;
        out[n++] = v;
        s = *end ? end + 1 : end;
    }
    return n > 0 ? n : -1;
}

int nb_cli_size_list(const char *s, int (*out)[2], int max)
{
    int n = 0;
    while (*s) {
        double w = 0, h = 0;
        const char *end = nb_cli_number(s, 1, &w);
        if (end == s || *end != 'x')
            return -1;
        const char *hs = end + 1;
        end = nb_cli_number(hs, 1, &h);
        if (end == hs || (*end && *end != ',') || n == max || w < 1 || h < 1 || w > NB_SIZE_MAX ||
            h > NB_SIZE_MAX)
            return -1;
        out[n][0] = (int)w, out[n][1] = (int)h;
        n++;
        s = *end ? end + 1 : end;
    }
    return n > 0 ? n : -1;
}
