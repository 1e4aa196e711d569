/* What the C test programs share: a failure count with CHECK, the angle between two
 * quaternions, a qsort comparator for doubles, and a sleep. Include after the system headers
 * <math.h>, <stdio.h> and <time.h>. */
#ifndef VRPROPS_TEST_CHECK_H
#define VRPROPS_TEST_CHECK_H

static int failures = 0;

#define CHECK(cond)                                                                   \
    do {                                                                              \
        if (!(cond)) {                                                                \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond);  \
            failures++;                                                               \
        }                                                                             \
    } while (0)

/* The angle between two unit quaternions [x, y, z, w], degrees. */
static inline double quat_angle_deg(const float a[4], const float b[4]) {
    double d = fabs((double)a[0] * b[0] + (double)a[1] * b[1] + (double)a[2] * b[2] +
                    (double)a[3] * b[3]);
    if (d > 1.0) {
        d = 1.0;
    }
    return 2.0 * acos(d) * 180.0 / 3.14159265358979323846;
}

static inline int cmp_double(const void *x, const void *y) {
    double a = *(const double *)x, b = *(const double *)y;
    return (a > b) - (a < b);
}

static inline void sleep_ms(long ms) {
    struct timespec ts;
    ts.tv_sec = ms / 1000;
    ts.tv_nsec = (ms % 1000) * 1000000L;
    nanosleep(&ts, NULL);
}

#endif
