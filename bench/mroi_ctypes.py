"""ctypes binding of libmaritime_roi for the benchmark scripts (mirrors include/maritime_roi.h)."""
import ctypes
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

MROI_OK = 0
PIXEL = {"gray8": 0, "rgb24": 1, "bgr24": 2, "nv12": 3, "i420": 4}
DETECTOR = {"frame_diff": 0, "mean_filter": 1, "gmm": 2, "autoencoder": 3}


class Config(ctypes.Structure):
    _fields_ = [
        ("struct_size", ctypes.c_uint32),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("format", ctypes.c_uint32),
        ("detector", ctypes.c_uint32),
        ("downscale", ctypes.c_uint32),
        ("grid_cols", ctypes.c_uint32),
        ("grid_rows", ctypes.c_uint32),
        ("bandwidth", ctypes.c_float),
        ("max_rois", ctypes.c_uint32),
        ("merge", ctypes.c_uint32),
        ("momentum", ctypes.c_uint32),
        ("noise_passes", ctypes.c_uint32),
        ("history", ctypes.c_uint32),
        ("focal_length_px", ctypes.c_float),
        ("horizon_margin_px", ctypes.c_float),
        ("align_px", ctypes.c_uint32),
        ("gmm_history", ctypes.c_uint32),
        ("model_path", ctypes.c_char_p),
        ("model_data", ctypes.c_void_p),
        ("model_size", ctypes.c_size_t),
        ("backend", ctypes.c_void_p),
        ("simd", ctypes.c_uint32),
        ("threads", ctypes.c_uint32),
        ("calibrate", ctypes.c_uint32),
        ("motion", ctypes.c_uint32),
        ("scale_fit", ctypes.c_uint32),
        ("color_contrast", ctypes.c_uint32),
        ("whole_objects", ctypes.c_uint32),
        ("local_contrast", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32 * 7),
    ]


class Frame(ctypes.Structure):
    _fields_ = [
        ("format", ctypes.c_uint32),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("planes", ctypes.c_void_p * 3),
        ("strides", ctypes.c_uint32 * 3),
        ("timestamp_us", ctypes.c_int64),
    ]


class Attitude(ctypes.Structure):
    _fields_ = [(n, ctypes.c_float) for n in ("altitude_m", "pitch_rad", "roll_rad", "yaw_rad")]


class Rect(ctypes.Structure):
    _fields_ = [
        ("x", ctypes.c_int32),
        ("y", ctypes.c_int32),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("score", ctypes.c_float),
    ]


def load(path=None):
    lib = ctypes.CDLL(path or os.path.join(ROOT, "target", "release", "libmaritime_roi.so"))
    lib.mroi_config_default.restype = None
    lib.mroi_config_default.argtypes = [ctypes.POINTER(Config)]
    lib.mroi_create.argtypes = [ctypes.POINTER(Config), ctypes.POINTER(ctypes.c_void_p)]
    lib.mroi_push_frame.argtypes = [ctypes.c_void_p, ctypes.POINTER(Frame), ctypes.POINTER(Attitude)]
    lib.mroi_get_rois.argtypes = [ctypes.c_void_p, ctypes.POINTER(Rect), ctypes.c_uint32, ctypes.POINTER(ctypes.c_uint32)]
    lib.mroi_last_error.argtypes = [ctypes.c_void_p]
    lib.mroi_last_error.restype = ctypes.c_char_p
    lib.mroi_destroy.argtypes = [ctypes.POINTER(ctypes.c_void_p)]
    return lib


class Context:
    """One mroi_context; raises RuntimeError with the library's message on failure."""

    def __init__(self, lib, width, height, fmt="nv12", detector="frame_diff", **fields):
        self.lib = lib
        cfg = Config()
        lib.mroi_config_default(ctypes.byref(cfg))
        if cfg.struct_size != ctypes.sizeof(Config):
            raise RuntimeError(f"mroi_ctypes.Config is {ctypes.sizeof(Config)} bytes, the library's {cfg.struct_size}")
        cfg.width, cfg.height = width, height
        cfg.format = PIXEL[fmt]
        cfg.detector = DETECTOR[detector]
        for name, value in fields.items():
            setattr(cfg, name, value)
        self.ctx = ctypes.c_void_p()
        if lib.mroi_create(ctypes.byref(cfg), ctypes.byref(self.ctx)) != MROI_OK:
            raise RuntimeError(lib.mroi_last_error(None).decode())
        self.rects = (Rect * (cfg.grid_cols * cfg.grid_rows))()
        self.count = ctypes.c_uint32()

    def push(self, frame, attitude=None):
        status = self.lib.mroi_push_frame(self.ctx, ctypes.byref(frame), ctypes.byref(attitude) if attitude else None)
        if status != MROI_OK:
            raise RuntimeError(self.lib.mroi_last_error(self.ctx).decode())
        status = self.lib.mroi_get_rois(self.ctx, self.rects, len(self.rects), ctypes.byref(self.count))
        if status != MROI_OK:
            raise RuntimeError(self.lib.mroi_last_error(self.ctx).decode())
        return self.count.value

    def close(self):
        self.lib.mroi_destroy(ctypes.byref(self.ctx))


def nv12_frame(y, uv):
    """An mroi_frame over numpy planes (kept alive by the caller)."""
    frame = Frame()
    frame.format = PIXEL["nv12"]
    frame.height, frame.width = y.shape
    frame.planes[0] = y.ctypes.data
    frame.planes[1] = uv.ctypes.data
    frame.strides[0] = y.strides[0]
    frame.strides[1] = uv.strides[0]
    return frame
