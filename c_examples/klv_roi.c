/*
 * klv_roi.c - the library driven by the attitude a drone's video carries: reads an
 * MPEG-TS file with libavformat, decodes its video, parses its MISB ST 0601 KLV data
 * stream with mroi_attitude_from_klv, pushes the samples into the attitude stream
 * (mroi_push_attitude) and the frames without an attitude of their own
 * (mroi_push_frame(ctx, &frame, NULL)), so the library interpolates each frame's
 * attitude to its time. Prints one JSON line per frame:
 * {"frame":N,"pts_us":T,"attitude":SOURCE,"rois":[[x,y,w,h],...]}.
 *
 *   klv_roi INPUT.ts [--focal PX] [--detector NAME] [--attitude FILE.csv]
 *       --attitude: pass each frame this CSV's attitude instead (one line per frame:
 *       altitude_m,pitch_rad,roll_rad,yaw_rad), the KLV stream ignored; for comparing
 *   klv_roi --make-clip INPUT.y4m ATTITUDE.csv OUTPUT.ts DECODED.csv
 *       writes a test clip: the Y4M's frames as MPEG-2 video (intra only, fine
 *       quantiser) with a KLV packet per frame (platform pitch and roll from the CSV,
 *       sensor true altitude, time stamp), and DECODED.csv with the attitude the
 *       packets carry after quantisation (what --attitude takes to give the same
 *       rectangles as the KLV stream)
 *
 * How the streams are matched: every packet's pts (video frames and KLV packets alike)
 * is turned into microseconds of the container's clock; the samples and the frames
 * share that clock, as mroi_attitude_sample.pts_us and mroi_frame.timestamp_us must.
 */
#include "y4m_io.h"

#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/imgutils.h>

#include <stdint.h>

static const double KLV_PI = 3.14159265358979323846;

static int fail(const char *what, const char *detail) {
    fprintf(stderr, "klv_roi: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
    return 1;
}

static int64_t to_us(int64_t pts, AVRational time_base) {
    return av_rescale_q(pts, time_base, (AVRational){1, 1000000});
}

/* --- Writing a test clip ------------------------------------------------------------ */

/* The UAS Datalink Local Set's key. */
static const uint8_t UAS_KEY[16] = {0x06, 0x0E, 0x2B, 0x34, 0x02, 0x0B, 0x01, 0x01,
                                    0x0E, 0x01, 0x03, 0x01, 0x01, 0x00, 0x00, 0x00};

static size_t put_item(uint8_t *at, uint8_t tag, const uint8_t *value, uint8_t size) {
    at[0] = tag;
    at[1] = size;
    memcpy(at + 2, value, size);
    return 2u + size;
}

static void be16(uint8_t *out, uint32_t v) { out[0] = (uint8_t)(v >> 8); out[1] = (uint8_t)v; }
static void be32(uint8_t *out, uint32_t v) {
    for (int i = 0; i < 4; i++) out[i] = (uint8_t)(v >> (24 - 8 * i));
}

/* One ST 0601 packet: time stamp (tag 2), platform pitch and roll (tags 6, 7, or the
 * out-of-range value there and tags 90, 91), sensor true altitude (15), sensor relative
 * elevation 0 (19), checksum (1). Returns its length. */
static size_t klv_packet(uint8_t *out, uint64_t time_us, double pitch_deg, double roll_deg,
                         double altitude_m) {
    uint8_t value[8], *body = out + 17;
    size_t n = 0;
    for (int i = 0; i < 8; i++) value[i] = (uint8_t)(time_us >> (56 - 8 * i));
    n += put_item(body + n, 2, value, 8);
    int short_pitch = fabs(pitch_deg) <= 20.0, short_roll = fabs(roll_deg) <= 50.0;
    be16(value, short_pitch ? (uint16_t)(int16_t)lround(pitch_deg / 20.0 * 32767.0) : 0x8000);
    n += put_item(body + n, 6, value, 2);
    be16(value, short_roll ? (uint16_t)(int16_t)lround(roll_deg / 50.0 * 32767.0) : 0x8000);
    n += put_item(body + n, 7, value, 2);
    be16(value, (uint32_t)lround((altitude_m + 900.0) / 19900.0 * 65535.0));
    n += put_item(body + n, 15, value, 2);
    be32(value, 0);
    n += put_item(body + n, 19, value, 4);
    if (!short_pitch) {
        be32(value, (uint32_t)(int32_t)lround(pitch_deg / 90.0 * 2147483647.0));
        n += put_item(body + n, 90, value, 4);
    }
    if (!short_roll) {
        be32(value, (uint32_t)(int32_t)lround(roll_deg / 90.0 * 2147483647.0));
        n += put_item(body + n, 91, value, 4);
    }
    memcpy(out, UAS_KEY, 16);
    out[16] = (uint8_t)(n + 4);
    body[n] = 1;
    body[n + 1] = 2;
    size_t total = 17 + n + 2;
    uint16_t sum = 0;
    for (size_t i = 0; i < total; i++) sum = (uint16_t)(sum + (i % 2 == 0 ? out[i] << 8 : out[i]));
    be16(out + total, sum);
    return total + 2;
}

static int make_clip(const char *y4m, const char *csv_path, const char *ts, const char *decoded_csv) {
    FILE *in = fopen(y4m, "rb"), *csv = fopen(csv_path, "r"), *out_csv = fopen(decoded_csv, "w");
    y4m_info info;
    if (!in || !csv || !out_csv || y4m_read_header(in, &info) != 0 || info.mono)
        return fail("cannot read the Y4M (4:2:0) or the CSV, or write", decoded_csv);
    AVFormatContext *mux = NULL;
    if (avformat_alloc_output_context2(&mux, NULL, "mpegts", ts) < 0) return fail("no mpegts muxer", ts);
    const AVCodec *codec = avcodec_find_encoder(AV_CODEC_ID_MPEG2VIDEO);
    AVCodecContext *enc = codec ? avcodec_alloc_context3(codec) : NULL;
    if (!enc) return fail("no MPEG-2 encoder", NULL);
    enc->width = (int)info.width;
    enc->height = (int)info.height;
    enc->pix_fmt = AV_PIX_FMT_YUV420P;
    enc->time_base = (AVRational){info.fps_den, info.fps_num};
    enc->framerate = (AVRational){info.fps_num, info.fps_den};
    enc->gop_size = 0;
    enc->flags |= AV_CODEC_FLAG_QSCALE;
    enc->global_quality = FF_QP2LAMBDA * 2;
    enc->bit_rate = 0;
    if (mux->oformat->flags & AVFMT_GLOBALHEADER) enc->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
    if (avcodec_open2(enc, codec, NULL) < 0) return fail("cannot open the MPEG-2 encoder", NULL);
    AVStream *video = avformat_new_stream(mux, NULL), *data = avformat_new_stream(mux, NULL);
    avcodec_parameters_from_context(video->codecpar, enc);
    video->time_base = enc->time_base;
    data->codecpar->codec_type = AVMEDIA_TYPE_DATA;
    data->codecpar->codec_id = AV_CODEC_ID_SMPTE_KLV;
    data->time_base = enc->time_base;
    if (avio_open(&mux->pb, ts, AVIO_FLAG_WRITE) < 0 || avformat_write_header(mux, NULL) < 0)
        return fail("cannot write", ts);
    AVFrame *frame = av_frame_alloc();
    frame->format = AV_PIX_FMT_YUV420P;
    frame->width = enc->width;
    frame->height = enc->height;
    av_frame_get_buffer(frame, 0);
    AVPacket *packet = av_packet_alloc();
    size_t luma = (size_t)info.width * info.height, size = luma * 3 / 2;
    unsigned char *pixels = malloc(size);
    mroi_attitude att;
    fprintf(out_csv, "altitude_m,pitch_rad,roll_rad,yaw_rad\n");
    for (int64_t t = 0; pixels && y4m_read_frame(in, pixels, size) == 1; t++) {
        if (!read_attitude(csv, &att)) return fail("the CSV has fewer lines than frames", csv_path);
        /* The packet, and the attitude it carries after quantisation. */
        uint8_t klv[128];
        size_t n = klv_packet(klv, 1700000000000000ull + (uint64_t)t * 40000, att.pitch_rad * 180.0 / KLV_PI,
                              att.roll_rad * 180.0 / KLV_PI, att.altitude_m);
        mroi_attitude_sample sample;
        mroi_klv_values values;
        if (mroi_attitude_from_klv(klv, n, 0, &sample, &values) != MROI_OK)
            return fail("the library refused the packet", mroi_last_error(NULL));
        fprintf(out_csv, "%.9g,%.9g,%.9g,nan\n", values.sensor_true_altitude_m,
                values.platform_pitch_deg * KLV_PI / 180.0, values.platform_roll_deg * KLV_PI / 180.0);
        AVPacket *meta = av_packet_alloc();
        av_new_packet(meta, (int)n);
        memcpy(meta->data, klv, n);
        meta->stream_index = data->index;
        meta->pts = meta->dts = av_rescale_q(t, enc->time_base, data->time_base);
        if (av_interleaved_write_frame(mux, meta) < 0) return fail("cannot write a KLV packet", NULL);
        av_packet_free(&meta);
        av_frame_make_writable(frame);
        for (unsigned y = 0; y < info.height; y++)
            memcpy(frame->data[0] + y * frame->linesize[0], pixels + y * info.width, info.width);
        for (unsigned y = 0; y < info.height / 2; y++) {
            memcpy(frame->data[1] + y * frame->linesize[1], pixels + luma + y * (info.width / 2), info.width / 2);
            memcpy(frame->data[2] + y * frame->linesize[2], pixels + luma + luma / 4 + y * (info.width / 2),
                   info.width / 2);
        }
        frame->pts = t;
        for (int ret = avcodec_send_frame(enc, frame); ret >= 0;) {
            ret = avcodec_receive_packet(enc, packet);
            if (ret < 0) break;
            av_packet_rescale_ts(packet, enc->time_base, video->time_base);
            packet->stream_index = video->index;
            av_interleaved_write_frame(mux, packet);
        }
    }
    avcodec_send_frame(enc, NULL);
    while (avcodec_receive_packet(enc, packet) >= 0) {
        av_packet_rescale_ts(packet, enc->time_base, video->time_base);
        packet->stream_index = video->index;
        av_interleaved_write_frame(mux, packet);
    }
    av_write_trailer(mux);
    avio_closep(&mux->pb);
    avformat_free_context(mux);
    avcodec_free_context(&enc);
    av_frame_free(&frame);
    av_packet_free(&packet);
    free(pixels);
    fclose(in);
    fclose(csv);
    fclose(out_csv);
    return 0;
}

/* --- Reading a clip ----------------------------------------------------------------- */

static const char *source_name(mroi_attitude_source source) {
    switch (source) {
    case MROI_ATTITUDE_FRAME: return "frame";
    case MROI_ATTITUDE_INTERPOLATED: return "interpolated";
    case MROI_ATTITUDE_EXTRAPOLATED: return "extrapolated";
    case MROI_ATTITUDE_STALE: return "stale";
    default: return "none";
    }
}

/* Decoded frames wait here until the KLV stream has reached their time (a sample at
 * or after it), so that their attitude is interpolated, not extrapolated; at most
 * QUEUE frames (then the oldest goes on with what the stream has). */
#define QUEUE 8

/* Pushes a decoded frame (pts in microseconds) and prints its line. */
static int push_decoded(mroi_context *ctx, const AVFrame *f, int64_t pts_us, const mroi_attitude *att,
                        unsigned index) {
    mroi_frame frame = {MROI_PIXEL_I420, (uint32_t)f->width, (uint32_t)f->height,
                        {f->data[0], f->data[1], f->data[2]},
                        {(uint32_t)f->linesize[0], (uint32_t)f->linesize[1], (uint32_t)f->linesize[2]},
                        pts_us};
    if (mroi_push_frame(ctx, &frame, att) != MROI_OK) return fail("mroi_push_frame", mroi_last_error(ctx));
    mroi_rect rects[4096];
    uint32_t count = 0;
    mroi_frame_info info = {sizeof info, 0, 0, 0, 0, 0};
    if (mroi_get_rois(ctx, rects, 4096, &count) != MROI_OK || mroi_get_frame_info(ctx, &info) != MROI_OK)
        return fail("mroi_get_rois", mroi_last_error(ctx));
    printf("{\"frame\":%u,\"pts_us\":%lld,\"attitude\":\"%s\",\"rois\":[", index, (long long)pts_us,
           source_name(info.attitude_source));
    for (uint32_t i = 0; i < count; i++)
        printf("%s[%d,%d,%u,%u]", i ? "," : "", rects[i].x, rects[i].y, rects[i].width, rects[i].height);
    printf("]}\n");
    return 0;
}

int main(int argc, char **argv) {
    if (argc == 6 && !strcmp(argv[1], "--make-clip")) return make_clip(argv[2], argv[3], argv[4], argv[5]);
    if (argc < 2 || argv[1][0] == '-') {
        fprintf(stderr, "usage: klv_roi INPUT.ts [--focal PX] [--detector NAME] [--attitude FILE.csv]\n"
                        "       klv_roi --make-clip INPUT.y4m ATTITUDE.csv OUTPUT.ts DECODED.csv\n");
        return 2;
    }
    mroi_config cfg;
    mroi_config_default(&cfg);
    cfg.detector = MROI_DETECTOR_AUTOENCODER;
    cfg.format = MROI_PIXEL_I420;
    const char *csv_path = NULL;
    for (int i = 2; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--focal")) cfg.focal_length_px = strtof(argv[i + 1], NULL);
        else if (!strcmp(argv[i], "--attitude")) csv_path = argv[i + 1];
        else if (!strcmp(argv[i], "--detector")) cfg.detector = detector_from_name(argv[i + 1]);
        else return fail("unknown option", argv[i]);
    }
    FILE *csv = csv_path ? fopen(csv_path, "r") : NULL;
    if (csv_path && !csv) return fail("cannot read", csv_path);
    AVFormatContext *demux = NULL;
    if (avformat_open_input(&demux, argv[1], NULL, NULL) < 0 || avformat_find_stream_info(demux, NULL) < 0)
        return fail("cannot read", argv[1]);
    int video = av_find_best_stream(demux, AVMEDIA_TYPE_VIDEO, -1, -1, NULL, 0), klv = -1;
    for (unsigned i = 0; i < demux->nb_streams; i++)
        if (demux->streams[i]->codecpar->codec_id == AV_CODEC_ID_SMPTE_KLV) klv = (int)i;
    if (video < 0) return fail("no video stream in", argv[1]);
    if (klv < 0 && !csv) return fail("no KLV data stream in", argv[1]);
    AVStream *vs = demux->streams[video];
    const AVCodec *codec = avcodec_find_decoder(vs->codecpar->codec_id);
    AVCodecContext *dec = codec ? avcodec_alloc_context3(codec) : NULL;
    if (!dec || avcodec_parameters_to_context(dec, vs->codecpar) < 0 || avcodec_open2(dec, codec, NULL) < 0)
        return fail("cannot decode the video of", argv[1]);
    if (dec->pix_fmt != AV_PIX_FMT_YUV420P) return fail("the video is not YUV 4:2:0", NULL);
    cfg.width = (uint32_t)dec->width;
    cfg.height = (uint32_t)dec->height;
    mroi_context *ctx = NULL;
    if (mroi_create(&cfg, &ctx) != MROI_OK) return fail("mroi_create", mroi_last_error(NULL));
    AVPacket *packet = av_packet_alloc();
    AVFrame *frame = av_frame_alloc();
    unsigned frames = 0;
    int status = 0;
    mroi_attitude att;
    AVFrame *queue[QUEUE];
    int queued = 0;
    int64_t newest_sample_us = INT64_MIN;
    /* Pushes the queued frames whose time the stream has reached (all with `flush`). */
#define DRAIN(flush)                                                                        \
    while (!status && queued > 0) {                                                         \
        int64_t pts_us = to_us(queue[0]->pts, vs->time_base);                               \
        if (!(flush) && !csv && pts_us > newest_sample_us && queued < QUEUE) break;         \
        const mroi_attitude *a = csv ? read_attitude(csv, &att) : NULL;                     \
        status = push_decoded(ctx, queue[0], pts_us, a, frames++);                         \
        av_frame_free(&queue[0]);                                                           \
        memmove(queue, queue + 1, (size_t)(--queued) * sizeof queue[0]);                    \
    }
    while (!status && av_read_frame(demux, packet) >= 0) {
        AVStream *st = demux->streams[packet->stream_index];
        if (packet->stream_index == klv && !csv) {
            mroi_attitude_sample sample;
            int64_t pts_us = to_us(packet->pts, st->time_base);
            if (mroi_attitude_from_klv(packet->data, (size_t)packet->size, pts_us, &sample, NULL) != MROI_OK)
                fprintf(stderr, "klv_roi: KLV packet at %lld us skipped: %s\n", (long long)pts_us,
                        mroi_last_error(NULL));
            else if (mroi_push_attitude(ctx, &sample) != MROI_OK)
                fprintf(stderr, "klv_roi: sample at %lld us refused: %s\n", (long long)pts_us,
                        mroi_last_error(ctx));
            else
                newest_sample_us = pts_us;
        } else if (packet->stream_index == video && avcodec_send_packet(dec, packet) >= 0) {
            while (avcodec_receive_frame(dec, frame) >= 0) {
                DRAIN(0)
                queue[queued++] = av_frame_clone(frame);
                av_frame_unref(frame);
            }
        }
        av_packet_unref(packet);
        DRAIN(0)
    }
    avcodec_send_packet(dec, NULL);
    while (avcodec_receive_frame(dec, frame) >= 0) {
        DRAIN(0)
        queue[queued++] = av_frame_clone(frame);
        av_frame_unref(frame);
    }
    DRAIN(1)
#undef DRAIN
    mroi_destroy(&ctx);
    av_frame_free(&frame);
    av_packet_free(&packet);
    avcodec_free_context(&dec);
    avformat_close_input(&demux);
    if (csv) fclose(csv);
    return status;
}
