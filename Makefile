# Builds and installs libmaritime_roi like any C library.
#
#   make                                   # cargo build --release
#   make install PREFIX=/usr/local         # (DESTDIR=/staging for packaging)
#   make uninstall PREFIX=/usr/local
#   make TARGET=aarch64-unknown-linux-gnu install PREFIX=/usr DESTDIR=/path/to/sysroot
#
# Installs:
#   $(LIBDIR)/libmaritime_roi.so.$(VERSION), stripped (its debug info split off into
#   $(LIBDIR)/debug/libmaritime_roi.so.$(VERSION).debug, named by a .gnu_debuglink), its
#   soname link libmaritime_roi.so.$(MAJOR) and the development link libmaritime_roi.so;
#   libmaritime_roi.a with its debug info stripped (the unstripped archive in
#   $(LIBDIR)/debug/libmaritime_roi.a, for firmware built with debug info);
#   $(INCLUDEDIR)/maritime_roi.h; $(LIBDIR)/pkgconfig/maritime_roi.pc;
#   $(LIBDIR)/cmake/maritime_roi/ (find_package(maritime_roi): targets
#   maritime_roi::maritime_roi and maritime_roi::maritime_roi_static).
#
# `make install` installs what is already built in $(BUILD_DIR) (it runs cargo only
# when the library is missing): run `make` first after changing the sources.

PREFIX ?= /usr/local
EXEC_PREFIX ?= $(PREFIX)
LIBDIR ?= $(EXEC_PREFIX)/lib
INCLUDEDIR ?= $(PREFIX)/include
PKGCONFIGDIR ?= $(LIBDIR)/pkgconfig
CMAKEDIR ?= $(LIBDIR)/cmake/maritime_roi
DESTDIR ?=
CARGO ?= cargo
INSTALL ?= install
# A Rust target triple for a cross build (empty: the host).
TARGET ?=
PROFILE ?= release

VERSION := $(shell sed -nE 's/^version = "([^"]+)"/\1/p' Cargo.toml | head -n 1)
MAJOR := $(word 1,$(subst ., ,$(VERSION)))

ifeq ($(TARGET),)
BUILD_DIR ?= target/$(PROFILE)
CARGO_TARGET_FLAG =
OBJCOPY ?= objcopy
else
BUILD_DIR ?= target/$(TARGET)/$(PROFILE)
CARGO_TARGET_FLAG = --target $(TARGET)
# The cross binutils of the target's GNU triple (aarch64-unknown-linux-gnu ->
# aarch64-linux-gnu-objcopy).
OBJCOPY ?= $(subst -unknown-,-,$(TARGET))-objcopy
endif
ifeq ($(PROFILE),dev)
CARGO_PROFILE_FLAG =
else
CARGO_PROFILE_FLAG = --profile $(PROFILE)
endif

SHARED = $(BUILD_DIR)/libmaritime_roi.so
STATIC = $(BUILD_DIR)/libmaritime_roi.a
# What a program linking the static library needs besides it (Rust's standard library
# on glibc Linux: `rustc --print native-static-libs`); the install test links with it.
STATIC_DEPS = -lgcc_s -lutil -lrt -lpthread -lm -ldl -lc

all: build

build:
	$(CARGO) build --locked -p maritime-roi $(CARGO_PROFILE_FLAG) $(CARGO_TARGET_FLAG)

$(SHARED) $(STATIC):
	$(CARGO) build --locked -p maritime-roi $(CARGO_PROFILE_FLAG) $(CARGO_TARGET_FLAG)

DEBUGDIR = $(DESTDIR)$(LIBDIR)/debug

# The shared library as distributions ship it: the debug info in a file of its own
# (--only-keep-debug), the library stripped of it and of unneeded symbols, with a
# .gnu_debuglink naming that file (and its CRC) for gdb and other debuggers.
install: $(SHARED) $(STATIC)
	$(INSTALL) -d $(DESTDIR)$(LIBDIR) $(DEBUGDIR) $(DESTDIR)$(INCLUDEDIR) $(DESTDIR)$(PKGCONFIGDIR) $(DESTDIR)$(CMAKEDIR)
	$(OBJCOPY) --only-keep-debug $(SHARED) $(DEBUGDIR)/libmaritime_roi.so.$(VERSION).debug
	chmod 644 $(DEBUGDIR)/libmaritime_roi.so.$(VERSION).debug
	$(OBJCOPY) --strip-unneeded --remove-section=.comment \
	    --add-gnu-debuglink=$(DEBUGDIR)/libmaritime_roi.so.$(VERSION).debug \
	    $(SHARED) $(DESTDIR)$(LIBDIR)/libmaritime_roi.so.$(VERSION)
	chmod 755 $(DESTDIR)$(LIBDIR)/libmaritime_roi.so.$(VERSION)
	ln -sf libmaritime_roi.so.$(VERSION) $(DESTDIR)$(LIBDIR)/libmaritime_roi.so.$(MAJOR)
	ln -sf libmaritime_roi.so.$(MAJOR) $(DESTDIR)$(LIBDIR)/libmaritime_roi.so
	$(INSTALL) -m 644 $(STATIC) $(DEBUGDIR)/libmaritime_roi.a
	$(OBJCOPY) --strip-debug $(STATIC) $(DESTDIR)$(LIBDIR)/libmaritime_roi.a
	chmod 644 $(DESTDIR)$(LIBDIR)/libmaritime_roi.a
	$(INSTALL) -m 644 include/maritime_roi.h $(DESTDIR)$(INCLUDEDIR)/maritime_roi.h
	sed -e 's|@PREFIX@|$(PREFIX)|g' -e 's|@EXEC_PREFIX@|$(EXEC_PREFIX)|g' \
	    -e 's|@LIBDIR@|$(LIBDIR)|g' -e 's|@INCLUDEDIR@|$(INCLUDEDIR)|g' \
	    -e 's|@VERSION@|$(VERSION)|g' -e 's|@STATIC_DEPS@|$(STATIC_DEPS)|g' \
	    packaging/maritime_roi.pc.in > $(DESTDIR)$(PKGCONFIGDIR)/maritime_roi.pc
	chmod 644 $(DESTDIR)$(PKGCONFIGDIR)/maritime_roi.pc
	sed -e 's|@VERSION@|$(VERSION)|g' -e 's|@MAJOR@|$(MAJOR)|g' \
	    -e 's|@STATIC_DEPS@|$(STATIC_DEPS)|g' \
	    -e 's|@LIBDIR_FROM_CMAKEDIR@|$(shell realpath -m --relative-to=$(CMAKEDIR) $(LIBDIR))|g' \
	    -e 's|@INCLUDEDIR_FROM_CMAKEDIR@|$(shell realpath -m --relative-to=$(CMAKEDIR) $(INCLUDEDIR))|g' \
	    packaging/maritime_roiConfig.cmake.in > $(DESTDIR)$(CMAKEDIR)/maritime_roiConfig.cmake
	sed -e 's|@VERSION@|$(VERSION)|g' \
	    packaging/maritime_roiConfigVersion.cmake.in > $(DESTDIR)$(CMAKEDIR)/maritime_roiConfigVersion.cmake
	chmod 644 $(DESTDIR)$(CMAKEDIR)/*.cmake

uninstall:
	rm -f $(DESTDIR)$(LIBDIR)/libmaritime_roi.so.$(VERSION) $(DESTDIR)$(LIBDIR)/libmaritime_roi.so.$(MAJOR) \
	    $(DESTDIR)$(LIBDIR)/libmaritime_roi.so $(DESTDIR)$(LIBDIR)/libmaritime_roi.a \
	    $(DEBUGDIR)/libmaritime_roi.so.$(VERSION).debug $(DEBUGDIR)/libmaritime_roi.a \
	    $(DESTDIR)$(INCLUDEDIR)/maritime_roi.h $(DESTDIR)$(PKGCONFIGDIR)/maritime_roi.pc \
	    $(DESTDIR)$(CMAKEDIR)/maritime_roiConfig.cmake $(DESTDIR)$(CMAKEDIR)/maritime_roiConfigVersion.cmake
	-rmdir $(DESTDIR)$(CMAKEDIR) $(DEBUGDIR)

.PHONY: all build install uninstall
