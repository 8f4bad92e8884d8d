# Builds the C demo and the C++ example against libmaritime_roi.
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

all: $(DEMO) $(EXAMPLE_CPP)

$(DEMO): demo.c $(HEADER)
	$(CC) $(WARN_C) $(CFLAGS) $(MROI_CFLAGS) -o $@ demo.c $(LDLIBS)

$(EXAMPLE_CPP): example.cpp $(HEADER)
	$(CXX) $(WARN_CXX) $(CXXFLAGS) $(MROI_CFLAGS) -o $@ example.cpp $(LDLIBS)

clean:
	rm -f demo example_cpp

.PHONY: all clean
