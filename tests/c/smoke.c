/* C consumer of include/vrprops.h: links the cdylib and checks the version and error calls. */
#include "vrprops.h"
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

static const float *cp_dummy(void) {
    static const float z[3] = {0, 0, 0};
    return z;
}

static uint64_t lcg = 88172645463325252ull;
/* Uniform in [0, 1). */
static double uniform(void) {
    lcg ^= lcg << 13;
    lcg ^= lcg >> 7;
    lcg ^= lcg << 17;
    return (double)(lcg >> 11) / 9007199254740992.0;
}
/* About N(0, 1) (Irwin-Hall). */
static double normal(void) {
    double s = 0;
    for (int i = 0; i < 12; i++) s += uniform();
    return s - 6.0;
}
/* v = q * p for the unit quaternion q = (x, y, z, w). */
static void rotate(const double q[4], const double p[3], double v[3]) {
    double x = q[0], y = q[1], z = q[2], w = q[3];
    double t[3] = {2 * (y * p[2] - z * p[1]), 2 * (z * p[0] - x * p[2]), 2 * (x * p[1] - y * p[0])};
    v[0] = p[0] + w * t[0] + (y * t[2] - z * t[1]);
    v[1] = p[1] + w * t[1] + (z * t[0] - x * t[2]);
    v[2] = p[2] + w * t[2] + (x * t[1] - y * t[0]);
}

/* Registration: 100 pairs over a 50 cm working volume (a guided flow moving the prop about),
 * 1 mm noise on each axis, 20% wrong pairs: the camera pose within 2 mm and 0.2 deg. */
static int registration(void) {
    VrpRegistration *r = NULL;
    if (vrp_registration_new(&r) != VRP_STATUS_OK || r == NULL) return 1;
    double q[4] = {0.2, -0.4, 0.1, 0.0};
    q[3] = sqrt(1.0 - q[0] * q[0] - q[1] * q[1] - q[2] * q[2]);
    const double t[3] = {0.3, 1.2, -0.8};
    for (int i = 0; i < 100; i++) {
        double p[3] = {0.5 * (uniform() - 0.5), 0.5 * (uniform() - 0.5), 0.35 + 0.5 * uniform()};
        double w[3];
        rotate(q, p, w);
        int outlier = i % 5 == 0;
        float cp[3], wp[3];
        for (int k = 0; k < 3; k++) {
            double off = outlier ? 0.05 + 0.15 * uniform() : 0.001 * normal();
            cp[k] = (float)p[k];
            wp[k] = (float)(w[k] + t[k] + off);
        }
        if (vrp_registration_add_pair(r, cp, wp) != VRP_STATUS_OK) return 2;
    }
    VrpPose pose;
    float rms = -1;
    if (vrp_registration_solve(r, &pose, &rms) != VRP_STATUS_OK) return 3;
    double dp = 0, dot = 0;
    for (int k = 0; k < 3; k++) dp += (pose.position[k] - t[k]) * (pose.position[k] - t[k]);
    for (int k = 0; k < 4; k++) dot += pose.rotation[k] * q[k];
    double deg = 2.0 * acos(fmin(1.0, fabs(dot))) * 180.0 / 3.14159265358979323846;
    printf("registration: %.2f mm, %.3f deg, rms %.2f mm\n", 1000 * sqrt(dp), deg, 1000 * rms);
    if (!(sqrt(dp) < 0.002 && deg < 0.2 && rms > 0 && rms < 0.003)) return 4;
    /* Bad calls: nothing written. */
    if (vrp_registration_add_pair(r, NULL, cp_dummy()) != VRP_STATUS_NULL_ARGUMENT) return 5;
    vrp_registration_free(r);
    vrp_registration_free(NULL);
    VrpRegistration *few = NULL;
    vrp_registration_new(&few);
    pose.valid = 77;
    if (vrp_registration_solve(few, &pose, &rms) != VRP_STATUS_INVALID_ARGUMENT || pose.valid != 77)
        return 6;
    vrp_registration_free(few);
    return 0;
}

#define CHECK(cond)                                                        \
    do {                                                                   \
        if (!(cond)) {                                                     \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond); \
            return 1;                                                      \
        }                                                                  \
    } while (0)

int main(void) {
    CHECK(vrp_abi_version() == 6 && VRP_ABI_VERSION == 6);
    const char *v = vrp_version();
    CHECK(v != NULL && strlen(v) > 0);

    /* No failure yet on this thread: the message is empty. */
    size_t n = 12345;
    CHECK(vrp_last_error_message(NULL, 0, &n) == VRP_STATUS_BUFFER_TOO_SMALL);
    CHECK(n == 1);
    char buf[16];
    memset(buf, 'x', sizeof buf);
    CHECK(vrp_last_error_message(buf, sizeof buf, &n) == VRP_STATUS_OK);
    CHECK(n == 0 && buf[0] == '\0');
    CHECK(vrp_last_error_message(buf, sizeof buf, NULL) == VRP_STATUS_NULL_ARGUMENT);
    /* A length that is no size (SIZE_MAX): only what the message needs is touched. */
    CHECK(vrp_last_error_message(buf, SIZE_MAX, &n) == VRP_STATUS_OK && n == 0);

    int reg = registration();
    if (reg != 0) {
        fprintf(stderr, "registration check %d failed\n", reg);
        return 1;
    }

    /* Status numbers are part of the ABI. */
    CHECK(VRP_STATUS_OK == 0 && VRP_STATUS_NULL_ARGUMENT == 1 && VRP_STATUS_BUFFER_TOO_SMALL == 2);
    CHECK(VRP_STATUS_INVALID_ARGUMENT == 3 && VRP_STATUS_IO == 4 && VRP_STATUS_FORMAT == 5);
    CHECK(VRP_STATUS_INTERNAL == 99);
    printf("vrprops %s, ABI %u: C smoke test passed\n", v, vrp_abi_version());
    return 0;
}
