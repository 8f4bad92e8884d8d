//! The GPU backend hook, with backends written against the C ABI: one that returns the
//! newest input frame (the autoencoder then equals frame differencing), one that runs the
//! model through the library's CPU executor (then equals the built-in path), f16
//! tensors, and failing backends (the context stays usable and unchanged).

mod common;

use common::*;
use core::ffi::c_void;
use maritime_roi::ffi::*;
use maritime_roi::model::export::{onnx_bytes, Architecture};
use maritime_roi::model::network::decode;
use maritime_roi::model::{Executor, Input, Network, Output};
use std::ptr::null_mut;
use std::sync::atomic::{AtomicUsize, Ordering};

const W: u32 = 192;
const H: u32 = 108;

/// State shared with the C callbacks through `user_data`.
struct State {
    input_len: usize,
    output_len: usize,
    channels: usize,
    element_type: u32,
    fail_at_call: usize,
    calls: usize,
    destroyed: AtomicUsize,
    executor: Option<Executor>,
    garbage: bool,
}

unsafe extern "C" fn init(
    user_data: *mut c_void,
    input: *const mroi_tensor_desc,
    output: *const mroi_tensor_desc,
    model: *const u8,
    size: usize,
) -> mroi_status {
    let state = unsafe { &mut *(user_data as *mut State) };
    let (input, output) = unsafe { (&*input, &*output) };
    assert_eq!(input.rank, 4);
    assert!(!model.is_null() && size > 100, "init sees the ONNX bytes");
    state.input_len = input.shape.iter().product::<u32>() as usize;
    state.output_len = output.shape.iter().product::<u32>() as usize;
    state.channels = input.shape[1] as usize;
    state.element_type = input.element_type;
    if state.fail_at_call == usize::MAX - 1 {
        return -3;
    }
    MROI_OK
}

/// Copies the newest input frame to the output.
unsafe extern "C" fn infer_copy_newest(
    user_data: *mut c_void,
    input: *const c_void,
    output: *mut c_void,
) -> mroi_status {
    let state = unsafe { &mut *(user_data as *mut State) };
    state.calls += 1;
    if state.calls == state.fail_at_call {
        return -5;
    }
    // The newest frame's planes are the input's last (one for luma, three for RGB).
    let plane = state.output_len;
    let offset = state.input_len - plane;
    unsafe {
        if state.element_type == MROI_TENSOR_F16 {
            let (src, dst) = (input as *const u16, output as *mut u16);
            core::ptr::copy_nonoverlapping(src.add(offset), dst, plane);
        } else {
            let (src, dst) = (input as *const f32, output as *mut f32);
            core::ptr::copy_nonoverlapping(src.add(offset), dst, plane);
            if state.garbage {
                *dst = f32::NAN;
            }
        }
    }
    MROI_OK
}

/// Runs the model through the library's CPU executor on the float tensors.
unsafe extern "C" fn infer_cpu(
    user_data: *mut c_void,
    input: *const c_void,
    output: *mut c_void,
) -> mroi_status {
    let state = unsafe { &mut *(user_data as *mut State) };
    let input = unsafe { core::slice::from_raw_parts(input as *const f32, state.input_len) };
    let output = unsafe { core::slice::from_raw_parts_mut(output as *mut f32, state.output_len) };
    state
        .executor
        .as_mut()
        .unwrap()
        .run(Input::Tensor(input), Output::Tensor(output));
    MROI_OK
}

unsafe extern "C" fn destroy(user_data: *mut c_void) {
    let state = unsafe { &*(user_data as *const State) };
    state.destroyed.fetch_add(1, Ordering::SeqCst);
}

fn state(executor: Option<Executor>) -> Box<State> {
    Box::new(State {
        input_len: 0,
        output_len: 0,
        channels: 0,
        element_type: 0,
        fail_at_call: 0,
        calls: 0,
        destroyed: AtomicUsize::new(0),
        executor,
        garbage: false,
    })
}

fn backend(
    state: &mut State,
    element_type: u32,
    infer: unsafe extern "C" fn(*mut c_void, *const c_void, *mut c_void) -> mroi_status,
) -> mroi_backend {
    mroi_backend {
        struct_size: core::mem::size_of::<mroi_backend>() as u32,
        element_type,
        user_data: state as *mut State as *mut c_void,
        init: Some(init),
        infer: Some(infer),
        destroy: Some(destroy),
    }
}

fn autoencoder_config(model: &[u8], backend: Option<&mroi_backend>) -> mroi_config {
    let mut cfg = config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_AUTOENCODER);
    cfg.model_data = model.as_ptr();
    cfg.model_size = model.len();
    cfg.backend = backend.map_or(core::ptr::null(), |b| b as *const _);
    cfg
}

fn frames() -> Vec<TestFrame> {
    (0..12)
        .map(|t| pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, t).0))
        .collect()
}

/// A model of one input frame: with a backend that returns it, the autoencoder compares
/// the same two frames as frame differencing (and under a moving camera discounts the
/// same strip that entered the view).
fn one_frame_model() -> Architecture {
    Architecture {
        history: 1,
        ..Architecture::base(W as usize, H as usize)
    }
}

#[test]
fn a_backend_returning_the_newest_frame_turns_the_autoencoder_into_frame_differencing() {
    let model = onnx_bytes(&one_frame_model());
    // The same camera-motion setting for both (the autoencoder's default has it on, the
    // classical detectors' off): off, and on for both.
    let settings = [MROI_TENSOR_F32, MROI_TENSOR_F16]
        .into_iter()
        .flat_map(|e| [(e, MROI_MOTION_OFF), (e, MROI_MOTION_ON)]);
    for (element_type, motion) in settings {
        let mut s = state(None);
        let hook = backend(&mut s, element_type, infer_copy_newest);
        let mut ae = create(&mroi_config {
            motion,
            history: 1,
            ..autoencoder_config(&model, Some(&hook))
        });
        let mut fd = create(&mroi_config {
            motion,
            ..config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_FRAME_DIFF)
        });
        for (t, frame) in frames().iter().enumerate() {
            push(ae, frame, None);
            push(fd, frame, None);
            // From frame 6 on both momentums hold the same two error maps (up to the
            // rounding of |a/255 - b/255| against |a - b|/255): the same rectangles in
            // the same order, scores equal to float precision.
            if t >= 6 && element_type == MROI_TENSOR_F32 {
                let (a, f) = (rois(ae), rois(fd));
                assert_eq!(a.len(), f.len());
                for (x, y) in a.iter().zip(&f) {
                    assert_eq!(
                        (x.x, x.y, x.width, x.height),
                        (y.x, y.y, y.width, y.height),
                        "motion {motion}, frame {t}"
                    );
                    assert!(
                        (x.score - y.score).abs() <= 1e-5 * y.score.abs(),
                        "frame {t}: {x:?} {y:?}"
                    );
                }
            }
            if t >= 6 && element_type == MROI_TENSOR_F16 {
                // f16 rounds the frames to 11 bits: the same cells, scores within f16 precision.
                let (a, f) = (rois(ae), rois(fd));
                let cells = |r: &[mroi_rect]| {
                    let mut v: Vec<(i32, i32)> = r.iter().map(|r| (r.x, r.y)).collect();
                    v.sort();
                    v
                };
                let shared = cells(&a).iter().filter(|c| cells(&f).contains(c)).count();
                assert!(shared >= 60, "frame {t}: {shared} of 65 cells shared");
            }
        }
        unsafe {
            mroi_destroy(&mut ae);
            mroi_destroy(&mut fd);
        }
        assert_eq!(s.destroyed.load(Ordering::SeqCst), 1, "destroy runs once");
    }
}

#[test]
fn the_error_map_equals_frame_differencing_through_the_rust_api() {
    use maritime_roi::{Config, DetectorKind, FrameView, Pipeline, PixelFormat};
    let model = onnx_bytes(&one_frame_model());
    for element_type in [MROI_TENSOR_F32, MROI_TENSOR_F16] {
        let mut s = state(None);
        let hook = backend(&mut s, element_type, infer_copy_newest);
        let mut ae_config = Config::new(W, H, PixelFormat::Gray8);
        ae_config.detector = DetectorKind::Autoencoder;
        ae_config.model = Some(maritime_roi::ModelSource::Bytes(model.clone()));
        ae_config.momentum = 1;
        ae_config.history = 1;
        // The C hook through the C API's wrapper of it, as a Rust backend.
        let backend = unsafe { maritime_roi::ffi::CBackend::new(&hook) }.unwrap();
        let mut fd_config = Config::new(W, H, PixelFormat::Gray8);
        fd_config.momentum = 1;
        // The autoencoder's default compensates the camera's motion: both alike.
        fd_config.motion = maritime_roi::Motion::On;
        let mut ae = Pipeline::with_backend(&ae_config, Some(Box::new(backend))).unwrap();
        let mut fd = Pipeline::new(&fd_config).unwrap();
        for t in 0..8 {
            let (luma, _) = sea_luma(W, H, t);
            let view = FrameView::packed(PixelFormat::Gray8, W, H, &luma).unwrap();
            ae.push_frame(&view, None).unwrap();
            fd.push_frame(&view, None).unwrap();
            if ae.is_ready() {
                let tolerance = if element_type == MROI_TENSOR_F16 {
                    1.0 / 1024.0
                } else {
                    1e-6
                };
                for (a, f) in ae.error_map().iter().zip(fd.error_map()) {
                    assert!((a - f).abs() <= tolerance, "{a} vs {f}");
                }
            }
        }
    }
}

#[test]
fn an_rgb_model_sees_the_frames_colours_and_its_error_is_the_channel_mean() {
    // With a backend that returns the newest input frame, an RGB model's error map is
    // the mean over red, green and blue of |F_t - F_t-1|: the ingest's colour planes
    // reach the model, channel by channel, from RGB24 and from BGR24.
    use maritime_roi::{Config, DetectorKind, FrameView, Pipeline, PixelFormat};
    let arch = Architecture {
        channels: 3,
        ..Architecture::base(W as usize, H as usize)
    };
    let model = onnx_bytes(&arch);
    let pixels = (W * H) as usize;
    // A colour sea: each channel a different function of the synthetic luma.
    let colour = |t: u32| -> Vec<[u8; 3]> {
        let (luma, _) = sea_luma(W, H, t);
        luma.iter().map(|&v| [v, v / 2 + 60, 255 - v / 3]).collect()
    };
    for (format, order) in [
        (PixelFormat::Rgb24, [0, 1, 2]),
        (PixelFormat::Bgr24, [2, 1, 0]),
    ] {
        let mut s = state(None);
        let hook = backend(&mut s, MROI_TENSOR_F32, infer_copy_newest);
        let mut cfg = Config::new(W, H, format);
        cfg.detector = DetectorKind::Autoencoder;
        cfg.model = Some(maritime_roi::ModelSource::Bytes(model.clone()));
        cfg.momentum = 1;
        // The error against the previous frame as captured, not weighed by its colour.
        cfg.motion = maritime_roi::Motion::Off;
        cfg.color_contrast = maritime_roi::ColorContrast::Off;
        let backend = unsafe { maritime_roi::ffi::CBackend::new(&hook) }.unwrap();
        let mut pipeline = Pipeline::with_backend(&cfg, Some(Box::new(backend))).unwrap();
        assert_eq!((s.channels, s.output_len), (12, 3 * pixels));
        let mut previous: Option<Vec<[u8; 3]>> = None;
        for t in 0..7 {
            let rgb = colour(t);
            let packed: Vec<u8> = rgb.iter().flat_map(|px| order.map(|c| px[c])).collect();
            let view = FrameView::packed(format, W, H, &packed).unwrap();
            pipeline.push_frame(&view, None).unwrap();
            assert_eq!(pipeline.analysis_frame().len(), 3 * pixels);
            assert_eq!(
                pipeline.analysis_frame()[pixels + 7],
                rgb[7][1],
                "green plane"
            );
            if let (true, Some(before)) = (pipeline.is_ready(), &previous) {
                for (i, &e) in pipeline.error_map().iter().enumerate() {
                    let expected: f32 = (0..3)
                        .map(|c| (rgb[i][c] as f32 / 255.0 - before[i][c] as f32 / 255.0).abs())
                        .sum::<f32>()
                        / 3.0;
                    assert!(
                        (e - expected).abs() <= 1e-6,
                        "{format:?} pixel {i}: {e} vs {expected}"
                    );
                }
            }
            previous = Some(rgb);
        }
        assert!(pipeline.is_ready());
    }
}

#[test]
fn a_backend_running_the_cpu_executor_gives_the_built_in_rectangles() {
    // Also for a model that predicts its scale: the output tensor then has two planes
    // (prediction, scale) and the library scales the error by the second.
    for predicts_scale in [false, true] {
        // At the padded size, which the CPU and the backend both take as it is.
        let (pw, ph) = maritime_roi::model::padded_size(W as usize, H as usize);
        let arch = Architecture {
            predicts_scale,
            ..Architecture::base(pw, ph)
        };
        let model = onnx_bytes(&arch);
        let executor = Executor::new(Network::parse(&decode(&model).unwrap()).unwrap()).unwrap();
        let mut s = state(Some(executor));
        let hook = backend(&mut s, MROI_TENSOR_F32, infer_cpu);
        let mut hooked = create(&autoencoder_config(&model, Some(&hook)));
        assert_eq!(s.output_len, pw * ph * (1 + usize::from(predicts_scale)));
        let mut built_in = create(&autoencoder_config(&model, None));
        for (t, frame) in frames().iter().enumerate() {
            push(hooked, frame, None);
            push(built_in, frame, None);
            assert_eq!(
                rois(hooked),
                rois(built_in),
                "scale {predicts_scale}, frame {t}"
            );
        }
        unsafe {
            mroi_destroy(&mut hooked);
            mroi_destroy(&mut built_in);
        }
    }
}

#[test]
fn a_failing_backend_is_reported_and_the_frame_is_not_taken() {
    // With the camera-motion compensation too: the history it moved is put back.
    for motion in [MROI_MOTION_OFF, MROI_MOTION_ON] {
        failing_backend_leaves_the_context_unchanged(motion);
    }
}

fn failing_backend_leaves_the_context_unchanged(motion: mroi_motion) {
    let model = onnx_bytes(&Architecture::base(W as usize, H as usize));
    let frames = frames();
    let config = |hook: &mroi_backend| mroi_config {
        motion,
        ..autoencoder_config(&model, Some(hook))
    };
    let mut s = state(None);
    s.fail_at_call = 3;
    let hook = backend(&mut s, MROI_TENSOR_F32, infer_copy_newest);
    let mut failing = create(&config(&hook));
    let mut reference_state = state(None);
    let reference_hook = backend(&mut reference_state, MROI_TENSOR_F32, infer_copy_newest);
    let mut reference = create(&config(&reference_hook));
    // The failing context sees frame 6 twice: rejected once, then taken.
    let mut order: Vec<usize> = (0..12).collect();
    order.insert(7, 6);
    let mut rejected = 0;
    for &t in &order {
        let d = frames[t].descriptor();
        let status = unsafe { mroi_push_frame(failing, &d, core::ptr::null()) };
        if status == MROI_ERROR_BACKEND {
            rejected += 1;
            assert!(
                last_error(failing).contains("backend infer returned -5"),
                "{}",
                last_error(failing)
            );
            continue;
        }
        assert_eq!(status, MROI_OK, "{}", last_error(failing));
        // After every frame taken, the same rectangles as a context that never failed.
        push(reference, &frames[t], None);
        assert_eq!(rois(failing), rois(reference), "motion {motion}, frame {t}");
    }
    assert_eq!(rejected, 1);
    assert_eq!(rois(failing), rois(reference));
    unsafe {
        mroi_destroy(&mut failing);
        mroi_destroy(&mut reference);
    }
}

#[test]
fn backend_contract_violations_are_refused() {
    let model = onnx_bytes(&Architecture::base(W as usize, H as usize));
    // init fails: create fails, destroy is not called.
    let mut s = state(None);
    s.fail_at_call = usize::MAX - 1;
    let hook = backend(&mut s, MROI_TENSOR_F32, infer_copy_newest);
    let mut ctx = null_mut();
    assert_eq!(
        unsafe { mroi_create(&autoencoder_config(&model, Some(&hook)), &mut ctx) },
        MROI_ERROR_BACKEND
    );
    assert!(ctx.is_null());
    assert_eq!(s.destroyed.load(Ordering::SeqCst), 0);
    // Missing infer, unknown element type, small struct_size.
    let mut s = state(None);
    let good = backend(&mut s, MROI_TENSOR_F32, infer_copy_newest);
    for (name, bad, expected) in [
        (
            "no infer",
            mroi_backend {
                infer: None,
                ..good
            },
            MROI_ERROR_NULL_POINTER,
        ),
        (
            "element type",
            mroi_backend {
                element_type: 9,
                ..good
            },
            MROI_ERROR_UNSUPPORTED,
        ),
        (
            "struct size",
            mroi_backend {
                struct_size: 8,
                ..good
            },
            MROI_ERROR_STRUCT_SIZE,
        ),
    ] {
        let status = unsafe { mroi_create(&autoencoder_config(&model, Some(&bad)), &mut ctx) };
        assert_eq!(
            status,
            expected,
            "{name}: {}",
            last_error(core::ptr::null())
        );
    }
    // A non-finite prediction is an error, and the context goes on.
    let mut s = state(None);
    s.garbage = true;
    let hook = backend(&mut s, MROI_TENSOR_F32, infer_copy_newest);
    let mut ctx = create(&autoencoder_config(&model, Some(&hook)));
    let frames = frames();
    let mut statuses = Vec::new();
    for frame in &frames[..6] {
        let d = frame.descriptor();
        statuses.push(unsafe { mroi_push_frame(ctx, &d, core::ptr::null()) });
    }
    assert_eq!(&statuses[..4], &[MROI_OK; 4]);
    assert!(statuses[4..].iter().all(|&s| s == MROI_ERROR_BACKEND));
    assert!(last_error(ctx).contains("non-finite"));
    unsafe { mroi_destroy(&mut ctx) };
}
