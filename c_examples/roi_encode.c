/*
 * roi_encode.c - the library feeding an encoder: reads a Y4M video, runs
 * libmaritime_roi on every frame (with the attitude from a CSV when given), attaches
 * the rectangles to the frame as FFmpeg's AV_FRAME_DATA_REGIONS_OF_INTEREST (one
 * AVRegionOfInterest per rectangle, best first) and encodes with libavcodec: libx264
 * by default, libx265 or libvpx-vp9. The output container follows the file name
 * (.h264/.264 raw H.264, .hevc, .mkv, .mp4, .ivf, ...).
 *
 *   roi_encode INPUT.y4m OUTPUT [options]
 *     --attitude FILE.csv   one line per frame: altitude_m,pitch_rad,roll_rad,yaw_rad
 *     --detector NAME       autoencoder (default), frame_diff, mean_filter or gmm
 *     --model FILE.onnx     the autoencoder's model instead of the built-in one
 *     --focal PX            focal length in pixels (turns the horizon cutter on)
 *     --bandwidth P         share of the frame to propose (default 0.05)
 *     --motion MODE         camera-motion compensation: auto (default: the library's
 *                           choice per detector), on or off
 *     --merge               merge touching cells into fewer, larger regions
 *     --encoder NAME        libx264 (default), libx265, libvpx-vp9
 *     --kbps N              target bitrate in kbit/s (default 400)
 *     --rc MODE             cbr (default: max rate = target, --buffer seconds of VBV),
 *                           crf (--crf Q: keeps the ROI, not the rate) or cqp (refused:
 *                           x264 and x265 drop the ROI in constant-QP mode)
 *     --buffer S            VBV buffer in seconds (default 0.5)
 *     --crf Q               quality for --rc crf (default 28)
 *     --qp-offset Q         QP offset of the best rectangle (default -8; -51..0; chosen
 *                           by `mroi encode-bench` on the tune-* composites, BENCHMARKS.md)
 *     --weakest-offset Q    QP offset of the weakest rectangle (default: --qp-offset);
 *                           rectangles between get offsets linear in their score, as
 *                           mroi_get_qp_map gives them
 *     --aq-mode N           x264's adaptive quantisation mode (default 1; 0 is refused:
 *                           x264 then ignores the ROI)
 *     --aq-strength S       x264's AQ strength (default 0.01; 0 is refused). Variance
 *                           AQ raises the QP of small high-contrast objects on flat sea
 *                           by 3-5 steps, against the ROI; near 0 it leaves the ROI alone
 *     --preset NAME         encoder preset (default veryfast; x264/x265)
 *     --threads N           encoder threads (default 1)
 *     --rois-out FILE       per frame one JSON line: {"frame":N,"rois":[[x,y,w,h,qp],...]}
 *     --rois-from FILE      encode the regions of such a file instead of the library's
 *                           (benchmarks: the ground-truth oracle; the library is not run)
 *     --no-roi              encode without regions of interest (the library is not
 *                           run, no side data is attached: the baseline of benchmarks)
 *     --decoded FILE.y4m    also decode the stream as it is written, into a Y4M file
 *                           (benchmarks: the quality the receiver sees)
 *
 * At the end it prints the frames, the bitrate, the share of 16x16 macroblocks that got
 * an offset (from mroi_get_qp_map) and the library's and the encoder's time per frame.
 *
 * How the rectangles become quantiser offsets: AVRegionOfInterest.qoffset is a share of
 * the codec's QP range; libx264 and libx265 multiply it by 51 (8-bit video), so a QP
 * offset of -8 is qoffset = -8/51. Rectangles are aligned to the 16-pixel macroblock
 * grid (cfg.align_px = 16), so the encoder's rounding out to whole macroblocks adds
 * nothing. Every frame carries the side data, a zero offset over the whole frame while
 * the library fills its history: libx265 crashes when ROI side data first appears
 * after frames without it.
 */
#define _POSIX_C_SOURCE 199309L
#include "y4m_io.h"

#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/frame.h>
#include <libavutil/opt.h>

#include <time.h>

/* The QP range libx264 and libx265 scale AVRegionOfInterest.qoffset by (8-bit video). */
#define QP_RANGE 51
/* H.264 macroblocks, for the statistics and the rectangles' alignment. */
#define MACROBLOCK 16

typedef struct {
    const char *input, *output, *attitude, *rois_out, *rois_from, *decoded;
    const char *encoder, *rc, *preset;
    double kbps, buffer_s, crf, aq_strength;
    int qp_offset, weakest_offset, aq_mode, threads, no_roi;
} options;

static int fail(const char *what, const char *detail) {
    fprintf(stderr, "roi_encode: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
    return 1;
}

static int fail_av(const char *what, int err) {
    char text[AV_ERROR_MAX_STRING_SIZE] = {0};
    av_strerror(err, text, sizeof text);
    return fail(what, text);
}

static double now_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* Settings under which an encoder silently ignores AVRegionOfInterest are refused;
 * settings that keep the ROI but not what the link needs are warned about. */
static int check_settings(const options *o) {
    int x264 = !strcmp(o->encoder, "libx264"), x265 = !strcmp(o->encoder, "libx265");
    int vpx = !strncmp(o->encoder, "libvpx", 6);
    if (!x264 && !x265 && !vpx)
        fprintf(stderr, "roi_encode: WARNING: %s may ignore AVRegionOfInterest (libx264, libx265 and "
                        "libvpx honour it); check the stream's QP (qp_dump)\n", o->encoder);
    if (!strcmp(o->rc, "cqp"))
        return fail("refused --rc cqp",
                    "in constant-QP mode x264 and x265 encode every macroblock at the one QP and drop "
                    "the regions of interest without a word; use --rc cbr (or crf)");
    if (strcmp(o->rc, "cbr") && strcmp(o->rc, "crf")) return fail("--rc takes cbr, crf or cqp, not", o->rc);
    if (!strcmp(o->rc, "crf"))
        fprintf(stderr, "roi_encode: WARNING: --rc crf keeps the regions of interest but not the bitrate: "
                        "the stream will not fit a fixed link\n");
    if (x264 && o->aq_mode == 0)
        return fail("refused --aq-mode 0", "x264 ignores the regions of interest without adaptive "
                                           "quantisation; keep aq-mode 1 and set --aq-strength near 0");
    if (x264 && o->aq_strength <= 0.0)
        return fail("refused --aq-strength 0", "x264 applies no quant offsets at AQ strength 0, the "
                                               "regions of interest are dropped; use e.g. 0.01");
    if (o->qp_offset < -QP_RANGE || o->qp_offset > 0 || o->weakest_offset < -QP_RANGE || o->weakest_offset > 0)
        return fail("QP offsets must be -51..0", NULL);
    if (o->kbps <= 0 || o->buffer_s <= 0 || o->threads < 1) return fail("--kbps, --buffer and --threads must be positive", NULL);
    return 0;
}

/* An encoder set up for the clip, constant bitrate or CRF, low latency. */
static int open_encoder(const options *o, const y4m_info *info, int global_header, AVCodecContext **out) {
    const AVCodec *codec = avcodec_find_encoder_by_name(o->encoder);
    if (!codec) return fail("this libavcodec has no encoder", o->encoder);
    AVCodecContext *enc = avcodec_alloc_context3(codec);
    if (!enc) return fail("out of memory", NULL);
    enc->width = (int)info->width;
    enc->height = (int)info->height;
    enc->pix_fmt = AV_PIX_FMT_YUV420P;
    enc->time_base = (AVRational){info->fps_den, info->fps_num};
    enc->framerate = (AVRational){info->fps_num, info->fps_den};
    enc->max_b_frames = 0;
    enc->thread_count = o->threads;
    if (global_header) enc->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
    int64_t bits = (int64_t)(o->kbps * 1000.0);
    if (!strcmp(o->rc, "cbr")) {
        enc->bit_rate = bits;
        enc->rc_max_rate = bits;
        enc->rc_buffer_size = (int)(bits * o->buffer_s);
    } else {
        av_opt_set_double(enc->priv_data, "crf", o->crf, 0);
    }
    av_opt_set(enc->priv_data, "preset", o->preset, 0);
    if (!strcmp(o->encoder, "libx264")) {
        av_opt_set(enc->priv_data, "tune", "zerolatency", 0);
        av_opt_set_int(enc->priv_data, "aq-mode", o->aq_mode, 0);
        av_opt_set_double(enc->priv_data, "aq-strength", o->aq_strength, 0);
    } else if (!strcmp(o->encoder, "libx265")) {
        av_opt_set(enc->priv_data, "tune", "zerolatency", 0);
    } else if (!strncmp(o->encoder, "libvpx", 6)) {
        /* libvpx honours the ROI only in real-time mode, at cpu-used >= 5, without AQ. */
        av_opt_set(enc->priv_data, "deadline", "realtime", 0);
        av_opt_set_int(enc->priv_data, "cpu-used", 5, 0);
        av_opt_set_int(enc->priv_data, "aq-mode", 0, 0);
    }
    int err = avcodec_open2(enc, codec, NULL);
    if (err < 0) {
        avcodec_free_context(&enc);
        return fail_av("cannot open the encoder", err);
    }
    *out = enc;
    return 0;
}

/* The rectangle's QP offset: linear in its score between the weakest and the best
 * rectangle of the frame (the mapping of mroi_get_qp_map). */
static int rect_offset(const options *o, float score, float weakest, float best) {
    float span = best - weakest;
    float t = span > 0.0f ? (score - weakest) / span : 1.0f;
    if (t < 0.0f) t = 0.0f;
    if (t > 1.0f) t = 1.0f;
    return (int)lroundf((float)o->weakest_offset + t * (float)(o->qp_offset - o->weakest_offset));
}

/* Replaces the frame's regions of interest by the rectangles (a zero offset over the
 * whole frame when there are none); `given_offsets`: each rectangle's score is its offset. */
static int attach_rois(AVFrame *frame, const options *o, const mroi_rect *rects, uint32_t count, int given_offsets,
                       FILE *log, long index) {
    av_frame_remove_side_data(frame, AV_FRAME_DATA_REGIONS_OF_INTEREST);
    uint32_t regions = count ? count : 1;
    AVFrameSideData *sd =
        av_frame_new_side_data(frame, AV_FRAME_DATA_REGIONS_OF_INTEREST, regions * sizeof(AVRegionOfInterest));
    if (!sd) return fail("out of memory", NULL);
    AVRegionOfInterest *roi = (AVRegionOfInterest *)sd->data;
    if (!count) {
        roi[0] = (AVRegionOfInterest){sizeof *roi, 0, frame->height, 0, frame->width, {0, 1}};
    }
    if (log) fprintf(log, "{\"frame\":%ld,\"rois\":[", index);
    for (uint32_t i = 0; i < count; i++) {
        const mroi_rect *r = &rects[i];
        int offset = given_offsets ? (int)r->score : rect_offset(o, r->score, rects[count - 1].score, rects[0].score);
        roi[i].self_size = sizeof *roi;
        roi[i].left = r->x;
        roi[i].right = r->x + (int)r->width;
        roi[i].top = r->y;
        roi[i].bottom = r->y + (int)r->height;
        roi[i].qoffset = (AVRational){offset, QP_RANGE};
        if (log) fprintf(log, "%s[%d,%d,%u,%u,%d]", i ? "," : "", r->x, r->y, r->width, r->height, offset);
    }
    if (log) fputs("]}\n", log);
    return 0;
}

/* The next line of a --rois-from file as rectangles (the offset in place of the score):
 * the count, or -1 at the end of the file or on a line that is not `{"frame":N,"rois":[...]}`. */
static int read_regions(FILE *in, mroi_rect *rects, uint32_t capacity) {
    static char line[1 << 16];
    if (!fgets(line, sizeof line, in)) return -1;
    const char *p = strstr(line, "\"rois\":[");
    if (!p) return -1;
    p += 8;
    uint32_t count = 0;
    int x, y, offset, used;
    unsigned w, h;
    while (count < capacity && sscanf(p, " [%d,%d,%u,%u,%d]%n", &x, &y, &w, &h, &offset, &used) == 5) {
        rects[count++] = (mroi_rect){x, y, w, h, (float)offset};
        p += used;
        if (*p == ',') p++;
    }
    return (int)count;
}

/* Marks the macroblocks `r` overlaps in `map` (cleared first when `first`); returns how
 * many it newly marked. */
static unsigned macroblocks_of(const mroi_rect *r, uint32_t cols, uint32_t rows, int8_t *map, int first) {
    if (first) memset(map, 0, (size_t)cols * rows);
    unsigned marked = 0;
    uint32_t x0 = (uint32_t)(r->x < 0 ? 0 : r->x) / MACROBLOCK, y0 = (uint32_t)(r->y < 0 ? 0 : r->y) / MACROBLOCK;
    uint32_t x1 = ((uint32_t)r->x + r->width + MACROBLOCK - 1) / MACROBLOCK, y1 = ((uint32_t)r->y + r->height + MACROBLOCK - 1) / MACROBLOCK;
    for (uint32_t y = y0; y < y1 && y < rows; y++)
        for (uint32_t x = x0; x < x1 && x < cols; x++) {
            marked += map[y * cols + x] == 0;
            map[y * cols + x] = 1;
        }
    return marked;
}

/* The in-process decoder of --decoded: every packet written is decoded, every picture
 * appended to a Y4M file. */
typedef struct {
    AVCodecContext *dec;
    AVFrame *picture;
    FILE *out;
} decoder;

static int open_decoder(decoder *d, const AVCodecContext *enc, const y4m_info *info, const char *path) {
    const AVCodec *codec = avcodec_find_decoder(enc->codec_id);
    if (!codec || !(d->dec = avcodec_alloc_context3(codec))) return fail("no decoder for the stream", NULL);
    if (enc->extradata_size > 0) {
        d->dec->extradata = av_mallocz((size_t)enc->extradata_size + AV_INPUT_BUFFER_PADDING_SIZE);
        if (!d->dec->extradata) return fail("out of memory", NULL);
        memcpy(d->dec->extradata, enc->extradata, (size_t)enc->extradata_size);
        d->dec->extradata_size = enc->extradata_size;
    }
    d->dec->thread_count = 1;
    if (avcodec_open2(d->dec, codec, NULL) < 0) return fail("cannot open the decoder", codec->name);
    if (!(d->picture = av_frame_alloc())) return fail("out of memory", NULL);
    if (!(d->out = fopen(path, "wb"))) return fail("cannot create", path);
    fprintf(d->out, "YUV4MPEG2 W%u H%u F%d:%d Ip A1:1 C420jpeg\n", info->width, info->height, info->fps_num,
            info->fps_den);
    return 0;
}

/* Decodes `pkt` (NULL: flush) and writes the pictures it completes. */
static int decode(decoder *d, const AVPacket *pkt) {
    if (!d->dec) return 0;
    int err = avcodec_send_packet(d->dec, pkt);
    if (err < 0) return fail_av("decoding the stream", err);
    while ((err = avcodec_receive_frame(d->dec, d->picture)) >= 0) {
        fputs("FRAME\n", d->out);
        for (int p = 0; p < 3; p++) {
            int w = p ? d->picture->width / 2 : d->picture->width, h = p ? d->picture->height / 2 : d->picture->height;
            for (int y = 0; y < h; y++) fwrite(d->picture->data[p] + (size_t)y * d->picture->linesize[p], 1, (size_t)w, d->out);
        }
    }
    return err == AVERROR(EAGAIN) || err == AVERROR_EOF ? 0 : fail_av("decoding the stream", err);
}

static void close_decoder(decoder *d) {
    avcodec_free_context(&d->dec);
    av_frame_free(&d->picture);
    if (d->out) fclose(d->out);
}

/* Sends `frame` (NULL: flush) and writes every packet the encoder gives back. */
static int encode(AVCodecContext *enc, AVFrame *frame, AVFormatContext *mux, AVPacket *pkt, int64_t *bytes,
                  decoder *dec) {
    int err = avcodec_send_frame(enc, frame);
    if (err < 0) return fail_av("avcodec_send_frame", err);
    for (;;) {
        err = avcodec_receive_packet(enc, pkt);
        if (err == AVERROR(EAGAIN) || err == AVERROR_EOF) return 0;
        if (err < 0) return fail_av("avcodec_receive_packet", err);
        *bytes += pkt->size;
        if (decode(dec, pkt)) return 1;
        av_packet_rescale_ts(pkt, enc->time_base, mux->streams[0]->time_base);
        pkt->stream_index = 0;
        err = av_interleaved_write_frame(mux, pkt);
        if (err < 0) return fail_av("writing the stream", err);
    }
}

static int parse_detector(const char *name, mroi_detector *detector) {
    static const struct { const char *name; mroi_detector value; } DETECTORS[] = {
        {"autoencoder", MROI_DETECTOR_AUTOENCODER}, {"frame_diff", MROI_DETECTOR_FRAME_DIFF},
        {"mean_filter", MROI_DETECTOR_MEAN_FILTER}, {"gmm", MROI_DETECTOR_GMM},
    };
    for (size_t i = 0; i < sizeof DETECTORS / sizeof DETECTORS[0]; i++) {
        if (!strcmp(DETECTORS[i].name, name)) {
            *detector = DETECTORS[i].value;
            return 0;
        }
    }
    return -1;
}

static int parse_motion(const char *name, mroi_motion *motion) {
    if (!strcmp(name, "auto")) *motion = MROI_MOTION_AUTO;
    else if (!strcmp(name, "on")) *motion = MROI_MOTION_ON;
    else if (!strcmp(name, "off")) *motion = MROI_MOTION_OFF;
    else return -1;
    return 0;
}

int main(int argc, char **argv) {
    options o = {.encoder = "libx264", .rc = "cbr", .preset = "veryfast", .kbps = 400, .buffer_s = 0.5,
                 .crf = 28, .aq_strength = 0.01, .qp_offset = -8, .aq_mode = 1, .threads = 1};
    int weakest_given = 0;
    mroi_config cfg;
    mroi_config_default(&cfg);
    cfg.detector = MROI_DETECTOR_AUTOENCODER;
    cfg.align_px = MACROBLOCK;
    for (int i = 1; i < argc; i++) {
        const char *arg = argv[i], *value = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(arg, "--merge")) { cfg.merge = 1; continue; }
        if (!strcmp(arg, "--no-roi")) { o.no_roi = 1; continue; }
        if (arg[0] != '-') {
            if (!o.input) o.input = arg;
            else if (!o.output) o.output = arg;
            else return fail("unexpected argument", arg);
            continue;
        }
        if (!value) return fail("missing value for", arg);
        i++;
        if (!strcmp(arg, "--attitude")) o.attitude = value;
        else if (!strcmp(arg, "--detector")) { if (parse_detector(value, &cfg.detector)) return fail("unknown detector", value); }
        else if (!strcmp(arg, "--model")) cfg.model_path = value;
        else if (!strcmp(arg, "--focal")) cfg.focal_length_px = strtof(value, NULL);
        else if (!strcmp(arg, "--bandwidth")) cfg.bandwidth = strtof(value, NULL);
        else if (!strcmp(arg, "--motion")) { if (parse_motion(value, &cfg.motion)) return fail("--motion takes auto, on or off, not", value); }
        else if (!strcmp(arg, "--encoder")) o.encoder = value;
        else if (!strcmp(arg, "--kbps")) o.kbps = strtod(value, NULL);
        else if (!strcmp(arg, "--rc")) o.rc = value;
        else if (!strcmp(arg, "--buffer")) o.buffer_s = strtod(value, NULL);
        else if (!strcmp(arg, "--crf")) o.crf = strtod(value, NULL);
        else if (!strcmp(arg, "--qp-offset")) o.qp_offset = atoi(value);
        else if (!strcmp(arg, "--weakest-offset")) { o.weakest_offset = atoi(value); weakest_given = 1; }
        else if (!strcmp(arg, "--aq-mode")) o.aq_mode = atoi(value);
        else if (!strcmp(arg, "--aq-strength")) o.aq_strength = strtod(value, NULL);
        else if (!strcmp(arg, "--preset")) o.preset = value;
        else if (!strcmp(arg, "--threads")) o.threads = atoi(value);
        else if (!strcmp(arg, "--rois-out")) o.rois_out = value;
        else if (!strcmp(arg, "--rois-from")) o.rois_from = value;
        else if (!strcmp(arg, "--decoded")) o.decoded = value;
        else return fail("unknown option", arg);
    }
    if (!weakest_given) o.weakest_offset = o.qp_offset;
    if (!o.input || !o.output) {
        fprintf(stderr, "usage: roi_encode INPUT.y4m OUTPUT [--attitude CSV] [--detector NAME] [--model ONNX]\n"
                        "        [--focal PX] [--bandwidth P] [--motion auto|on|off] [--merge]\n"
                        "        [--encoder libx264|libx265|libvpx-vp9]\n"
                        "        [--kbps 400] [--rc cbr|crf] [--buffer 0.5] [--crf 28] [--qp-offset -8]\n"
                        "        [--weakest-offset Q] [--aq-mode 1] [--aq-strength 0.01] [--preset veryfast]\n"
                        "        [--threads 1] [--rois-out ROIS.jsonl] [--rois-from ROIS.jsonl]\n"
                        "        [--no-roi] [--decoded OUT.y4m]\n");
        return 2;
    }
    if (check_settings(&o)) return 1;

    FILE *in = fopen(o.input, "rb");
    if (!in) return fail("cannot open", o.input);
    y4m_info info;
    int header = y4m_read_header(in, &info);
    if (header != 0 || info.mono) return fail("not an 8-bit 4:2:0 Y4M file", o.input);
    FILE *att_file = NULL;
    if (o.attitude && !(att_file = fopen(o.attitude, "r"))) return fail("cannot open", o.attitude);
    FILE *log = NULL;
    if (o.rois_out && !(log = fopen(o.rois_out, "w"))) return fail("cannot create", o.rois_out);
    FILE *regions = NULL;
    if (o.rois_from && !(regions = fopen(o.rois_from, "r"))) return fail("cannot open", o.rois_from);

    cfg.width = info.width;
    cfg.height = info.height;
    cfg.format = MROI_PIXEL_I420;
    mroi_context *ctx = NULL;
    if (mroi_create(&cfg, &ctx) != MROI_OK) return fail("mroi_create", mroi_last_error(NULL));

    AVFormatContext *mux = NULL;
    int err = avformat_alloc_output_context2(&mux, NULL, NULL, o.output);
    if (err < 0 || !mux) return fail("no container for the output name", o.output);
    AVCodecContext *enc = NULL;
    if (open_encoder(&o, &info, (mux->oformat->flags & AVFMT_GLOBALHEADER) != 0, &enc)) return 1;
    AVStream *stream = avformat_new_stream(mux, NULL);
    if (!stream) return fail("out of memory", NULL);
    stream->time_base = enc->time_base;
    if ((err = avcodec_parameters_from_context(stream->codecpar, enc)) < 0) return fail_av("stream parameters", err);
    if ((err = avio_open(&mux->pb, o.output, AVIO_FLAG_WRITE)) < 0) return fail_av("cannot create the output", err);
    if ((err = avformat_write_header(mux, NULL)) < 0) return fail_av("writing the header", err);
    decoder dec = {NULL, NULL, NULL};
    if (o.decoded && open_decoder(&dec, enc, &info, o.decoded)) return 1;

    size_t luma_size = (size_t)info.width * info.height, frame_size = luma_size * 3 / 2;
    unsigned char *buf = malloc(frame_size);
    uint32_t capacity = cfg.grid_cols * cfg.grid_rows;
    mroi_rect *rects = malloc(capacity * sizeof *rects);
    uint32_t mb_cols = (info.width + MACROBLOCK - 1) / MACROBLOCK, mb_rows = (info.height + MACROBLOCK - 1) / MACROBLOCK;
    int8_t *qp_map = malloc((size_t)mb_cols * mb_rows);
    AVFrame *frame = av_frame_alloc();
    AVPacket *pkt = av_packet_alloc();
    if (!buf || !rects || !qp_map || !frame || !pkt) return fail("out of memory", NULL);
    frame->format = AV_PIX_FMT_YUV420P;
    frame->width = (int)info.width;
    frame->height = (int)info.height;
    if ((err = av_frame_get_buffer(frame, 0)) < 0) return fail_av("frame buffer", err);

    mroi_frame planes;
    memset(&planes, 0, sizeof planes);
    planes.width = info.width;
    planes.height = info.height;
    planes.format = MROI_PIXEL_I420;
    planes.planes[0] = buf;
    planes.planes[1] = buf + luma_size;
    planes.planes[2] = buf + luma_size + luma_size / 4;
    planes.strides[0] = info.width;
    planes.strides[1] = planes.strides[2] = info.width / 2;

    int status = 0;
    long index = 0;
    int64_t bytes = 0;
    double library_s = 0, encoder_s = 0, offset_blocks = 0;
    for (;; index++) {
        int got = y4m_read_frame(in, buf, frame_size);
        if (got == 0) break;
        if (got < 0) { status = fail("truncated or malformed frame in", o.input); break; }
        mroi_attitude att;
        const mroi_attitude *att_ptr = read_attitude(att_file, &att);
        double start = now_s();
        planes.timestamp_us = (int64_t)(index * 1e6 * info.fps_den / info.fps_num);
        uint32_t count = 0;
        if (o.no_roi) {
            /* the baseline: neither the library nor side data */
        } else if (regions) {
            int read = read_regions(regions, rects, capacity);
            if (read < 0) { status = fail("too few or malformed lines in", o.rois_from); break; }
            count = (uint32_t)read;
            for (uint32_t i = 0; i < count; i++) offset_blocks += macroblocks_of(&rects[i], mb_cols, mb_rows, qp_map, i == 0);
        } else {
            mroi_status s = mroi_push_frame(ctx, &planes, att_ptr);
            if (s == MROI_OK) s = mroi_get_rois(ctx, rects, capacity, &count);
            if (s == MROI_OK) s = mroi_get_qp_map(ctx, MACROBLOCK, qp_map, mb_cols, mb_rows, -1, -1);
            if (s != MROI_OK) { status = fail("libmaritime_roi", mroi_last_error(ctx)); break; }
            for (size_t b = 0; b < (size_t)mb_cols * mb_rows; b++) offset_blocks += qp_map[b] != 0;
        }
        library_s += now_s() - start;

        start = now_s();
        if ((err = av_frame_make_writable(frame)) < 0) { status = fail_av("frame buffer", err); break; }
        for (int p = 0; p < 3; p++) {
            unsigned w = p ? info.width / 2 : info.width, h = p ? info.height / 2 : info.height;
            for (unsigned y = 0; y < h; y++)
                memcpy(frame->data[p] + (size_t)y * frame->linesize[p], planes.planes[p] + (size_t)y * w, w);
        }
        frame->pts = index;
        if (!o.no_roi && attach_rois(frame, &o, rects, count, regions != NULL, log, index)) { status = 1; break; }
        if (encode(enc, frame, mux, pkt, &bytes, &dec)) { status = 1; break; }
        encoder_s += now_s() - start;
    }
    if (!status) status = encode(enc, NULL, mux, pkt, &bytes, &dec);
    if (!status) status = decode(&dec, NULL);
    if (!status && (err = av_write_trailer(mux)) < 0) status = fail_av("writing the trailer", err);
    if (!status && index > 0) {
        double seconds = (double)index * info.fps_den / info.fps_num;
        fprintf(stderr,
                "roi_encode: %ld frames, %.1f kbit/s (target %.0f), %.2f%% of macroblocks offset, library %.2f ms "
                "and encoder %.2f ms per frame, stream to %s\n",
                index, (double)bytes * 8 / seconds / 1000, o.kbps,
                100.0 * offset_blocks / ((double)index * mb_cols * mb_rows), 1e3 * library_s / (double)index,
                1e3 * encoder_s / (double)index, o.output);
    }
    close_decoder(&dec);
    avio_closep(&mux->pb);
    avformat_free_context(mux);
    avcodec_free_context(&enc);
    av_frame_free(&frame);
    av_packet_free(&pkt);
    mroi_destroy(&ctx);
    free(buf);
    free(rects);
    free(qp_map);
    fclose(in);
    if (att_file) fclose(att_file);
    if (log) fclose(log);
    if (regions) fclose(regions);
    return status;
}
