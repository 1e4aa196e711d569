/* C consumer of the shared camera: two props (the sponge and Spot) tracked from one synthetic
 * camera, each tracker on its own inference thread; per prop the rotation and position medians
 * against the ground truth of its own path, and the camera's rules (no step on a camera tracker,
 * no prop joining a started scene, the camera freed before its trackers, NULL arguments).
 *
 * usage: camera SPONGE_PROP SPOT_PROP FRAMES MAX_ROT_MEDIAN_DEG MAX_POS_MEDIAN_MM
 * prints "C camera test passed" and one JSON line per prop on success. */
#include "vrprops.h"
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "check.h"

#define MAX_W 64
#define MAX_FRAMES 1000

/* One tracker's errors over the distinct frames it published. */
struct errors {
    double rot[MAX_FRAMES];
    double pos_mm[MAX_FRAMES];
    size_t valid;
    size_t seen;
    uint64_t last_frame;
    int any;
};

static void sample(const VrpTracker *t, struct errors *e) {
    VrpPose pose, truth;
    VrpFrameInfo info;
    float w[MAX_W], tw[MAX_W];
    size_t n = 0, tn = 0;
    if (vrp_tracker_latest(t, &pose, w, MAX_W, &n, &info) != VRP_STATUS_OK) {
        return;
    }
    if (e->any && info.frame == e->last_frame) {
        return;
    }
    e->any = 1;
    e->last_frame = info.frame;
    e->seen++;
    CHECK(info.total_ms >= info.queue_ms && info.arrival_ns <= vrp_clock_now_ns());
    if (!pose.valid || e->valid >= MAX_FRAMES) {
        return;
    }
    if (vrp_tracker_ground_truth(t, info.frame, &truth, tw, MAX_W, &tn) != VRP_STATUS_OK) {
        failures++;
        fprintf(stderr, "no ground truth for frame %llu\n", (unsigned long long)info.frame);
        return;
    }
    double dx = pose.position[0] - truth.position[0], dy = pose.position[1] - truth.position[1],
           dz = pose.position[2] - truth.position[2];
    e->rot[e->valid] = quat_angle_deg(pose.rotation, truth.rotation);
    e->pos_mm[e->valid] = 1000.0 * sqrt(dx * dx + dy * dy + dz * dz);
    e->valid++;
}

static double median(double *v, size_t n) {
    if (n == 0) {
        return INFINITY;
    }
    qsort(v, n, sizeof(double), cmp_double);
    return v[n / 2];
}

int main(int argc, char **argv) {
    if (argc != 6) {
        fprintf(stderr, "usage: %s SPONGE SPOT FRAMES MAX_ROT_MEDIAN_DEG MAX_POS_MEDIAN_MM\n",
                argv[0]);
        return 2;
    }
    unsigned long frames = strtoul(argv[3], NULL, 10);
    double max_rot = atof(argv[4]), max_pos = atof(argv[5]);
    VrpProp *props[2] = {NULL, NULL};
    for (int k = 0; k < 2; k++) {
        CHECK(vrp_prop_load(argv[1 + k], &props[k]) == VRP_STATUS_OK);
    }
    if (!props[0] || !props[1]) {
        return 1;
    }

    /* NULL arguments. */
    VrpSourceDesc d;
    VrpCamera *camera = NULL;
    VrpTracker *t[2] = {NULL, NULL};
    CHECK(vrp_source_desc_default(&d) == VRP_STATUS_OK);
    CHECK(vrp_camera_open(NULL, &camera) == VRP_STATUS_NULL_ARGUMENT);
    CHECK(vrp_camera_open(&d, NULL) == VRP_STATUS_NULL_ARGUMENT);
    CHECK(vrp_tracker_open_on_camera(props[0], NULL, &t[0]) == VRP_STATUS_NULL_ARGUMENT);
    vrp_camera_free(NULL);
    d.kind = 42;
    CHECK(vrp_camera_open(&d, &camera) == VRP_STATUS_INVALID_ARGUMENT && camera == NULL);

    /* Two props, one synthetic camera, lossless (a finite run). */
    CHECK(vrp_source_desc_default(&d) == VRP_STATUS_OK);
    d.seed = 3;
    d.frames = frames;
    CHECK(vrp_camera_open(&d, &camera) == VRP_STATUS_OK && camera != NULL);
    for (int k = 0; k < 2; k++) {
        CHECK(vrp_tracker_open_on_camera(props[k], camera, &t[k]) == VRP_STATUS_OK);
    }
    if (!t[0] || !t[1]) {
        return 1;
    }
    CHECK(vrp_tracker_step(t[0]) == VRP_STATUS_WRONG_STATE);
    /* The camera may go first: its trackers keep it open. */
    vrp_camera_free(camera);
    static struct errors e[2];
    for (int k = 0; k < 2; k++) {
        CHECK(vrp_tracker_start(t[k]) == VRP_STATUS_OK);
    }
    time_t t0 = time(NULL);
    for (;;) {
        sample(t[0], &e[0]);
        sample(t[1], &e[1]);
        int running = vrp_tracker_run_state(t[0]) == VRP_RUN_STATE_RUNNING ||
                      vrp_tracker_run_state(t[1]) == VRP_RUN_STATE_RUNNING;
        if (!running || time(NULL) - t0 > 600) {
            break;
        }
        sleep_ms(1);
    }
    sample(t[0], &e[0]);
    sample(t[1], &e[1]);
    const char *names[2] = {"sponge", "spot"};
    for (int k = 0; k < 2; k++) {
        CHECK(vrp_tracker_run_state(t[k]) == VRP_RUN_STATE_ENDED);
        double rot = median(e[k].rot, e[k].valid), pos = median(e[k].pos_mm, e[k].valid);
        printf("{\"prop\": \"%s\", \"states\": %zu, \"valid\": %zu, \"rotation_median_deg\": %.3f, "
               "\"position_median_mm\": %.3f}\n",
               names[k], e[k].seen, e[k].valid, rot, pos);
        CHECK(e[k].seen >= frames * 8 / 10);
        CHECK(e[k].valid >= e[k].seen * 9 / 10);
        CHECK(rot <= max_rot);
        CHECK(pos <= max_pos);
    }
    for (int k = 0; k < 2; k++) {
        vrp_tracker_free(t[k]);
    }

    /* A started scene takes no new prop. */
    CHECK(vrp_source_desc_default(&d) == VRP_STATUS_OK);
    d.frames = 100000;
    camera = NULL;
    VrpTracker *a = NULL, *late = NULL;
    CHECK(vrp_camera_open(&d, &camera) == VRP_STATUS_OK);
    CHECK(vrp_tracker_open_on_camera(props[0], camera, &a) == VRP_STATUS_OK);
    CHECK(vrp_tracker_start(a) == VRP_STATUS_OK);
    CHECK(vrp_tracker_open_on_camera(props[1], camera, &late) == VRP_STATUS_WRONG_STATE &&
          late == NULL);
    vrp_tracker_free(a);
    vrp_camera_free(camera);
    vrp_prop_free(props[0]);
    vrp_prop_free(props[1]);
    if (failures) {
        fprintf(stderr, "%d checks failed\n", failures);
        return 1;
    }
    printf("C camera test passed\n");
    return 0;
}
