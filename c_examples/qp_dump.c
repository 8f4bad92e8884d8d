/*
 * qp_dump.c - reads back the quantiser an encoder actually used: decodes a stream
 * with libavcodec's `export_side_data=venc_params` (AV_FRAME_DATA_VIDEO_ENC_PARAMS;
 * H.264 and others) and prints, per frame, one JSON line with the QP of every block,
 * row-major: {"frame":N,"block":16,"cols":C,"rows":R,"qp":[...]}. To check that the
 * regions of interest reached the stream (roi_encode's test does), or to see what an
 * encoder's adaptive quantisation did.
 *
 *   qp_dump STREAM
 */
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/video_enc_params.h>

#include <stdio.h>
#include <stdlib.h>

static int fail(const char *what, const char *detail) {
    fprintf(stderr, "qp_dump: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
    return 1;
}

/* Prints the frame's block QPs; 1 when the frame carries none. */
static int print_qps(const AVFrame *frame, long index, int *qp, size_t capacity) {
    const AVFrameSideData *sd = av_frame_get_side_data(frame, AV_FRAME_DATA_VIDEO_ENC_PARAMS);
    if (!sd) return 1;
    const AVVideoEncParams *params = (const AVVideoEncParams *)sd->data;
    if (params->nb_blocks == 0) return 1;
    const AVVideoBlockParams *first = av_video_enc_params_block((AVVideoEncParams *)params, 0);
    int block = first->w > 0 ? first->w : 16;
    int cols = (frame->width + block - 1) / block, rows = (frame->height + block - 1) / block;
    if ((size_t)cols * rows > capacity) return 1;
    for (size_t i = 0; i < (size_t)cols * rows; i++) qp[i] = -1;
    for (unsigned i = 0; i < params->nb_blocks; i++) {
        const AVVideoBlockParams *b = av_video_enc_params_block((AVVideoEncParams *)params, i);
        int col = b->src_x / block, row = b->src_y / block;
        if (col >= 0 && col < cols && row >= 0 && row < rows) qp[row * cols + col] = params->qp + b->delta_qp;
    }
    printf("{\"frame\":%ld,\"block\":%d,\"cols\":%d,\"rows\":%d,\"qp\":[", index, block, cols, rows);
    for (int i = 0; i < cols * rows; i++) printf("%s%d", i ? "," : "", qp[i]);
    printf("]}\n");
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: qp_dump STREAM\n");
        return 2;
    }
    AVFormatContext *demux = NULL;
    if (avformat_open_input(&demux, argv[1], NULL, NULL) < 0) return fail("cannot open", argv[1]);
    if (avformat_find_stream_info(demux, NULL) < 0) return fail("no stream information in", argv[1]);
    const AVCodec *codec = NULL;
    int stream = av_find_best_stream(demux, AVMEDIA_TYPE_VIDEO, -1, -1, &codec, 0);
    if (stream < 0 || !codec) return fail("no decodable video stream in", argv[1]);
    AVCodecContext *dec = avcodec_alloc_context3(codec);
    if (!dec || avcodec_parameters_to_context(dec, demux->streams[stream]->codecpar) < 0)
        return fail("cannot set up the decoder", codec->name);
    dec->thread_count = 1;
    AVDictionary *opts = NULL;
    av_dict_set(&opts, "export_side_data", "venc_params", 0);
    if (avcodec_open2(dec, codec, &opts) < 0) return fail("cannot open the decoder", codec->name);
    av_dict_free(&opts);

    size_t capacity = 1 << 20;
    int *qp = malloc(capacity * sizeof *qp);
    AVPacket *pkt = av_packet_alloc();
    AVFrame *frame = av_frame_alloc();
    if (!qp || !pkt || !frame) return fail("out of memory", NULL);
    long index = 0;
    int status = 0, draining = 0;
    while (!status) {
        int err = draining ? 0 : av_read_frame(demux, pkt);
        if (err < 0) {
            draining = 1;
            avcodec_send_packet(dec, NULL);
        } else if (!draining) {
            if (pkt->stream_index == stream && avcodec_send_packet(dec, pkt) < 0) status = fail("cannot decode", argv[1]);
            av_packet_unref(pkt);
        }
        while (!status && (err = avcodec_receive_frame(dec, frame)) >= 0) {
            if (print_qps(frame, index++, qp, capacity))
                status = fail("the decoder exports no block QPs (libavcodec 59: H.264 only)", codec->name);
        }
        if (err == AVERROR_EOF) break;
    }
    av_frame_free(&frame);
    av_packet_free(&pkt);
    avcodec_free_context(&dec);
    avformat_close_input(&demux);
    free(qp);
    if (!status) fprintf(stderr, "qp_dump: %ld frames\n", index);
    return status;
}
