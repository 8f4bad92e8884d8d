# Builds the C demo and the C++ example against libmaritime_roi.
#   make                      # uses ../target/release (run `cargo build --release` first)
#   make LIBDIR=../target/debug
LIBDIR ?= ../target/release
INCLUDE ?= ../include
CC ?= cc
CXX ?= c++
CFLAGS ?= -O2 -g
CXXFLAGS ?= -O2 -g
WARN_C = -std=c99 -Wall -Wextra -Werror -pedantic
WARN_CXX = -std=c++11 -Wall -Wextra -Werror
LDLIBS = -L$(LIBDIR) -lmaritime_roi -Wl,-rpath,$(abspath $(LIBDIR)) -lm
# Output paths (the test suite builds into a temporary folder).
DEMO ?= demo
EXAMPLE_CPP ?= example_cpp

all: $(DEMO) $(EXAMPLE_CPP)

$(DEMO): demo.c $(INCLUDE)/maritime_roi.h
	$(CC) $(WARN_C) $(CFLAGS) -I$(INCLUDE) -o $@ demo.c $(LDLIBS)

$(EXAMPLE_CPP): example.cpp $(INCLUDE)/maritime_roi.h
	$(CXX) $(WARN_CXX) $(CXXFLAGS) -I$(INCLUDE) -o $@ example.cpp $(LDLIBS)

clean:
	rm -f demo example_cpp

.PHONY: all clean
