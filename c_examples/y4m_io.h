/*
 * y4m_io.h - what the C examples share: reading 8-bit Y4M video (4:2:0 or mono) and
 * the attitude CSV (one line per frame: altitude_m,pitch_rad,roll_rad,yaw_rad; a header
 * line and empty or "nan" fields are allowed), and detector names. Header-only, for
 * copying with an example.
 */
#ifndef MROI_Y4M_IO_H
#define MROI_Y4M_IO_H

#include <maritime_roi.h>

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    unsigned width, height;
    /* Frame rate (the F token; 30:1 when missing). */
    int fps_num, fps_den;
    int mono;
    char header[512];
} y4m_info;

/* Reads the stream header line; returns 0 on success. */
static inline int y4m_read_header(FILE *in, y4m_info *info) {
    if (!fgets(info->header, sizeof info->header, in)) return -1;
    if (strncmp(info->header, "YUV4MPEG2 ", 10) != 0) return -1;
    if (!strchr(info->header, '\n')) return -1;
    info->width = info->height = 0;
    info->mono = 0;
    info->fps_num = 30;
    info->fps_den = 1;
    char copy[512];
    memcpy(copy, info->header, sizeof copy);
    for (char *tok = strtok(copy + 10, " \n"); tok; tok = strtok(NULL, " \n")) {
        if (tok[0] == 'W') info->width = (unsigned)strtoul(tok + 1, NULL, 10);
        else if (tok[0] == 'H') info->height = (unsigned)strtoul(tok + 1, NULL, 10);
        else if (tok[0] == 'F') {
            char *colon = NULL;
            long num = strtol(tok + 1, &colon, 10), den = colon && *colon == ':' ? strtol(colon + 1, NULL, 10) : 0;
            if (num <= 0 || den <= 0 || num > 1000000 || den > 1000000) return -1;
            info->fps_num = (int)num;
            info->fps_den = (int)den;
        }
        else if (tok[0] == 'C') {
            if (strncmp(tok, "Cmono", 5) == 0) info->mono = 1;
            else if (strncmp(tok, "C420", 4) != 0) return -2;
        }
    }
    if (info->width == 0 || info->height == 0 || info->width > 16384 || info->height > 16384) return -1;
    if (!info->mono && (info->width % 2 || info->height % 2)) return -1;
    return 0;
}

/* Reads one frame into buf; returns 1 on a frame, 0 at the end, -1 on a bad file. */
static inline int y4m_read_frame(FILE *in, unsigned char *buf, size_t size) {
    char line[256];
    if (!fgets(line, sizeof line, in)) return 0;
    if (strncmp(line, "FRAME", 5) != 0 || !strchr(line, '\n')) return -1;
    return fread(buf, 1, size, in) == size ? 1 : -1;
}

/* Parses one CSV line of four numbers; empty or unparsable fields become NaN. */
static inline int parse_attitude(const char *line, mroi_attitude *att) {
    float values[4];
    const char *p = line;
    int digits = 0;
    for (int i = 0; i < 4; i++) {
        char *end = NULL;
        errno = 0;
        float v = strtof(p, &end);
        if (end == p || errno) v = NAN;
        else digits = 1;
        values[i] = v;
        p = strchr(end ? end : p, ',');
        if (!p) {
            for (int j = i + 1; j < 4; j++) values[j] = NAN;
            break;
        }
        p++;
    }
    att->altitude_m = values[0];
    att->pitch_rad = values[1];
    att->roll_rad = values[2];
    att->yaw_rad = values[3];
    return digits;
}

/* The next frame's attitude from the CSV (header and blank lines skipped): `att`, or
 * NULL at the end of the file or without a file (unknown attitude). */
static inline const mroi_attitude *read_attitude(FILE *csv, mroi_attitude *att) {
    char line[512];
    while (csv && fgets(line, sizeof line, csv)) {
        if (parse_attitude(line, att) || line[0] == ',') return att;
    }
    return NULL;
}

/* The detector of a name (autoencoder, frame_diff, mean_filter, gmm), or an invalid
 * value that mroi_create refuses with MROI_ERROR_UNSUPPORTED. */
static inline mroi_detector detector_from_name(const char *name) {
    static const struct { const char *name; mroi_detector detector; } names[] = {
        {"frame_diff", MROI_DETECTOR_FRAME_DIFF}, {"mean_filter", MROI_DETECTOR_MEAN_FILTER},
        {"gmm", MROI_DETECTOR_GMM}, {"autoencoder", MROI_DETECTOR_AUTOENCODER}};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
        if (!strcmp(name, names[i].name)) return names[i].detector;
    return 99;
}

#endif /* MROI_Y4M_IO_H */
