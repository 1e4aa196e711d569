/* C consumer of the tracker API: loads a prop built by the pipeline, tracks the synthetic source
 * for 300 frames on the background thread, checks rotation and weight errors against the
 * ground truth, and calls every function with bad arguments.
 *
 * usage: tracker PROP_DIR BAD_VERSION_PROP_DIR IMAGE_FOLDER MAX_ROT_MEDIAN_DEG MAX_WEIGHT_MAE [FRAMES]
 * (FRAMES: 300 by default, at most 300; fewer for a run under valgrind)
 * prints "C tracker test passed" and a JSON summary line on success. */
#include "vrprops.h"
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "check.h"

static void last_error(char *buf, size_t len) {
    size_t n = 0;
    if (vrp_last_error_message(buf, len, &n) != VRP_STATUS_OK) {
        buf[0] = '\0';
    }
}

#define MAX_W 64
#define FRAMES 300

int main(int argc, char **argv) {
    char msg[1024];
    if (argc != 6 && argc != 7) {
        fprintf(stderr, "usage: %s PROP BAD_PROP IMAGES MAX_ROT_MEDIAN_DEG MAX_WEIGHT_MAE\n",
                argv[0]);
        return 2;
    }
    double max_rot = atof(argv[4]);
    double max_wmae = atof(argv[5]);
    int frames = argc == 7 ? atoi(argv[6]) : FRAMES;
    if (frames < 1 || frames > FRAMES) {
        fprintf(stderr, "FRAMES must be in 1..=%d\n", FRAMES);
        return 2;
    }

    /* --- prop loading: bad arguments --- */
    VrpProp *prop = NULL;
    CHECK(vrp_prop_load(NULL, &prop) == VRP_STATUS_NULL_ARGUMENT && prop == NULL);
    CHECK(vrp_prop_load(argv[1], NULL) == VRP_STATUS_NULL_ARGUMENT);
    CHECK(vrp_prop_load("/nonexistent/x.vrprop", &prop) == VRP_STATUS_IO && prop == NULL);
    last_error(msg, sizeof msg);
    CHECK(strstr(msg, "prop.json") != NULL);
    CHECK(vrp_prop_load(argv[2], &prop) == VRP_STATUS_FORMAT && prop == NULL);
    last_error(msg, sizeof msg);
    CHECK(strstr(msg, "version") != NULL);
    vrp_prop_free(NULL);

    CHECK(vrp_prop_load(argv[1], &prop) == VRP_STATUS_OK && prop != NULL);
    if (prop == NULL) {
        return 1;
    }
    uint32_t nw = vrp_prop_blendshape_count(prop);
    CHECK(vrp_prop_blendshape_count(NULL) == 0);
    CHECK(nw % 2 == 0 && nw <= MAX_W);
    size_t len = 0;
    char name[64];
    if (nw > 0) {
        CHECK(vrp_prop_blendshape_name(prop, 0, name, 2, &len) == VRP_STATUS_BUFFER_TOO_SMALL);
        CHECK(len == strlen("pc1+") + 1);
        CHECK(vrp_prop_blendshape_name(prop, 0, NULL, 0, &len) == VRP_STATUS_BUFFER_TOO_SMALL);
        CHECK(vrp_prop_blendshape_name(prop, 0, name, sizeof name, &len) == VRP_STATUS_OK);
        CHECK(strcmp(name, "pc1+") == 0 && len == 4);
        CHECK(vrp_prop_blendshape_name(prop, 1, name, sizeof name, &len) == VRP_STATUS_OK);
        CHECK(strcmp(name, "pc1-") == 0);
    }
    CHECK(vrp_prop_blendshape_name(prop, nw, name, sizeof name, &len) ==
          VRP_STATUS_INVALID_ARGUMENT);
    CHECK(vrp_prop_blendshape_name(NULL, 0, name, sizeof name, &len) == VRP_STATUS_NULL_ARGUMENT);
    CHECK(vrp_prop_blendshape_name(prop, 0, name, sizeof name, NULL) == VRP_STATUS_NULL_ARGUMENT);
    CHECK(vrp_prop_name(prop, name, sizeof name, &len) == VRP_STATUS_OK && len > 0);
    CHECK(vrp_prop_name(prop, name, SIZE_MAX, &len) == VRP_STATUS_OK && len > 0);
    CHECK(vrp_prop_name(NULL, name, sizeof name, &len) == VRP_STATUS_NULL_ARGUMENT);

    /* --- tracker opening: bad arguments --- */
    VrpSourceDesc desc;
    CHECK(vrp_source_desc_default(NULL) == VRP_STATUS_NULL_ARGUMENT);
    CHECK(vrp_source_desc_default(&desc) == VRP_STATUS_OK);
    CHECK(desc.kind == VRP_SOURCE_KIND_SYNTHETIC && desc.every == 1);
    /* One ONNX Runtime thread: the tracker leaves the engine's other cores alone. */
    CHECK(desc.threads == 1);
    CHECK(desc.depth_fit == -1 && desc.fit_points == 0);
    CHECK(desc.execution_provider == VRP_EXECUTION_PROVIDER_CPU);
    CHECK(desc.white_balance == 1);
    VrpTracker *tr = NULL;
    CHECK(vrp_tracker_open(NULL, &desc, &tr) == VRP_STATUS_NULL_ARGUMENT && tr == NULL);
    CHECK(vrp_tracker_open(prop, NULL, &tr) == VRP_STATUS_NULL_ARGUMENT);
    CHECK(vrp_tracker_open(prop, &desc, NULL) == VRP_STATUS_NULL_ARGUMENT);
    desc.kind = 99;
    CHECK(vrp_tracker_open(prop, &desc, &tr) == VRP_STATUS_INVALID_ARGUMENT && tr == NULL);
    desc.kind = VRP_SOURCE_KIND_IMAGES;
    desc.path = NULL;
    CHECK(vrp_tracker_open(prop, &desc, &tr) == VRP_STATUS_NULL_ARGUMENT && tr == NULL);
    desc.path = "/nonexistent/frames";
    CHECK(vrp_tracker_open(prop, &desc, &tr) == VRP_STATUS_IO && tr == NULL);
    last_error(msg, sizeof msg);
    CHECK(strstr(msg, "intrinsics.json") != NULL);
    vrp_tracker_free(NULL);
    CHECK(vrp_tracker_start(NULL) == VRP_STATUS_NULL_ARGUMENT);
    CHECK(vrp_tracker_stop(NULL) == VRP_STATUS_NULL_ARGUMENT);
    CHECK(vrp_tracker_step(NULL) == VRP_STATUS_NULL_ARGUMENT);
    CHECK(vrp_tracker_run_state(NULL) == VRP_RUN_STATE_STOPPED);

    /* --- execution providers: an unknown number refused; CUDA, which the CPU-only ONNX
     * Runtime library lacks, falls back to the CPU and says why --- */
    desc.path = argv[3];
    desc.execution_provider = 7;
    CHECK(vrp_tracker_open(prop, &desc, &tr) == VRP_STATUS_INVALID_ARGUMENT && tr == NULL);
    desc.execution_provider = VRP_EXECUTION_PROVIDER_CPU;
    desc.white_balance = 2;
    CHECK(vrp_tracker_open(prop, &desc, &tr) == VRP_STATUS_INVALID_ARGUMENT && tr == NULL);
    last_error(msg, sizeof msg);
    CHECK(strstr(msg, "white_balance") != NULL);
    desc.white_balance = 1;
    desc.execution_provider = VRP_EXECUTION_PROVIDER_CUDA;
    CHECK(vrp_tracker_open(prop, &desc, &tr) == VRP_STATUS_OK && tr != NULL);
    if (tr != NULL) {
        int32_t used = -1;
        size_t note_len = 0;
        char note[1024];
        CHECK(vrp_tracker_execution_provider(tr, &used) == VRP_STATUS_OK);
        CHECK(vrp_tracker_execution_provider(tr, NULL) == VRP_STATUS_NULL_ARGUMENT);
        CHECK(vrp_tracker_provider_note(tr, note, sizeof note, &note_len) == VRP_STATUS_OK);
        if (used == VRP_EXECUTION_PROVIDER_CPU) {
            CHECK(strstr(note, "CUDAExecutionProvider") != NULL && note_len > 0);
            printf("CUDA asked for, CPU used: %s\n", note);
        } else {
            CHECK(used == VRP_EXECUTION_PROVIDER_CUDA && note_len == 0);
        }
        CHECK(vrp_tracker_step(tr) == VRP_STATUS_OK);
        vrp_tracker_free(tr);
        tr = NULL;
    }
    CHECK(vrp_tracker_execution_provider(NULL, NULL) == VRP_STATUS_NULL_ARGUMENT);
    desc.execution_provider = VRP_EXECUTION_PROVIDER_CPU;

    /* --- the image folder: stepping on the caller's thread, no ground truth --- */
    CHECK(vrp_tracker_open(prop, &desc, &tr) == VRP_STATUS_OK && tr != NULL);
    if (tr != NULL) {
        VrpPose pose;
        float w[MAX_W];
        size_t count = 0;
        VrpFrameInfo info;
        CHECK(vrp_tracker_latest(tr, &pose, w, MAX_W, &count, &info) == VRP_STATUS_NO_FRAME);
        int steps = 0;
        VrpStatus s;
        while ((s = vrp_tracker_step(tr)) == VRP_STATUS_OK) {
            steps++;
        }
        CHECK(s == VRP_STATUS_END_OF_STREAM);
        CHECK(steps > 0);
        CHECK(vrp_tracker_latest(tr, &pose, w, MAX_W, &count, &info) == VRP_STATUS_OK);
        CHECK(info.frame == (uint64_t)(steps - 1) && info.processed == (uint64_t)steps);
        CHECK(info.has_depth == 1);
        CHECK(info.age_s >= 0.0 && info.age_s < 0.5);
        /* Poses at display time on the library's clock: a frame ahead as measured, far ahead
         * not valid. */
        {
            VrpPose now_pose, ahead;
            VrpFrameInfo ai;
            uint64_t t = vrp_clock_now_ns();
            CHECK(vrp_tracker_latest(tr, &now_pose, w, MAX_W, &count, NULL) == VRP_STATUS_OK);
            CHECK(vrp_tracker_latest_at(tr, t + 33000000u, &ahead, w, MAX_W, &count, &ai) ==
                  VRP_STATUS_OK);
            CHECK(ahead.valid == now_pose.valid);
            CHECK(vrp_tracker_latest_at(tr, t + 2000000000u, &ahead, w, MAX_W, &count, &ai) ==
                  VRP_STATUS_OK);
            CHECK(ahead.valid == 0 && ai.status == VRP_TRACK_STATUS_STALE);
            CHECK(vrp_tracker_latest_at(NULL, t, &ahead, w, MAX_W, &count, &ai) ==
                  VRP_STATUS_NULL_ARGUMENT);
        }
        CHECK(vrp_tracker_ground_truth(tr, 0, &pose, w, MAX_W, &count) ==
              VRP_STATUS_NOT_AVAILABLE);
        /* No news for over 0.5 s: the last pose as it was, reported stale and not valid. */
        sleep_ms(600);
        CHECK(vrp_tracker_latest(tr, &pose, w, MAX_W, &count, &info) == VRP_STATUS_OK);
        CHECK(info.status == VRP_TRACK_STATUS_STALE && pose.valid == 0 && info.age_s > 0.5);
        vrp_tracker_free(tr);
        tr = NULL;
    }

    /* --- a camera far slower than its timeout: stop and free return within their bound --- */
    CHECK(vrp_source_desc_default(&desc) == VRP_STATUS_OK);
    desc.seed = 5;
    desc.fps = 0.01f;
    desc.realtime = 1;
    CHECK(vrp_tracker_open(prop, &desc, &tr) == VRP_STATUS_OK && tr != NULL);
    if (tr != NULL) {
        CHECK(vrp_tracker_start(tr) == VRP_STATUS_OK);
        sleep_ms(1000);
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        VrpStatus s = vrp_tracker_stop(tr);
        vrp_tracker_free(tr);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        double took = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
        CHECK(s == VRP_STATUS_OK);
        CHECK(took < 2.5);
        tr = NULL;
    }

    /* --- the synthetic source on the background thread --- */
    CHECK(vrp_source_desc_default(&desc) == VRP_STATUS_OK);
    desc.seed = 7;
    desc.frames = (uint64_t)frames;
    CHECK(vrp_tracker_open(prop, &desc, &tr) == VRP_STATUS_OK && tr != NULL);
    /* The tracker keeps its prop alive. */
    vrp_prop_free(prop);
    prop = NULL;
    if (tr == NULL) {
        return 1;
    }
    CHECK(vrp_tracker_start(tr) == VRP_STATUS_OK);
    CHECK(vrp_tracker_start(tr) == VRP_STATUS_WRONG_STATE);
    CHECK(vrp_tracker_step(tr) == VRP_STATUS_WRONG_STATE);
    double rot_err[FRAMES];
    double w_err_sum = 0.0, w_zero_sum = 0.0;
    int seen = 0;
    uint64_t last = (uint64_t)-1;
    clock_t c0 = clock();
    for (int spins = 0; spins < 600000; spins++) {
        VrpPose pose, truth;
        float w[MAX_W], wt[MAX_W];
        size_t count = 0, tcount = 0;
        VrpFrameInfo info;
        VrpStatus s = vrp_tracker_latest(tr, &pose, w, MAX_W, &count, &info);
        if (s == VRP_STATUS_OK && info.frame != last && seen < frames) {
            last = info.frame;
            CHECK(count == nw);
            CHECK(vrp_tracker_ground_truth(tr, info.frame, &truth, wt, MAX_W, &tcount) ==
                  VRP_STATUS_OK);
            CHECK(tcount == count);
            if (pose.valid) {
                rot_err[seen++] = quat_angle_deg(pose.rotation, truth.rotation);
                for (size_t i = 0; i < count; i++) {
                    CHECK(w[i] >= 0.0f && w[i] <= 1.0f);
                    w_err_sum += fabs((double)w[i] - wt[i]);
                    w_zero_sum += fabs((double)wt[i]);
                }
            }
        } else if (s != VRP_STATUS_OK) {
            CHECK(s == VRP_STATUS_NO_FRAME);
        }
        int rs = vrp_tracker_run_state(tr);
        if (rs == VRP_RUN_STATE_ENDED || rs == VRP_RUN_STATE_FAILED) {
            break;
        }
        sleep_ms(1);
    }
    double cpu_s = (double)(clock() - c0) / CLOCKS_PER_SEC;
    CHECK(vrp_tracker_run_state(tr) == VRP_RUN_STATE_ENDED);
    {
        VrpPose pose;
        float w[MAX_W];
        size_t count = 0;
        VrpFrameInfo info;
        CHECK(vrp_tracker_latest(tr, &pose, w, MAX_W, &count, &info) == VRP_STATUS_OK);
        /* Recordings and generated frames are read without loss. */
        CHECK(info.processed == (uint64_t)frames && info.dropped == 0 &&
              info.frame == (uint64_t)frames - 1);
        CHECK(info.run_state == VRP_RUN_STATE_ENDED);
        /* Bad arguments on a live tracker: nothing written on failure. */
        size_t c2 = 12345;
        pose.valid = 77;
        if (nw > 0) {
            CHECK(vrp_tracker_latest(tr, &pose, w, nw - 1, &c2, NULL) ==
                  VRP_STATUS_BUFFER_TOO_SMALL);
            CHECK(c2 == nw && pose.valid == 77);
            CHECK(vrp_tracker_latest(tr, &pose, NULL, MAX_W, &c2, NULL) ==
                  VRP_STATUS_NULL_ARGUMENT);
        }
        CHECK(vrp_tracker_latest(tr, NULL, w, MAX_W, &c2, NULL) == VRP_STATUS_NULL_ARGUMENT);
        CHECK(vrp_tracker_latest(tr, &pose, w, MAX_W, NULL, NULL) == VRP_STATUS_NULL_ARGUMENT);
        CHECK(vrp_tracker_latest(NULL, &pose, w, MAX_W, &c2, NULL) == VRP_STATUS_NULL_ARGUMENT);
        CHECK(vrp_tracker_ground_truth(tr, 0, NULL, w, MAX_W, &c2) == VRP_STATUS_NULL_ARGUMENT);
        CHECK(vrp_tracker_error_message(tr, msg, sizeof msg, &len) == VRP_STATUS_OK && len == 0);
        CHECK(vrp_tracker_error_message(tr, msg, sizeof msg, NULL) == VRP_STATUS_NULL_ARGUMENT);
    }
    CHECK(vrp_tracker_stop(tr) == VRP_STATUS_OK);
    CHECK(vrp_tracker_stop(tr) == VRP_STATUS_OK);
    CHECK(vrp_tracker_step(tr) == VRP_STATUS_END_OF_STREAM);
    last_error(msg, sizeof msg);
    CHECK(strstr(msg, "end of stream") != NULL);
    vrp_tracker_free(tr);

    CHECK(seen > frames / 2);
    qsort(rot_err, (size_t)seen, sizeof rot_err[0], cmp_double);
    double med = seen > 0 ? rot_err[seen / 2] : 1e9;
    double p90 = seen > 0 ? rot_err[(seen * 9) / 10] : 1e9;
    double w_mae = nw > 0 && seen > 0 ? w_err_sum / (seen * (double)nw) : 0.0;
    double w_zero = nw > 0 && seen > 0 ? w_zero_sum / (seen * (double)nw) : 0.0;
    printf("{\"frames_sampled\": %d, \"rotation_median_deg\": %.2f, \"rotation_p90_deg\": %.2f, "
           "\"weight_mae\": %.4f, \"weight_mae_of_zero_weights\": %.4f, \"process_cpu_s\": %.2f}\n",
           seen, med, p90, w_mae, w_zero, cpu_s);
    CHECK(med < max_rot);
    CHECK(nw == 0 || w_mae < max_wmae);
    if (failures == 0) {
        printf("C tracker test passed\n");
        return 0;
    }
    fprintf(stderr, "%d checks failed\n", failures);
    return 1;
}
