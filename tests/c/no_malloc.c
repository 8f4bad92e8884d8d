/*
 * no_malloc.c - the "no allocation after init" check as an independent C program would
 * make it: this executable defines malloc, calloc, realloc and free itself (so they
 * interpose libc's for libmaritime_roi.so too), counts the calls between the first and
 * the last mroi_push_frame, and fails on any. Runs every classical detector on
 * 1920x1080 RGB24 and NV12 and on 3840x2160 NV12, and checks the rectangles; with a
 * model path as the first argument, also the autoencoder on 1920x1080 NV12, on the
 * caller's thread and with two helper threads (cfg.threads = 3).
 */
#include <maritime_roi.h>

#include <stdint.h>
#include <stdio.h>
#include <string.h>

extern void *__libc_malloc(size_t);
extern void *__libc_calloc(size_t, size_t);
extern void *__libc_realloc(void *, size_t);
extern void __libc_free(void *);

static volatile int counting = 0;
static volatile long calls = 0;

void *malloc(size_t n) { if (counting) calls++; return __libc_malloc(n); }
void *calloc(size_t a, size_t b) { if (counting) calls++; return __libc_calloc(a, b); }
void *realloc(void *p, size_t n) { if (counting) calls++; return __libc_realloc(p, n); }
void free(void *p) { if (counting && p) calls++; __libc_free(p); }

static const char *model_path = NULL;
static uint32_t threads = 1;

static int run(uint32_t width, uint32_t height, mroi_pixel_format format, mroi_detector detector) {
    size_t bpp = format == MROI_PIXEL_RGB24 ? 3 : 1;
    size_t luma = (size_t)width * height * bpp;
    size_t total = format == MROI_PIXEL_NV12 ? luma + luma / 2 : luma;
    unsigned char *pixels = __libc_malloc(total);
    mroi_rect *rects = __libc_malloc(4096 * sizeof *rects);
    if (!pixels || !rects) return 1;
    mroi_config cfg;
    mroi_config_default(&cfg);
    cfg.width = width;
    cfg.height = height;
    cfg.format = format;
    cfg.detector = detector;
    cfg.model_path = model_path;
    cfg.threads = threads;
    mroi_context *ctx = NULL;
    if (mroi_create(&cfg, &ctx) != MROI_OK) {
        fprintf(stderr, "create: %s\n", mroi_last_error(NULL));
        return 1;
    }
    mroi_frame frame;
    memset(&frame, 0, sizeof frame);
    frame.format = format;
    frame.width = width;
    frame.height = height;
    frame.planes[0] = pixels;
    frame.strides[0] = (uint32_t)(width * bpp);
    if (format == MROI_PIXEL_NV12) {
        frame.planes[1] = pixels + luma;
        frame.strides[1] = width;
    }
    uint32_t expected = (uint32_t)(cfg.bandwidth * cfg.grid_cols * cfg.grid_rows + 0.5f);
    int failures = 0;
    for (int t = 0; t < 12; t++) {
        /* Sea noise plus a bright square moving right. */
        uint32_t seed = 12345u + (uint32_t)t;
        for (size_t i = 0; i < total; i++) {
            seed = seed * 1103515245u + 12345u;
            pixels[i] = (unsigned char)(60 + ((seed >> 16) & 15));
        }
        for (uint32_t y = height / 2; y < height / 2 + height / 20; y++)
            for (uint32_t x = width / 4 + 8 * (uint32_t)t; x < width / 4 + 8 * (uint32_t)t + width / 30; x++)
                for (size_t c = 0; c < bpp; c++) pixels[((size_t)y * width + x) * bpp + c] = 230;
        if (t == 0) counting = 1;
        if (mroi_push_frame(ctx, &frame, NULL) != MROI_OK) {
            fprintf(stderr, "push: %s\n", mroi_last_error(ctx));
            return 1;
        }
        uint32_t count = 0;
        if (mroi_get_rois(ctx, rects, 4096, &count) != MROI_OK) return 1;
        if (t == 11) counting = 0;
        /* The first frames only fill the detector's history (the mean filter's: 4). */
        if (count == 0 && t <= (int)cfg.history) continue;
        if (count != expected) { fprintf(stderr, "count %u, expected %u\n", count, expected); failures++; }
        for (uint32_t i = 0; i < count; i++) {
            const mroi_rect *r = &rects[i];
            if (r->x < 0 || r->y < 0 || (uint32_t)r->x + r->width > width || (uint32_t)r->y + r->height > height) failures++;
            if (i > 0 && r->score > rects[i - 1].score) failures++;
        }
    }
    mroi_destroy(&ctx);
    __libc_free(pixels);
    __libc_free(rects);
    return failures;
}

int main(int argc, char **argv) {
    const struct { uint32_t w, h; mroi_pixel_format f; } sizes[] = {
        {1920, 1080, MROI_PIXEL_RGB24}, {1920, 1080, MROI_PIXEL_NV12}, {3840, 2160, MROI_PIXEL_NV12}};
    const mroi_detector detectors[] = {MROI_DETECTOR_FRAME_DIFF, MROI_DETECTOR_MEAN_FILTER, MROI_DETECTOR_GMM};
    int failures = 0;
    for (int s = 0; s < 3; s++)
        for (int d = 0; d < 3; d++) {
            long before = calls;
            int f = run(sizes[s].w, sizes[s].h, sizes[s].f, detectors[d]);
            printf("%ux%u format %u detector %u: %ld allocator calls between first and last push, %d failures\n",
                   sizes[s].w, sizes[s].h, sizes[s].f, detectors[d], calls - before, f);
            failures += f;
        }
    if (argc > 1) {
        model_path = argv[1];
        for (threads = 1; threads <= 3; threads += 2) {
            long before = calls;
            int f = run(1920, 1080, MROI_PIXEL_NV12, MROI_DETECTOR_AUTOENCODER);
            printf("1920x1080 format 3 detector 3 (autoencoder, %u threads): %ld allocator calls between first and last push, %d failures\n",
                   threads, calls - before, f);
            failures += f;
        }
    }
    if (calls != 0 || failures != 0) return 1;
    return 0;
}
