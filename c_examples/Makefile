# Builds the C demo, the C++ example and the Jetson V4L2 example against libmaritime_roi, and, where FFmpeg's
# development files are installed (Debian: libavcodec-dev libavformat-dev libavutil-dev)
# and the C compiler links them, the encoder example roi_encode, its checker qp_dump
# and the KLV example klv_roi.
#   make                      # uses ../target/release (run `cargo build --release` first)
#   make LIBDIR=../target/debug
#   make USE_PKG_CONFIG=1     # against an installed copy (`make install` at the top):
#                             # pkg-config --cflags --libs maritime_roi
# Cross builds: make CC=aarch64-linux-gnu-gcc CXX=aarch64-linux-gnu-g++ ...
LIBDIR ?= ../target/release
INCLUDE ?= ../include
# make's built-in defaults (cc, g++) count as unset here; the environment and the
# command line still win.
ifeq ($(origin CC),default)
CC = cc
endif
ifeq ($(origin CXX),default)
CXX = c++
endif
PKG_CONFIG ?= pkg-config
CFLAGS ?= -O2 -g
CXXFLAGS ?= -O2 -g
WARN_C = -std=c99 -Wall -Wextra -Werror -pedantic
WARN_CXX = -std=c++11 -Wall -Wextra -Werror
ifeq ($(USE_PKG_CONFIG),1)
MROI_CFLAGS := $(shell $(PKG_CONFIG) --cflags maritime_roi)
LDLIBS := $(shell $(PKG_CONFIG) --libs maritime_roi) -lm
HEADER =
else
MROI_CFLAGS = -I$(INCLUDE)
LDLIBS = -L$(LIBDIR) -lmaritime_roi -Wl,-rpath,$(abspath $(LIBDIR)) -lm
HEADER = $(INCLUDE)/maritime_roi.h
endif
# Output paths (the test suite builds into a temporary folder).
DEMO ?= demo
EXAMPLE_CPP ?= example_cpp
ROI_ENCODE ?= roi_encode
QP_DUMP ?= qp_dump
JETSON_V4L2_ROI ?= jetson_v4l2_roi
KLV_ROI ?= klv_roi
# FFmpeg's libraries for roi_encode: WITH_LIBAV=auto builds it when pkg-config finds
# them and $(CC) links them (not so in a cross build against the host's copies).
WITH_LIBAV ?= auto
LIBAV_CFLAGS := $(shell $(PKG_CONFIG) --cflags libavformat libavcodec libavutil 2>/dev/null)
LIBAV_LIBS := $(shell $(PKG_CONFIG) --libs libavformat libavcodec libavutil 2>/dev/null)
ifeq ($(WITH_LIBAV),auto)
WITH_LIBAV := $(shell printf 'int main(void){return 0;}' | $(CC) -x c - $(LIBAV_LIBS) -o /dev/null 2>/dev/null && [ -n '$(LIBAV_LIBS)' ] && echo 1 || echo 0)
endif
ALL = $(DEMO) $(EXAMPLE_CPP) $(JETSON_V4L2_ROI)
ifeq ($(WITH_LIBAV),1)
ALL += $(ROI_ENCODE) $(QP_DUMP) $(KLV_ROI)
endif

all: $(ALL)

$(DEMO): demo.c y4m_io.h $(HEADER)
	$(CC) $(WARN_C) $(CFLAGS) $(MROI_CFLAGS) -o $@ demo.c $(LDLIBS)

$(ROI_ENCODE): roi_encode.c y4m_io.h $(HEADER)
	@[ "$(WITH_LIBAV)" = 1 ] || { echo "roi_encode needs FFmpeg's development files (Debian: apt-get install libavcodec-dev libavformat-dev libavutil-dev)" >&2; exit 1; }
	$(CC) $(WARN_C) $(CFLAGS) $(MROI_CFLAGS) $(LIBAV_CFLAGS) -o $@ roi_encode.c $(LIBAV_LIBS) $(LDLIBS)

$(KLV_ROI): klv_roi.c y4m_io.h $(HEADER)
	@[ "$(WITH_LIBAV)" = 1 ] || { echo "klv_roi needs FFmpeg's development files (Debian: apt-get install libavcodec-dev libavformat-dev libavutil-dev)" >&2; exit 1; }
	$(CC) $(WARN_C) $(CFLAGS) $(MROI_CFLAGS) $(LIBAV_CFLAGS) -o $@ klv_roi.c $(LIBAV_LIBS) $(LDLIBS)

$(QP_DUMP): qp_dump.c
	@[ "$(WITH_LIBAV)" = 1 ] || { echo "qp_dump needs FFmpeg's development files (Debian: apt-get install libavcodec-dev libavformat-dev libavutil-dev)" >&2; exit 1; }
	$(CC) $(WARN_C) $(CFLAGS) $(LIBAV_CFLAGS) -o $@ qp_dump.c $(LIBAV_LIBS)

# The Jetson example builds anywhere (its V4L2 structure is declared locally); on a
# Jetson, add CFLAGS+=-DMROI_WITH_NVIDIA_V4L2 and the NVIDIA headers' folder to use them.
$(JETSON_V4L2_ROI): jetson_v4l2_roi.c y4m_io.h $(HEADER)
	$(CC) $(WARN_C) $(CFLAGS) $(MROI_CFLAGS) -o $@ jetson_v4l2_roi.c $(LDLIBS)

$(EXAMPLE_CPP): example.cpp $(HEADER)
	$(CXX) $(WARN_CXX) $(CXXFLAGS) $(MROI_CFLAGS) -o $@ example.cpp $(LDLIBS)

clean:
	rm -f demo example_cpp roi_encode qp_dump jetson_v4l2_roi klv_roi

.PHONY: all clean
