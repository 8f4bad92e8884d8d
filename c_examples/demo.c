/*
 * demo.c - runs libmaritime_roi on a Y4M video and prints one JSON line of
 * rectangles per frame; optionally writes a Y4M with the rectangles drawn.
 *
 *   demo INPUT.y4m [options]
 *     --attitude FILE.csv   one line per frame: altitude_m,pitch_rad,roll_rad,yaw_rad
 *                           (a header line and empty or "nan" fields are allowed)
 *     --detector NAME       autoencoder (default: the library's built-in model),
 *                           frame_diff, mean_filter or gmm
 *     --model FILE.onnx     the autoencoder's model instead of the built-in one
 *     --focal PX            focal length in pixels (turns the horizon cutter on)
 *     --bandwidth P         share of the frame to propose (default 0.05)
 *     --merge               merge touching cells; --max-rois N; --align PX
 *     --calibrate           scale down the rows of cells of rougher water
 *     --motion              compensate the camera's motion (MROI_MOTION_ON)
 *     --out FILE.jsonl      rectangles (default: standard output)
 *     --overlay FILE.y4m    the input with the rectangles drawn into the luma
 *     --format NAME         pixel format the frames are pushed in: i420 (default for
 *                           4:2:0 input), nv12, gray8 (default for mono input), rgb24
 *                           or bgr24; the demo converts each Y4M frame into it, with
 *                           16 bytes of padding after every row (strides > width)
 *     --simd off            run the library's portable code paths (default: auto)
 *
 * Input: 8-bit 4:2:0 (C420, C420jpeg, C420mpeg2, C420paldv) or mono (Cmono) Y4M.
 */
#include "y4m_io.h"

static int fail(const char *what, const char *detail) {
    fprintf(stderr, "demo: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
    return 1;
}

/* Pixel formats the demo can push, by name. */
static const struct { const char *name; mroi_pixel_format format; } FORMATS[] = {
    {"gray8", MROI_PIXEL_GRAY8}, {"rgb24", MROI_PIXEL_RGB24}, {"bgr24", MROI_PIXEL_BGR24},
    {"nv12", MROI_PIXEL_NV12},   {"i420", MROI_PIXEL_I420},
};

/* Padding after every row of a converted frame, so strides differ from the row size. */
#define ROW_PADDING 16

static unsigned char clamp_u8(int v) { return (unsigned char)(v < 0 ? 0 : v > 255 ? 255 : v); }

/* Points `frame` at the Y4M frame in `buf` (I420, or mono), converted into `format` in
 * `converted` where needed (BT.601 limited range for RGB; mono input has grey chroma). */
static void fill_frame(mroi_frame *frame, mroi_pixel_format format, const y4m_info *info,
                       unsigned char *buf, unsigned char *converted) {
    unsigned w = info->width, h = info->height, cw = w / 2;
    size_t luma_size = (size_t)w * h;
    const unsigned char *u = info->mono ? NULL : buf + luma_size;
    const unsigned char *v = info->mono ? NULL : buf + luma_size + luma_size / 4;
#define CHROMA(plane, x, y) ((plane) ? (plane)[(size_t)((y) / 2) * cw + (x) / 2] : 128)
    memset(frame->planes, 0, sizeof frame->planes);
    memset(frame->strides, 0, sizeof frame->strides);
    frame->format = format;
    if (format == MROI_PIXEL_I420 && !info->mono) {
        frame->planes[0] = buf;
        frame->planes[1] = u;
        frame->planes[2] = v;
        frame->strides[0] = w;
        frame->strides[1] = frame->strides[2] = cw;
        return;
    }
    if (format == MROI_PIXEL_RGB24 || format == MROI_PIXEL_BGR24) {
        uint32_t stride = 3 * w + ROW_PADDING;
        int red = format == MROI_PIXEL_RGB24 ? 0 : 2;
        for (unsigned y = 0; y < h; y++) {
            unsigned char *row = converted + (size_t)y * stride;
            for (unsigned x = 0; x < w; x++) {
                int c = 298 * (buf[(size_t)y * w + x] - 16);
                int d = CHROMA(u, x, y) - 128, e = CHROMA(v, x, y) - 128;
                row[3 * x + red] = clamp_u8((c + 409 * e + 128) >> 8);
                row[3 * x + 1] = clamp_u8((c - 100 * d - 208 * e + 128) >> 8);
                row[3 * x + 2 - red] = clamp_u8((c + 516 * d + 128) >> 8);
            }
        }
        frame->planes[0] = converted;
        frame->strides[0] = stride;
        return;
    }
    /* GRAY8, NV12 and I420 (from mono): the luma plane, then chroma. */
    uint32_t stride = w + ROW_PADDING;
    for (unsigned y = 0; y < h; y++) memcpy(converted + (size_t)y * stride, buf + (size_t)y * w, w);
    frame->planes[0] = converted;
    frame->strides[0] = stride;
    unsigned char *chroma = converted + (size_t)h * stride;
    if (format == MROI_PIXEL_NV12) {
        for (unsigned y = 0; y < h / 2; y++)
            for (unsigned x = 0; x < cw; x++) {
                chroma[(size_t)y * stride + 2 * x] = CHROMA(u, 2 * x, 2 * y);
                chroma[(size_t)y * stride + 2 * x + 1] = CHROMA(v, 2 * x, 2 * y);
            }
        frame->planes[1] = chroma;
        frame->strides[1] = stride;
    } else if (format == MROI_PIXEL_I420) {
        uint32_t cstride = cw + ROW_PADDING;
        unsigned char *cr = chroma + (size_t)(h / 2) * cstride;
        for (unsigned y = 0; y < h / 2; y++)
            for (unsigned x = 0; x < cw; x++) {
                chroma[(size_t)y * cstride + x] = 128;
                cr[(size_t)y * cstride + x] = 128;
            }
        frame->planes[1] = chroma;
        frame->planes[2] = cr;
        frame->strides[1] = frame->strides[2] = cstride;
    }
#undef CHROMA
}

static void draw_rect(unsigned char *luma, unsigned width, unsigned height, const mroi_rect *r) {
    unsigned x0 = (unsigned)r->x, y0 = (unsigned)r->y;
    unsigned x1 = x0 + r->width - 1, y1 = y0 + r->height - 1;
    for (unsigned x = x0; x <= x1 && x < width; x++) {
        luma[(size_t)y0 * width + x] = 255;
        luma[(size_t)y1 * width + x] = 255;
    }
    for (unsigned y = y0; y <= y1 && y < height; y++) {
        luma[(size_t)y * width + x0] = 255;
        luma[(size_t)y * width + x1] = 255;
    }
}

int main(int argc, char **argv) {
    const char *input = NULL, *attitude_path = NULL, *out_path = NULL, *overlay_path = NULL;
    const char *format_name = NULL;
    mroi_config cfg;
    mroi_config_default(&cfg);
    cfg.detector = MROI_DETECTOR_AUTOENCODER; /* the built-in model unless --model */
    for (int i = 1; i < argc; i++) {
        const char *arg = argv[i];
        const char *value = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(arg, "--merge")) { cfg.merge = 1; continue; }
        if (!strcmp(arg, "--calibrate")) { cfg.calibrate = 1; continue; }
        if (!strcmp(arg, "--motion")) { cfg.motion = MROI_MOTION_ON; continue; }
        if (arg[0] != '-') { input = arg; continue; }
        if (!value) return fail("missing value for", arg);
        i++;
        if (!strcmp(arg, "--attitude")) attitude_path = value;
        else if (!strcmp(arg, "--out")) out_path = value;
        else if (!strcmp(arg, "--overlay")) overlay_path = value;
        else if (!strcmp(arg, "--focal")) cfg.focal_length_px = strtof(value, NULL);
        else if (!strcmp(arg, "--bandwidth")) cfg.bandwidth = strtof(value, NULL);
        else if (!strcmp(arg, "--max-rois")) cfg.max_rois = (uint32_t)strtoul(value, NULL, 10);
        else if (!strcmp(arg, "--align")) cfg.align_px = (uint32_t)strtoul(value, NULL, 10);
        else if (!strcmp(arg, "--model")) cfg.model_path = value;
        else if (!strcmp(arg, "--format")) format_name = value;
        else if (!strcmp(arg, "--simd")) {
            if (!strcmp(value, "off")) cfg.simd = MROI_SIMD_OFF;
            else if (!strcmp(value, "auto")) cfg.simd = MROI_SIMD_AUTO;
            else return fail("--simd takes auto or off, not", value);
        }
        else if (!strcmp(arg, "--detector")) {
            if (!strcmp(value, "autoencoder")) cfg.detector = MROI_DETECTOR_AUTOENCODER;
            else if (!strcmp(value, "frame_diff")) cfg.detector = MROI_DETECTOR_FRAME_DIFF;
            else if (!strcmp(value, "mean_filter")) cfg.detector = MROI_DETECTOR_MEAN_FILTER;
            else if (!strcmp(value, "gmm")) cfg.detector = MROI_DETECTOR_GMM;
            else return fail("unknown detector", value);
        } else return fail("unknown option", arg);
    }
    if (!input) {
        fprintf(stderr, "usage: demo INPUT.y4m [--attitude CSV] [--detector NAME] [--model ONNX] [--focal PX]\n"
                        "            [--bandwidth P] [--merge] [--calibrate] [--motion] [--max-rois N] [--align PX]\n"
                        "            [--out ROIS.jsonl] [--overlay OUT.y4m] [--format NAME] [--simd off]\n");
        return 2;
    }

    FILE *in = fopen(input, "rb");
    if (!in) return fail("cannot open", input);
    y4m_info info;
    int header = y4m_read_header(in, &info);
    if (header == -2) return fail("only 4:2:0 and mono Y4M are supported", input);
    if (header != 0) return fail("not a valid Y4M file", input);
    FILE *att_file = NULL;
    if (attitude_path && !(att_file = fopen(attitude_path, "r"))) return fail("cannot open", attitude_path);
    FILE *out = stdout;
    if (out_path && !(out = fopen(out_path, "w"))) return fail("cannot create", out_path);
    FILE *overlay = NULL;
    if (overlay_path) {
        if (!(overlay = fopen(overlay_path, "wb"))) return fail("cannot create", overlay_path);
        fputs(info.header, overlay);
    }

    cfg.width = info.width;
    cfg.height = info.height;
    cfg.format = info.mono ? MROI_PIXEL_GRAY8 : MROI_PIXEL_I420;
    if (format_name) {
        size_t known = sizeof FORMATS / sizeof FORMATS[0], f = 0;
        while (f < known && strcmp(FORMATS[f].name, format_name)) f++;
        if (f == known) return fail("unknown format", format_name);
        cfg.format = FORMATS[f].format;
    }
    mroi_context *ctx = NULL;
    if (mroi_create(&cfg, &ctx) != MROI_OK) return fail("mroi_create", mroi_last_error(NULL));

    size_t luma_size = (size_t)info.width * info.height;
    size_t chroma_size = info.mono ? 0 : luma_size / 4;
    size_t frame_size = luma_size + 2 * chroma_size;
    unsigned char *buf = malloc(frame_size);
    /* A converted frame: at most three bytes per pixel plus padding, or luma + chroma. */
    size_t converted_size = ((size_t)info.width * 3 + 3 * ROW_PADDING) * info.height;
    unsigned char *converted = malloc(converted_size);
    uint32_t capacity = cfg.grid_cols * cfg.grid_rows;
    mroi_rect *rects = malloc(capacity * sizeof *rects);
    if (!buf || !converted || !rects) return fail("out of memory", NULL);

    mroi_frame frame;
    memset(&frame, 0, sizeof frame);
    frame.width = info.width;
    frame.height = info.height;

    int status = 0;
    long index = 0;
    for (;; index++) {
        int got = y4m_read_frame(in, buf, frame_size);
        if (got == 0) break;
        if (got < 0) { status = fail("truncated or malformed frame in", input); break; }
        mroi_attitude att;
        const mroi_attitude *att_ptr = read_attitude(att_file, &att);
        fill_frame(&frame, cfg.format, &info, buf, converted);
        frame.timestamp_us = index * 33333;
        mroi_status s = mroi_push_frame(ctx, &frame, att_ptr);
        if (s != MROI_OK) { status = fail("mroi_push_frame", mroi_last_error(ctx)); break; }
        uint32_t count = 0;
        s = mroi_get_rois(ctx, rects, capacity, &count);
        if (s != MROI_OK) { status = fail("mroi_get_rois", mroi_last_error(ctx)); break; }
        fprintf(out, "{\"frame\":%ld,\"rois\":[", index);
        for (uint32_t i = 0; i < count; i++) {
            const mroi_rect *r = &rects[i];
            fprintf(out, "%s[%d,%d,%u,%u,%.6g]", i ? "," : "", r->x, r->y, r->width, r->height, r->score);
        }
        float yl, yr;
        if (mroi_get_horizon(ctx, &yl, &yr) == MROI_OK) fprintf(out, "],\"horizon\":[%.2f,%.2f]}\n", yl, yr);
        else fputs("]}\n", out);
        if (overlay) {
            for (uint32_t i = 0; i < count; i++) draw_rect(buf, info.width, info.height, &rects[i]);
            fputs("FRAME\n", overlay);
            fwrite(buf, 1, frame_size, overlay);
        }
    }
    mroi_destroy(&ctx);
    free(buf);
    free(converted);
    free(rects);
    fclose(in);
    if (att_file) fclose(att_file);
    if (overlay) fclose(overlay);
    if (out != stdout) fclose(out);
    if (!status) fprintf(stderr, "demo: %ld frames, rectangles to %s%s%s\n", index, out_path ? out_path : "stdout",
                         overlay_path ? ", overlay to " : "", overlay_path ? overlay_path : "");
    return status;
}
