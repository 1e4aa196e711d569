/* C consumer of include/vrprops.h: links the cdylib and checks the version and error calls. */
#include "vrprops.h"
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#define CHECK(cond)                                                        \
    do {                                                                   \
        if (!(cond)) {                                                     \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond); \
            return 1;                                                      \
        }                                                                  \
    } while (0)

int main(void) {
    CHECK(vrp_abi_version() == 3 && VRP_ABI_VERSION == 3);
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

    /* Status numbers are part of the ABI. */
    CHECK(VRP_STATUS_OK == 0 && VRP_STATUS_NULL_ARGUMENT == 1 && VRP_STATUS_BUFFER_TOO_SMALL == 2);
    CHECK(VRP_STATUS_INVALID_ARGUMENT == 3 && VRP_STATUS_IO == 4 && VRP_STATUS_FORMAT == 5);
    CHECK(VRP_STATUS_INTERNAL == 99);
    printf("vrprops %s, ABI %u: C smoke test passed\n", v, vrp_abi_version());
    return 0;
}
