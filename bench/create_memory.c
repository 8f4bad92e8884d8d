/*
 * create_memory.c - what a context costs a firmware process: the time of mroi_create
 * and the memory the process holds, for one detector on 1920x1080 NV12 frames.
 *
 *   create_memory DETECTOR [FRAMES]     DETECTOR: autoencoder, gmm, frame_diff, mean_filter
 *
 * Creates and destroys a context 6 times (the first create pays the page faults of
 * the library's code and of a new heap: it is printed apart; "create ms" is the median
 * of the other 5), then creates one and pushes FRAMES frames (default 100, sea noise with
 * a bright square moving right). This program defines malloc, calloc, realloc, free and
 * the aligned allocations itself, over glibc's, to count the heap bytes live and their
 * peak. Prints the create times,
 * the frames' times (push + get: the median, the first, the slowest), and, in KiB,
 * the process's resident set before the first create (the program and the library
 * mapped), the heap the context holds after create, the heap's peak during create
 * (what create allocates and frees again), the resident set after create and after
 * the frames, and the process's peak resident set (getrusage). The frames' pixels are
 * the program's own (3 MiB at 1080p NV12), included in the figures after the frames.
 *
 *   cc -O2 -Iinclude bench/create_memory.c -Ltarget/release -lmaritime_roi -o create_memory
 */
#include <maritime_roi.h>

#include <malloc.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>

extern void *__libc_malloc(size_t);
extern void *__libc_calloc(size_t, size_t);
extern void *__libc_realloc(void *, size_t);
extern void __libc_free(void *);
extern void *__libc_memalign(size_t, size_t);

static size_t heap_live = 0, heap_peak = 0;

static void count(void *p, long sign) {
    if (!p) return;
    heap_live += (size_t)((long)malloc_usable_size(p) * sign);
    if (heap_live > heap_peak) heap_peak = heap_live;
}
void *malloc(size_t n) {
    void *p = __libc_malloc(n);
    count(p, 1);
    return p;
}
void *calloc(size_t a, size_t b) {
    void *p = __libc_calloc(a, b);
    count(p, 1);
    return p;
}
void *realloc(void *p, size_t n) {
    count(p, -1);
    void *q = __libc_realloc(p, n);
    count(q ? q : p, 1);
    return q;
}
void free(void *p) {
    count(p, -1);
    __libc_free(p);
}
/* Rust's allocator asks for alignments above 16 bytes through posix_memalign. */
void *memalign(size_t align, size_t n) {
    void *p = __libc_memalign(align, n);
    count(p, 1);
    return p;
}
void *aligned_alloc(size_t align, size_t n) { return memalign(align, n); }
int posix_memalign(void **out, size_t align, size_t n) {
    void *p = memalign(align, n);
    if (!p) return 12; /* ENOMEM */
    *out = p;
    return 0;
}

/* The resident set now, KiB (/proc/self/statm's second field, in pages). */
static long resident_kib(void) {
    long pages = 0, resident = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (!f) return -1;
    if (fscanf(f, "%ld %ld", &pages, &resident) != 2) resident = -1;
    fclose(f);
    return resident * 4;
}

static double now_ms(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
}

static int by_value(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    static const struct { const char *name; mroi_detector detector; } DETECTORS[] = {
        {"autoencoder", MROI_DETECTOR_AUTOENCODER}, {"gmm", MROI_DETECTOR_GMM},
        {"frame_diff", MROI_DETECTOR_FRAME_DIFF},   {"mean_filter", MROI_DETECTOR_MEAN_FILTER},
    };
    if (argc < 2) {
        fprintf(stderr, "usage: create_memory autoencoder|gmm|frame_diff|mean_filter [FRAMES]\n");
        return 2;
    }
    int found = -1;
    for (size_t i = 0; i < sizeof DETECTORS / sizeof DETECTORS[0]; i++)
        if (!strcmp(argv[1], DETECTORS[i].name)) found = (int)i;
    if (found < 0) {
        fprintf(stderr, "create_memory: unknown detector %s\n", argv[1]);
        return 2;
    }
    int frames = argc > 2 ? atoi(argv[2]) : 100;
    const uint32_t width = 1920, height = 1080;
    mroi_config cfg;
    mroi_config_default(&cfg);
    cfg.width = width;
    cfg.height = height;
    cfg.format = MROI_PIXEL_NV12;
    cfg.detector = DETECTORS[found].detector;

    long resident_before = resident_kib();
    double create_ms[6];
    mroi_context *ctx = NULL;
    for (int i = 0; i < 6; i++) {
        double start = now_ms();
        if (mroi_create(&cfg, &ctx) != MROI_OK) {
            fprintf(stderr, "create: %s\n", mroi_last_error(NULL));
            return 1;
        }
        create_ms[i] = now_ms() - start;
        mroi_destroy(&ctx);
    }
    double first_ms = create_ms[0];
    qsort(create_ms + 1, 5, sizeof create_ms[0], by_value);

    size_t heap_before = heap_live;
    heap_peak = heap_live;
    if (mroi_create(&cfg, &ctx) != MROI_OK) {
        fprintf(stderr, "create: %s\n", mroi_last_error(NULL));
        return 1;
    }
    size_t context_heap = heap_live - heap_before, create_peak = heap_peak - heap_before;
    long resident_created = resident_kib();

    size_t luma = (size_t)width * height, total = luma + luma / 2;
    unsigned char *pixels = __libc_malloc(total);
    if (!pixels) return 1;
    mroi_frame frame;
    memset(&frame, 0, sizeof frame);
    frame.format = MROI_PIXEL_NV12;
    frame.width = width;
    frame.height = height;
    frame.planes[0] = pixels;
    frame.strides[0] = width;
    frame.planes[1] = pixels + luma;
    frame.strides[1] = width;
    mroi_rect rects[256];
    uint32_t seed = 12345u;
    double first_frame_ms = 0, frame_ms[1000];
    if (frames > 1000) frames = 1000;
    for (int t = 0; t < frames; t++) {
        for (size_t i = 0; i < total; i++) {
            seed = seed * 1103515245u + 12345u;
            pixels[i] = (unsigned char)(60 + ((seed >> 16) & 15));
        }
        for (uint32_t y = height / 2; y < height / 2 + height / 20; y++)
            memset(pixels + (size_t)y * width + width / 4 + 8 * (uint32_t)t, 230, width / 30);
        frame.timestamp_us = (int64_t)t * 33333;
        uint32_t n = 0;
        double start = now_ms();
        if (mroi_push_frame(ctx, &frame, NULL) != MROI_OK ||
            mroi_get_rois(ctx, rects, 256, &n) != MROI_OK) {
            fprintf(stderr, "frame %d: %s\n", t, mroi_last_error(ctx));
            return 1;
        }
        frame_ms[t] = now_ms() - start;
        if (t == 0) first_frame_ms = frame_ms[0];
    }
    qsort(frame_ms, (size_t)frames, sizeof frame_ms[0], by_value);
    long resident_frames = resident_kib();
    mroi_destroy(&ctx);
    __libc_free(pixels);
    struct rusage usage;
    getrusage(RUSAGE_SELF, &usage);
    uint32_t version = mroi_version();
    printf("detector %s, 1920x1080 NV12, %d frames, library %u.%u.%u\n", argv[1], frames,
           (unsigned)(version >> 16) & 0xff, (unsigned)(version >> 8) & 0xff, (unsigned)version & 0xff);
    printf("create ms: %.2f (median of 5; the first %.2f)\n", create_ms[3], first_ms);
    if (frames > 0)
        printf("frame ms: %.2f (median), the first %.2f, the slowest %.2f\n", frame_ms[frames / 2],
               first_frame_ms, frame_ms[frames - 1]);
    printf("resident KiB before create: %ld\n", resident_before);
    printf("context heap KiB: %zu (peak during create %zu)\n", context_heap / 1024, create_peak / 1024);
    printf("resident KiB after create: %ld, after the frames: %ld\n", resident_created, resident_frames);
    printf("peak resident KiB: %ld\n", usage.ru_maxrss);
    return 0;
}
