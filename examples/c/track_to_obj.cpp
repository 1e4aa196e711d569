// A C++ consumer of the vrprops C API: loads a prop, tracks frames of the synthetic source on
// the caller's thread, and writes the prop's mesh as the camera saw it in the last frame (its
// shape deformed by the tracked blend weights, placed by the tracked pose; camera frame,
// metres) as OBJ. Built and run by tests/bindings.rs.
//
//   track_to_obj PROP.vrprop OUT.obj [FRAMES]
#include "vrprops.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

namespace {

// The last error as a string (vrp_last_error_message's two calls: size, then copy).
std::string last_error() {
    size_t n = 0;
    vrp_last_error_message(nullptr, 0, &n);
    std::string s(n, '\0');
    if (n > 0 && vrp_last_error_message(&s[0], n, &n) == VRP_STATUS_OK) {
        s.resize(n);
    }
    return s;
}

bool ok(VrpStatus s, const char *what) {
    if (s != VRP_STATUS_OK) {
        std::fprintf(stderr, "%s: status %d: %s\n", what, static_cast<int>(s), last_error().c_str());
        return false;
    }
    return true;
}

// v = q p q* for the unit quaternion q = (x, y, z, w).
void rotate(const float q[4], const float p[3], float v[3]) {
    const float x = q[0], y = q[1], z = q[2], w = q[3];
    const float t[3] = {2 * (y * p[2] - z * p[1]), 2 * (z * p[0] - x * p[2]), 2 * (x * p[1] - y * p[0])};
    v[0] = p[0] + w * t[0] + (y * t[2] - z * t[1]);
    v[1] = p[1] + w * t[1] + (z * t[0] - x * t[2]);
    v[2] = p[2] + w * t[2] + (x * t[1] - y * t[0]);
}

}  // namespace

int main(int argc, char **argv) {
    if (argc < 3) {
        std::fprintf(stderr, "usage: track_to_obj PROP.vrprop OUT.obj [FRAMES]\n");
        return 2;
    }
    const int frames = argc > 3 ? std::atoi(argv[3]) : 30;
    VrpProp *prop = nullptr;
    if (!ok(vrp_prop_load(argv[1], &prop), "loading the prop")) return 1;

    // The render mesh and its blendshapes.
    VrpMeshCounts c;
    if (!ok(vrp_prop_mesh_counts(prop, &c), "mesh sizes")) return 1;
    std::vector<float> positions(3 * c.vertices);
    std::vector<uint32_t> indices(3 * c.triangles);
    if (!ok(vrp_prop_mesh_copy(prop, positions.data(), nullptr, nullptr, indices.data(), c.vertices, c.triangles),
            "copying the mesh"))
        return 1;
    std::vector<std::vector<float>> deltas(c.morph_targets, std::vector<float>(3 * c.vertices));
    for (size_t k = 0; k < c.morph_targets; k++) {
        if (!ok(vrp_prop_morph_target_copy(prop, static_cast<uint32_t>(k), deltas[k].data(), c.vertices),
                "copying a blendshape"))
            return 1;
    }

    // Track the synthetic source, frame by frame.
    VrpSourceDesc desc;
    if (!ok(vrp_source_desc_default(&desc), "source defaults")) return 1;
    desc.seed = 7;
    desc.frames = static_cast<uint64_t>(frames);
    VrpTracker *tracker = nullptr;
    if (!ok(vrp_tracker_open(prop, &desc, &tracker), "opening the tracker")) return 1;
    for (int i = 0; i < frames; i++) {
        if (!ok(vrp_tracker_step(tracker), "tracking a frame")) return 1;
    }
    VrpPose pose;
    VrpFrameInfo info;
    std::vector<float> weights(c.morph_targets);
    size_t count = 0;
    if (!ok(vrp_tracker_latest(tracker, &pose, weights.data(), weights.size(), &count, &info), "the latest state"))
        return 1;

    // Deformed: the mean plus the weighted targets; posed: rotation, then the centroid.
    std::FILE *out = std::fopen(argv[2], "w");
    if (out == nullptr) {
        std::fprintf(stderr, "cannot write %s\n", argv[2]);
        return 1;
    }
    std::fprintf(out, "# vrprops: frame %llu, valid %d\n", static_cast<unsigned long long>(info.frame), pose.valid);
    for (size_t v = 0; v < c.vertices; v++) {
        float p[3] = {positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]};
        for (size_t k = 0; k < count; k++) {
            for (int a = 0; a < 3; a++) p[a] += weights[k] * deltas[k][3 * v + a];
        }
        float q[3];
        rotate(pose.rotation, p, q);
        std::fprintf(out, "v %.6f %.6f %.6f\n", q[0] + pose.position[0], q[1] + pose.position[1],
                     q[2] + pose.position[2]);
    }
    for (size_t t = 0; t < c.triangles; t++) {
        std::fprintf(out, "f %u %u %u\n", indices[3 * t] + 1, indices[3 * t + 1] + 1, indices[3 * t + 2] + 1);
    }
    std::fclose(out);
    std::printf("wrote %s: %zu vertices, %zu triangles, frame %llu, valid %d, %zu weights\n", argv[2], c.vertices,
                c.triangles, static_cast<unsigned long long>(info.frame), pose.valid, count);
    vrp_tracker_free(tracker);
    vrp_prop_free(prop);
    return 0;
}
