/* Writes a RealSense recording (.db3) of given RGB-D frames with librealsense's software device
 * and recorder: the test-only way to make a real recording without a camera. No librealsense
 * headers are needed: the few declarations are written out below (from librealsense 2.5x
 * include/librealsense2/h/rs_types.h, rs_sensor.h, rs_frame.h, rs_device.h,
 * rs_record_playback.h, rs_internal.h).
 *
 *   cc -o rs_record rs_record.c $(pkg-config --libs realsense2) -Wl,-rpath,LIBDIR
 *   ./rs_record frames.raw out.db3
 *
 * frames.raw (little-endian): "VRPRAW02", u32 width, height, count, fps; f32 fx, fy, ppx, ppy,
 * depth_units (the colour camera); u32 depth width, height; f32 depth fx, fy, ppx, ppy; then
 * per frame: f64 timestamp (ms), RGB8 pixels (3*w*h), Z16 depth (2*dw*dh).
 *
 * A colour stream (RGB8) and a depth stream (Z16) with identity depth->colour extrinsics. With
 * the same size and intrinsics this is how depth already aligned to colour looks (what
 * rs2::align(RS2_STREAM_COLOR) produces); with other depth intrinsics a reader must align. Two sensors named like a D400's ("Stereo Module" with
 * the depth units, "RGB Camera"), so playback restores a depth sensor and a colour sensor.
 * Each frame carries ACTUAL_FPS metadata, without which the pipeline does not pair the streams.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <stdint.h>
#include <unistd.h>

typedef struct rs2_error rs2_error;
typedef struct rs2_device rs2_device;
typedef struct rs2_sensor rs2_sensor;
typedef struct rs2_sensor_list rs2_sensor_list;
typedef struct rs2_stream_profile rs2_stream_profile;
typedef struct rs2_stream_profile_list rs2_stream_profile_list;
typedef struct rs2_frame rs2_frame;

/* enum values (stable across 2.5x; checked at run time with the *_to_string functions) */
enum { RS2_STREAM_DEPTH = 1, RS2_STREAM_COLOR = 2 };
enum { RS2_FORMAT_Z16 = 1, RS2_FORMAT_RGB8 = 5 };
enum { RS2_DISTORTION_NONE = 0 };
enum { RS2_TIMESTAMP_DOMAIN_HARDWARE_CLOCK = 0 };
enum { RS2_OPTION_DEPTH_UNITS = 28 };
enum { RS2_CAMERA_INFO_NAME = 0, RS2_CAMERA_INFO_SERIAL_NUMBER = 1 };
enum { RS2_FRAME_METADATA_ACTUAL_FPS = 10 };   /* value: fps * 1000 */

typedef struct rs2_intrinsics {
    int width, height;
    float ppx, ppy, fx, fy;
    int model;            /* rs2_distortion */
    float coeffs[5];
} rs2_intrinsics;

typedef struct rs2_extrinsics {
    float rotation[9];    /* column-major 3x3 */
    float translation[3]; /* metres */
} rs2_extrinsics;

typedef struct rs2_video_stream {
    int type;             /* rs2_stream */
    int index, uid, width, height, fps, bpp;
    int fmt;              /* rs2_format */
    rs2_intrinsics intrinsics;
} rs2_video_stream;

typedef struct rs2_software_video_frame {
    void *pixels;
    void (*deleter)(void *);
    int stride, bpp;
    double timestamp;     /* rs2_time_t, milliseconds */
    int domain;           /* rs2_timestamp_domain */
    int frame_number;
    const rs2_stream_profile *profile;
    float depth_units;    /* added in 2.5x: the struct is passed BY VALUE, so leaving this out
                             makes the library read stack garbage (recorded depth_units=255) */
} rs2_software_video_frame;

int rs2_get_api_version(rs2_error **e);
const char *rs2_get_error_message(const rs2_error *e);
const char *rs2_get_failed_function(const rs2_error *e);
void rs2_free_error(rs2_error *e);
const char *rs2_option_to_string(int option);
const char *rs2_format_to_string(int format);
const char *rs2_stream_to_string(int stream);

rs2_device *rs2_create_software_device(rs2_error **e);
rs2_sensor *rs2_software_device_add_sensor(rs2_device *dev, const char *name, rs2_error **e);
void rs2_software_device_register_info(rs2_device *dev, int info, const char *val, rs2_error **e);
rs2_stream_profile *rs2_software_sensor_add_video_stream_ex(rs2_sensor *s, rs2_video_stream vs,
                                                            int is_default, rs2_error **e);
void rs2_software_sensor_add_read_only_option(rs2_sensor *s, int option, float val, rs2_error **e);
void rs2_software_sensor_on_video_frame(rs2_sensor *s, rs2_software_video_frame f, rs2_error **e);
void rs2_software_sensor_set_metadata(rs2_sensor *s, int key, long long value, rs2_error **e);
void rs2_register_extrinsics(const rs2_stream_profile *from, const rs2_stream_profile *to,
                             rs2_extrinsics extrin, rs2_error **e);

rs2_device *rs2_create_record_device_ex(const rs2_device *dev, const char *file,
                                        int compression_enabled, rs2_error **e);
rs2_sensor_list *rs2_query_sensors(const rs2_device *dev, rs2_error **e);
int rs2_get_sensors_count(const rs2_sensor_list *l, rs2_error **e);
rs2_sensor *rs2_create_sensor(const rs2_sensor_list *l, int index, rs2_error **e);
void rs2_delete_sensor_list(rs2_sensor_list *l);
void rs2_delete_sensor(rs2_sensor *s);
rs2_stream_profile_list *rs2_get_stream_profiles(rs2_sensor *s, rs2_error **e);
int rs2_get_stream_profiles_count(const rs2_stream_profile_list *l, rs2_error **e);
const rs2_stream_profile *rs2_get_stream_profile(const rs2_stream_profile_list *l, int i, rs2_error **e);
void rs2_delete_stream_profiles_list(rs2_stream_profile_list *l);
void rs2_open_multiple(rs2_sensor *s, const rs2_stream_profile **profiles, int count, rs2_error **e);
void rs2_start(const rs2_sensor *s, void (*on_frame)(rs2_frame *, void *), void *user, rs2_error **e);
void rs2_stop(const rs2_sensor *s, rs2_error **e);
void rs2_close(const rs2_sensor *s, rs2_error **e);
void rs2_release_frame(rs2_frame *f);
void rs2_delete_device(rs2_device *dev);


static void check(rs2_error *e, const char *what)
{
    if (e) {
        fprintf(stderr, "%s: %s (in %s)\n", what, rs2_get_error_message(e), rs2_get_failed_function(e));
        rs2_free_error(e);
        exit(1);
    }
}

static int delivered;
static void on_frame(rs2_frame *f, void *user) { (void)user; delivered++; rs2_release_frame(f); }

static void read_exact(FILE *f, void *buf, size_t n, const char *what)
{
    if (fread(buf, 1, n, f) != n) {
        fprintf(stderr, "frames file: short read (%s)\n", what);
        exit(1);
    }
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: %s FRAMES.raw OUT.db3\n", argv[0]);
        return 2;
    }
    FILE *in = fopen(argv[1], "rb");
    if (!in) {
        perror(argv[1]);
        return 1;
    }
    char magic[8];
    uint32_t hdr[4], dhdr[2];
    float k[5], dk[4];
    read_exact(in, magic, 8, "magic");
    if (memcmp(magic, "VRPRAW02", 8) != 0) {
        fprintf(stderr, "%s: not a VRPRAW02 frames file\n", argv[1]);
        return 1;
    }
    read_exact(in, hdr, sizeof hdr, "header");
    read_exact(in, k, sizeof k, "intrinsics");
    read_exact(in, dhdr, sizeof dhdr, "depth size");
    read_exact(in, dk, sizeof dk, "depth intrinsics");
    const int W = (int)hdr[0], H = (int)hdr[1], n = (int)hdr[2], FPS = (int)hdr[3];
    const int DW = (int)dhdr[0], DH = (int)dhdr[1];
    if (W <= 0 || H <= 0 || W > 4096 || H > 4096 || DW <= 0 || DH <= 0 || DW > 4096 ||
        DH > 4096 || FPS <= 0 || FPS > 1000) {
        fprintf(stderr, "bad header %dx%d depth %dx%d @%d\n", W, H, DW, DH, FPS);
        return 1;
    }
    const char *out = argv[2];
    rs2_error *e = NULL;

    int api = rs2_get_api_version(&e);
    check(e, "rs2_get_api_version");
    if (strcmp(rs2_option_to_string(RS2_OPTION_DEPTH_UNITS), "Depth Units") ||
        strcmp(rs2_format_to_string(RS2_FORMAT_RGB8), "RGB8") ||
        strcmp(rs2_format_to_string(RS2_FORMAT_Z16), "Z16") ||
        strcmp(rs2_stream_to_string(RS2_STREAM_COLOR), "Color") ||
        strcmp(rs2_stream_to_string(RS2_STREAM_DEPTH), "Depth")) {
        fprintf(stderr, "enum values differ from this library's\n");
        return 1;
    }

    rs2_device *dev = rs2_create_software_device(&e);
    check(e, "create_software_device");
    rs2_software_device_register_info(dev, RS2_CAMERA_INFO_NAME, "vrprops synthetic RGB-D", &e);
    check(e, "register_info name");
    rs2_software_device_register_info(dev, RS2_CAMERA_INFO_SERIAL_NUMBER, "000000000001", &e);
    check(e, "register_info serial");
    rs2_sensor *dsens = rs2_software_device_add_sensor(dev, "Stereo Module", &e);
    check(e, "add depth sensor");
    rs2_sensor *csens = rs2_software_device_add_sensor(dev, "RGB Camera", &e);
    check(e, "add colour sensor");

    rs2_intrinsics kin = { W, H, k[2], k[3], k[0], k[1], RS2_DISTORTION_NONE, {0, 0, 0, 0, 0} };
    rs2_intrinsics dkin = { DW, DH, dk[2], dk[3], dk[0], dk[1], RS2_DISTORTION_NONE, {0, 0, 0, 0, 0} };
    rs2_video_stream ds = { RS2_STREAM_DEPTH, 0, 1, DW, DH, FPS, 2, RS2_FORMAT_Z16, dkin };
    rs2_video_stream cs = { RS2_STREAM_COLOR, 0, 2, W, H, FPS, 3, RS2_FORMAT_RGB8, kin };
    rs2_stream_profile *dp = rs2_software_sensor_add_video_stream_ex(dsens, ds, 1, &e);
    check(e, "add depth stream");
    rs2_stream_profile *cp = rs2_software_sensor_add_video_stream_ex(csens, cs, 1, &e);
    check(e, "add colour stream");
    rs2_extrinsics identity = { {1, 0, 0, 0, 1, 0, 0, 0, 1}, {0, 0, 0} };
    rs2_register_extrinsics(dp, cp, identity, &e);
    check(e, "register_extrinsics");
    rs2_software_sensor_add_read_only_option(dsens, RS2_OPTION_DEPTH_UNITS, k[4], &e);
    check(e, "depth units");

    rs2_device *rec = rs2_create_record_device_ex(dev, out, 0, &e);
    check(e, "create_record_device_ex");
    rs2_sensor_list *sl = rs2_query_sensors(rec, &e);
    check(e, "query_sensors");
    int ns = rs2_get_sensors_count(sl, &e);
    check(e, "sensors count");
    rs2_sensor *rsens[2];
    rs2_stream_profile_list *pls[2];
    for (int s = 0; s < ns && s < 2; s++) {
        rsens[s] = rs2_create_sensor(sl, s, &e);
        check(e, "create_sensor");
        pls[s] = rs2_get_stream_profiles(rsens[s], &e);
        check(e, "get_stream_profiles");
        int np = rs2_get_stream_profiles_count(pls[s], &e);
        check(e, "profiles count");
        const rs2_stream_profile *profiles[8];
        for (int j = 0; j < np && j < 8; j++) {
            profiles[j] = rs2_get_stream_profile(pls[s], j, &e);
            check(e, "get_stream_profile");
        }
        rs2_open_multiple(rsens[s], profiles, np < 8 ? np : 8, &e);
        check(e, "open_multiple");
        rs2_start(rsens[s], on_frame, NULL, &e);
        check(e, "start");
    }

    for (int i = 0; i < n; i++) {
        double ts;
        uint8_t *c = malloc((size_t)W * H * 3);
        uint16_t *d = malloc((size_t)DW * DH * 2);
        if (!c || !d) {
            fprintf(stderr, "out of memory\n");
            return 1;
        }
        read_exact(in, &ts, sizeof ts, "timestamp");
        read_exact(in, c, (size_t)W * H * 3, "colour");
        read_exact(in, d, (size_t)DW * DH * 2, "depth");
        rs2_software_video_frame df = { d, free, DW * 2, 2, ts, RS2_TIMESTAMP_DOMAIN_HARDWARE_CLOCK, i + 1, dp, k[4] };
        rs2_software_video_frame cf = { c, free, W * 3, 3, ts, RS2_TIMESTAMP_DOMAIN_HARDWARE_CLOCK, i + 1, cp, 0.0f };
        rs2_software_sensor_set_metadata(dsens, RS2_FRAME_METADATA_ACTUAL_FPS, FPS * 1000, &e);
        check(e, "set_metadata depth");
        rs2_software_sensor_set_metadata(csens, RS2_FRAME_METADATA_ACTUAL_FPS, FPS * 1000, &e);
        check(e, "set_metadata colour");
        rs2_software_sensor_on_video_frame(dsens, df, &e);
        check(e, "on_video_frame depth");
        rs2_software_sensor_on_video_frame(csens, cf, &e);
        check(e, "on_video_frame colour");
    }
    fclose(in);

    for (int s = 0; s < ns && s < 2; s++) {
        rs2_stop(rsens[s], &e);
        check(e, "stop");
        rs2_close(rsens[s], &e);
        check(e, "close");
        rs2_delete_stream_profiles_list(pls[s]);
        rs2_delete_sensor(rsens[s]);
    }
    rs2_delete_sensor_list(sl);
    rs2_delete_device(rec); /* closes the file */
    rs2_delete_sensor(dsens);
    rs2_delete_sensor(csens);
    rs2_delete_device(dev);
    printf("librealsense %d.%d.%d: recorded %d colour+depth frame pairs (%d passed the recorder) to %s\n",
           api / 10000, (api / 100) % 100, api % 100, n, delivered, out);
    return 0;
}
