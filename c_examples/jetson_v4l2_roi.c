/*
 * jetson_v4l2_roi.c - the library feeding the Jetson Xavier's hardware encoder, which
 * takes at most 8 regions of interest per frame (V4L2_MAX_ROI_REGIONS), each a
 * rectangle with one QP delta, attached to every input buffer.
 *
 *   jetson_v4l2_roi INPUT.y4m [--focal PX] [--bandwidth P] [--best-qp Q] [--weakest-qp Q]
 *                   [--detector autoencoder|frame_diff|mean_filter|gmm]
 *   jetson_v4l2_roi --self-test
 *
 * Runs libmaritime_roi (the built-in autoencoder by default) with max_regions = 8 (the cells'
 * budget covered by at most 8 rectangles whose union is no larger than the bandwidth
 * share), aligned to 16-pixel macroblocks, fills a v4l2_enc_frame_ROI_params per frame
 * and prints it as one JSON line: {"frame":N,"regions":[[left,top,width,height,qp],...]}.
 * --self-test checks the filling on fixed rectangles.
 *
 * The structure is declared here with the layout of NVIDIA's v4l2_nv_extensions.h
 * (L4T r32 and r35, the Xavier's releases), checked by size and offsets below, so the
 * example builds without NVIDIA's headers. L4T r36 (Orin) appends `__u8 reserved[64]`
 * to both structures: with its headers, use theirs. Built with
 * -DMROI_WITH_NVIDIA_V4L2 on a Jetson (its headers and libv4l2 present),
 * jetson_attach_rois() shows the calls around the structure:
 *   once, after setting the encoder's formats:
 *     V4L2_CID_MPEG_VIDEOENC_ENABLE_ROI_PARAM = 1 (VIDIOC_S_EXT_CTRLS), and the
 *     encoder's input metadata on (V4L2_CID_MPEG_VIDEOENC_INPUT_METADATA per buffer);
 *   per output-plane buffer, before queueing it (VIDIOC_QBUF):
 *     v4l2_ctrl_videoenc_input_metadata { flag = V4L2_ENC_INPUT_ROI_PARAM_FLAG,
 *     VideoEncROIParams = &params, config_store = the buffer's index } through
 *     V4L2_CID_MPEG_VIDEOENC_INPUT_METADATA.
 */
#include "y4m_io.h"

#include <stddef.h>
#include <stdint.h>

/* The Xavier encoder's limit (V4L2_MAX_ROI_REGIONS in v4l2_nv_extensions.h). */
#define JETSON_MAX_ROI_REGIONS 8

/* struct v4l2_rect of <linux/videodev2.h>. */
typedef struct {
    int32_t left, top;
    uint32_t width, height;
} jetson_v4l2_rect;

/* v4l2_enc_ROI_param: one region and its QP delta (negative = better quality). */
typedef struct {
    jetson_v4l2_rect ROIRect;
    int32_t QPdelta;
} jetson_roi_param;

/* v4l2_enc_frame_ROI_params: the regions of one frame. */
typedef struct {
    uint32_t num_ROI_regions;
    jetson_roi_param ROI_params[JETSON_MAX_ROI_REGIONS];
    /* The index of the v4l2_buffer the regions go with. */
    uint32_t config_store;
} jetson_frame_roi_params;

/* The documented layout (C99 has no _Static_assert: a negative array size fails). */
#define JETSON_CHECK(name, cond) typedef char jetson_check_##name[(cond) ? 1 : -1]
JETSON_CHECK(rect_size, sizeof(jetson_v4l2_rect) == 16);
JETSON_CHECK(param_size, sizeof(jetson_roi_param) == 20);
JETSON_CHECK(param_qp, offsetof(jetson_roi_param, QPdelta) == 16);
JETSON_CHECK(frame_size, sizeof(jetson_frame_roi_params) == 168);
JETSON_CHECK(frame_params, offsetof(jetson_frame_roi_params, ROI_params) == 4);
JETSON_CHECK(frame_store, offsetof(jetson_frame_roi_params, config_store) == 164);

/*
 * Fills `out` from `count` rectangles (best first, as mroi_get_rois gives them): the
 * first 8, each with a QP delta linear in its score from `best_qp` (the best) to
 * `weakest_qp` (the weakest of those kept), as mroi_get_qp_map spreads them.
 * Returns the number of regions.
 */
static uint32_t jetson_fill_roi_params(const mroi_rect *rects, uint32_t count, int best_qp,
                                       int weakest_qp, uint32_t config_store,
                                       jetson_frame_roi_params *out) {
    uint32_t n = count < JETSON_MAX_ROI_REGIONS ? count : JETSON_MAX_ROI_REGIONS;
    memset(out, 0, sizeof *out);
    out->config_store = config_store;
    out->num_ROI_regions = n;
    if (n == 0) return 0;
    float best = rects[0].score, weakest = rects[n - 1].score, span = best - weakest;
    for (uint32_t i = 0; i < n; i++) {
        float t = span > 0.0f ? (rects[i].score - weakest) / span : 1.0f;
        jetson_roi_param *p = &out->ROI_params[i];
        p->ROIRect.left = rects[i].x;
        p->ROIRect.top = rects[i].y;
        p->ROIRect.width = rects[i].width;
        p->ROIRect.height = rects[i].height;
        p->QPdelta = (int32_t)lroundf((float)weakest_qp + t * (float)(best_qp - weakest_qp));
    }
    return n;
}

#ifdef MROI_WITH_NVIDIA_V4L2
#include <libv4l2.h>
#include <linux/videodev2.h>
#include "v4l2_nv_extensions.h"
/* The calls around the structure on a Jetson (see the top of the file). */
static int jetson_enable_roi(int encoder_fd) {
    struct v4l2_ext_control control = {0};
    struct v4l2_ext_controls controls = {0};
    control.id = V4L2_CID_MPEG_VIDEOENC_ENABLE_ROI_PARAM;
    control.value = 1;
    controls.ctrl_class = V4L2_CTRL_ID2CLASS(control.id);
    controls.count = 1;
    controls.controls = &control;
    return v4l2_ioctl(encoder_fd, VIDIOC_S_EXT_CTRLS, &controls);
}

static int jetson_attach_rois(int encoder_fd, jetson_frame_roi_params *params) {
    v4l2_ctrl_videoenc_input_metadata metadata;
    struct v4l2_ext_control control = {0};
    struct v4l2_ext_controls controls = {0};
    memset(&metadata, 0, sizeof metadata);
    metadata.flag = V4L2_ENC_INPUT_ROI_PARAM_FLAG;
    metadata.VideoEncROIParams = (v4l2_enc_frame_ROI_params *)params;
    metadata.config_store = params->config_store;
    control.id = V4L2_CID_MPEG_VIDEOENC_INPUT_METADATA;
    control.string = (char *)&metadata;
    controls.ctrl_class = V4L2_CTRL_ID2CLASS(control.id);
    controls.count = 1;
    controls.controls = &control;
    return v4l2_ioctl(encoder_fd, VIDIOC_S_EXT_CTRLS, &controls);
}
#endif

static int self_test(void) {
    mroi_rect rects[10];
    for (int i = 0; i < 10; i++) {
        rects[i].x = 16 * i;
        rects[i].y = 32;
        rects[i].width = 16;
        rects[i].height = 48;
        rects[i].score = 10.0f - (float)i;
    }
    jetson_frame_roi_params p;
    int failed = 0;
#define EXPECT(cond)                                                  \
    do {                                                              \
        if (!(cond)) {                                                \
            fprintf(stderr, "self-test: %s failed\n", #cond);         \
            failed = 1;                                               \
        }                                                             \
    } while (0)
    /* Ten rectangles: the best eight, -12 for the best to -4 for the eighth. */
    EXPECT(jetson_fill_roi_params(rects, 10, -12, -4, 3, &p) == 8);
    EXPECT(p.num_ROI_regions == 8 && p.config_store == 3);
    EXPECT(p.ROI_params[0].QPdelta == -12 && p.ROI_params[7].QPdelta == -4);
    EXPECT(p.ROI_params[4].ROIRect.left == 64 && p.ROI_params[4].ROIRect.top == 32);
    EXPECT(p.ROI_params[4].ROIRect.width == 16 && p.ROI_params[4].ROIRect.height == 48);
    EXPECT(p.ROI_params[1].QPdelta == -11); /* 9 of 3..10: -4 - 8 * 6/7 = -10.86 */
    /* One rectangle: the best delta. None: no regions, the rest zeroed. */
    EXPECT(jetson_fill_roi_params(rects, 1, -12, -4, 0, &p) == 1 && p.ROI_params[0].QPdelta == -12);
    EXPECT(jetson_fill_roi_params(rects, 0, -12, -4, 5, &p) == 0 && p.ROI_params[0].ROIRect.width == 0);
    EXPECT(p.config_store == 5);
    if (!failed) printf("self-test: ok\n");
    return failed;
}

int main(int argc, char **argv) {
    if (argc == 2 && !strcmp(argv[1], "--self-test")) return self_test();
    if (argc < 2) {
        fprintf(stderr, "usage: jetson_v4l2_roi INPUT.y4m [--focal PX] [--bandwidth P] "
                        "[--best-qp Q] [--weakest-qp Q] [--detector NAME] | --self-test\n");
        return 2;
    }
    mroi_config cfg;
    mroi_config_default(&cfg);
    cfg.detector = MROI_DETECTOR_AUTOENCODER;
    cfg.max_regions = JETSON_MAX_ROI_REGIONS;
    cfg.align_px = 16;
    int best_qp = -8, weakest_qp = -8;
    for (int i = 2; i + 1 < argc; i += 2) {
        const char *arg = argv[i], *value = argv[i + 1];
        if (!strcmp(arg, "--focal")) cfg.focal_length_px = strtof(value, NULL);
        else if (!strcmp(arg, "--bandwidth")) cfg.bandwidth = strtof(value, NULL);
        else if (!strcmp(arg, "--best-qp")) best_qp = atoi(value);
        else if (!strcmp(arg, "--weakest-qp")) weakest_qp = atoi(value);
        else if (!strcmp(arg, "--detector")) cfg.detector = detector_from_name(value);
        else {
            fprintf(stderr, "jetson_v4l2_roi: unknown option %s\n", arg);
            return 2;
        }
    }
    FILE *in = fopen(argv[1], "rb");
    y4m_info info;
    if (!in || y4m_read_header(in, &info) != 0 || info.mono) {
        fprintf(stderr, "jetson_v4l2_roi: %s is not a 4:2:0 Y4M file\n", argv[1]);
        return 1;
    }
    cfg.width = info.width;
    cfg.height = info.height;
    cfg.format = MROI_PIXEL_I420;
    mroi_context *ctx = NULL;
    if (mroi_create(&cfg, &ctx) != MROI_OK) {
        fprintf(stderr, "jetson_v4l2_roi: %s\n", mroi_last_error(NULL));
        return 1;
    }
    size_t luma = (size_t)info.width * info.height, size = luma * 3 / 2;
    unsigned char *pixels = malloc(size);
    mroi_rect rects[JETSON_MAX_ROI_REGIONS];
    int status = 0;
    for (uint32_t frame = 0; pixels && y4m_read_frame(in, pixels, size) == 1; frame++) {
        mroi_frame f = {MROI_PIXEL_I420, info.width, info.height,
                        {pixels, pixels + luma, pixels + luma + luma / 4},
                        {info.width, info.width / 2, info.width / 2},
                        (int64_t)frame * 1000000 * info.fps_den / info.fps_num};
        uint32_t count = 0;
        if (mroi_push_frame(ctx, &f, NULL) != MROI_OK ||
            mroi_get_rois(ctx, rects, JETSON_MAX_ROI_REGIONS, &count) != MROI_OK) {
            fprintf(stderr, "jetson_v4l2_roi: frame %u: %s\n", frame, mroi_last_error(ctx));
            status = 1;
            break;
        }
        /* On the Jetson, config_store is the output-plane buffer's index. */
        jetson_frame_roi_params params;
        uint32_t n = jetson_fill_roi_params(rects, count, best_qp, weakest_qp,
                                            frame % 6, &params);
        printf("{\"frame\":%u,\"regions\":[", frame);
        for (uint32_t i = 0; i < n; i++) {
            const jetson_roi_param *p = &params.ROI_params[i];
            printf("%s[%d,%d,%u,%u,%d]", i ? "," : "", p->ROIRect.left, p->ROIRect.top,
                   p->ROIRect.width, p->ROIRect.height, p->QPdelta);
        }
        printf("]}\n");
    }
    free(pixels);
    fclose(in);
    mroi_destroy(&ctx);
    return status;
}
