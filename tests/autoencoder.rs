//! The autoencoder executor against tract on the same ONNX files: random weights,
//! random inputs, several resolutions and architectures (relative L2 < 1e-5 in f32).

mod common;

use maritime_roi::model::export::{onnx_bytes, Architecture, Skips};
use maritime_roi::model::network::{decode, metadata, tract_plan, tract_run, Activation, PostOp};
use maritime_roi::model::{Arithmetic, Executor, Input, Network, Output};
use maritime_roi::CpuLevel;
use tract_onnx::prelude::Framework;

fn random_input(len: usize, seed: u64) -> Vec<f32> {
    let mut state = seed;
    (0..len)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect()
}

fn relative_l2(a: &[f32], b: &[f32]) -> f64 {
    let diff: f64 = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
    let norm: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum();
    (diff / norm.max(1e-30)).sqrt()
}

fn compare(arch: &Architecture) {
    let bytes = onnx_bytes(arch);
    let proto = decode(&bytes).unwrap();
    let network = Network::parse(&proto).unwrap();
    let (plan, shape) = tract_plan(&proto, &network.info).unwrap();
    let out_channels = arch.channels * (1 + usize::from(arch.predicts_scale));
    assert_eq!(shape, [1, out_channels, arch.height, arch.width]);
    let n = arch.history * arch.channels;
    let input = random_input(n * arch.height * arch.width, arch.seed + 11);
    let reference = tract_run(&plan, &network.info, &input).unwrap();

    let mut executor = Executor::new(network).unwrap();
    let mut ours = vec![0.0f32; out_channels * arch.height * arch.width];
    executor.run(Input::Tensor(&input), Output::Tensor(&mut ours));
    let error = relative_l2(&ours, &reference);
    eprintln!("{}x{} relative L2 {error:e}", arch.width, arch.height);
    assert!(error < 1e-5, "{arch:?}: relative L2 {error}");
    // Every vector width adds the same products in the same order: bit-identical.
    for level in [
        CpuLevel::Portable,
        CpuLevel::Baseline,
        CpuLevel::Avx2,
        CpuLevel::Avx512,
    ] {
        let mut again = vec![f32::NAN; ours.len()];
        executor.run_with(level, Input::Tensor(&input), Output::Tensor(&mut again));
        let same = again
            .iter()
            .zip(&ours)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "{level:?} differs from {:?}", CpuLevel::detect());
    }
    // Every number of threads computes the same rows with the same arithmetic.
    for threads in [2, 3] {
        let network = Network::parse(&proto).unwrap();
        let mut threaded = Executor::with_threads(network, threads).unwrap();
        assert_eq!(threaded.threads(), threads);
        let mut again = vec![f32::NAN; ours.len()];
        threaded.run(Input::Tensor(&input), Output::Tensor(&mut again));
        let same = again
            .iter()
            .zip(&ours)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "{threads} threads differ from one");
    }
}

#[test]
fn base_model_matches_tract_at_odd_and_even_sizes() {
    compare(&Architecture::base(96, 54));
    compare(&Architecture::base(131, 77));
}

#[test]
fn narrow_last_layers_match_tract_in_wide_and_remaining_runs() {
    // A last layer of 1, 2 or 3 output channels (luma; luma and its scale; RGB) is
    // computed in calls 2 or 4 times as wide as the 4-channel layers': at 330 columns
    // its phases' 166 columns take wide calls and narrower ones for what is left.
    for (channels, predicts_scale) in [(1, false), (1, true), (3, false)] {
        compare(&Architecture {
            channels,
            predicts_scale,
            ..Architecture::base(330, 20)
        });
    }
}

#[test]
fn two_by_two_decoder_matches_tract() {
    let mut arch = Architecture::base(75, 43);
    arch.decoder_kernel = 2;
    arch.encoder = vec![16, 8, 4];
    compare(&arch);
}

#[test]
fn other_activations_and_widths_match_tract() {
    let mut arch = Architecture::base(64, 40);
    arch.encoder = vec![8, 4, 4];
    arch.hidden = Activation::Relu;
    arch.output = Activation::Identity;
    arch.history = 3;
    arch.seed = 5;
    compare(&arch);
    arch.hidden = Activation::LeakyRelu(0.2);
    arch.output = Activation::Sigmoid;
    arch.channels = 3;
    compare(&arch);
    arch.channels = 1;
    arch.predicts_scale = true;
    compare(&arch);
}

#[test]
fn skip_connections_match_tract() {
    // U-Net-style skips: Add after and before the activation, and Concat, at odd and
    // even sizes; the parse folds each Add into the later layer and reads a Concat's
    // channels from the tensors it joins.
    for (skips, width, height) in [
        (Skips::Add, 96, 54),
        (Skips::AddBeforeActivation, 77, 45),
        (Skips::Concat, 96, 54),
        (Skips::Concat, 131, 77),
    ] {
        let arch = Architecture {
            skips,
            seed: 7,
            ..Architecture::base(width, height)
        };
        let network = Network::parse(&decode(&onnx_bytes(&arch)).unwrap()).unwrap();
        let adds = network
            .layers
            .iter()
            .flat_map(|l| &l.post)
            .filter(|op| matches!(op, PostOp::Add(_)))
            .count();
        let joined = network
            .layers
            .iter()
            .filter(|l| l.inputs.len() == 2)
            .count();
        let expected = arch.encoder.len() - 1;
        match skips {
            Skips::Concat => assert_eq!((adds, joined), (0, expected)),
            _ => assert_eq!((adds, joined), (expected, 0)),
        }
        compare(&arch);
    }
}

#[test]
fn an_element_wise_node_on_a_shared_tensor_is_refused() {
    // Folding the LeakyReLU into its convolution would change what the Add reads, which
    // is the value before the activation: such a graph is refused, not run wrong.
    let arch = Architecture {
        skips: Skips::Add,
        ..Architecture::base(96, 54)
    };
    let mut proto = decode(&onnx_bytes(&arch)).unwrap();
    let graph = proto.graph.as_mut().unwrap();
    let add = graph.node.iter_mut().find(|n| n.op_type == "Add").unwrap();
    assert!(add.input[1].starts_with("act"), "{:?}", add.input);
    add.input[1] = add.input[1].replace("act", "conv");
    let error = Network::parse(&proto).expect_err("refused");
    assert!(error.to_string().contains("only reader"), "{error}");
}

#[test]
fn frames_input_and_error_output_equal_the_tensor_path() {
    // Luma and RGB models, with and without a predicted scale: the executor reading
    // 8-bit planes and writing the error map gives what its float tensors give, with
    // an RGB model's error the mean over its channels.
    for (channels, predicts_scale) in [(1, false), (1, true), (3, false), (3, true)] {
        let arch = Architecture {
            channels,
            predicts_scale,
            ..Architecture::base(80, 48)
        };
        let network = Network::parse(&decode(&onnx_bytes(&arch)).unwrap()).unwrap();
        assert_eq!(network.info.predicts_scale, predicts_scale);
        let mut executor = Executor::new(network).unwrap();
        let pixels = arch.width * arch.height;
        // Five frames of `channels` planes each, oldest first.
        let planes: Vec<Vec<u8>> = (0..5 * channels)
            .map(|f| {
                (0..pixels)
                    .map(|i| ((i * 7 + f * 31) % 251) as u8)
                    .collect()
            })
            .collect();
        let (inputs, target) = planes.split_at(4 * channels);
        let tensor: Vec<f32> = inputs.iter().flatten().map(|&v| v as f32 / 255.0).collect();
        let outputs = channels * (1 + usize::from(predicts_scale));
        let mut output = vec![0.0f32; pixels * outputs];
        executor.run(Input::Tensor(&tensor), Output::Tensor(&mut output));
        let refs: Vec<&[u8]> = inputs.iter().map(|f| f.as_slice()).collect();
        let target: Vec<u8> = target.concat();
        let mut error = vec![0.0f32; pixels];
        executor.run(
            Input::Frames(&refs),
            Output::Error {
                target: &target,
                error: &mut error,
                log_scale: None,
            },
        );
        let network = Network::parse(&decode(&onnx_bytes(&arch)).unwrap()).unwrap();
        let mut threaded = Executor::with_threads(network, 2).unwrap();
        let mut threaded_error = vec![f32::NAN; pixels];
        threaded.run(
            Input::Frames(&refs),
            Output::Error {
                target: &target,
                error: &mut threaded_error,
                log_scale: None,
            },
        );
        assert!(error
            .iter()
            .zip(&threaded_error)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        for i in 0..pixels {
            let mut expected = 0.0;
            for c in 0..channels {
                let at = c * pixels + i;
                let mut e = (target[at] as f32 / 255.0 - output[at]).abs();
                if predicts_scale {
                    // The error in units of the model's own expected error.
                    e /= maritime_roi::model::error_map::SCALE_FLOOR
                        + output[(channels + c) * pixels + i];
                }
                expected += e / channels as f32;
            }
            assert!(
                (error[i] - expected).abs() <= 1e-5 * expected.max(1.0),
                "{channels} channels, scale {predicts_scale}, pixel {i}: {} vs {expected}",
                error[i]
            );
        }
    }
}

mod c_api {
    use maritime_roi::ffi::*;
    use maritime_roi::model::export::{onnx_bytes, Architecture};
    use std::ffi::CString;
    use std::ptr::null_mut;

    use super::common::*;

    fn create_with(cfg: &mroi_config) -> (mroi_status, *mut mroi_context) {
        let mut ctx = null_mut();
        let status = unsafe { mroi_create(cfg, &mut ctx) };
        (status, ctx)
    }

    #[test]
    fn autoencoder_runs_through_the_c_api_on_full_hd_from_a_file_and_from_memory() {
        let bytes = onnx_bytes(&Architecture::base(960, 540));
        let path = std::env::temp_dir().join(format!("mroi-ae-{}.onnx", std::process::id()));
        std::fs::write(&path, &bytes).unwrap();
        let c_path = CString::new(path.to_str().unwrap()).unwrap();
        let mut from_file = config(1920, 1080, MROI_PIXEL_NV12, MROI_DETECTOR_AUTOENCODER);
        from_file.model_path = c_path.as_ptr();
        let mut from_memory = config(1920, 1080, MROI_PIXEL_NV12, MROI_DETECTOR_AUTOENCODER);
        from_memory.model_data = bytes.as_ptr();
        from_memory.model_size = bytes.len();
        let mut a = create(&from_file);
        let mut b = create(&from_memory);
        for t in 0..6 {
            let frame = pack(MROI_PIXEL_NV12, 1920, 1080, &sea_luma(1920, 1080, t).0);
            push(a, &frame, None);
            push(b, &frame, None);
            let (ra, rb) = (rois(a), rois(b));
            assert_eq!(ra, rb);
            assert_eq!(ra.len(), if t < 4 { 0 } else { 65 }, "frame {t}");
            for r in &ra {
                assert!(r.x as u32 + r.width <= 1920 && r.y as u32 + r.height <= 1080);
            }
        }
        unsafe {
            mroi_destroy(&mut a);
            mroi_destroy(&mut b);
        }
        std::fs::remove_file(&path).ok();
    }

    #[test]
    fn the_built_in_model_is_the_int8_file_which_serves_every_analysis_resolution() {
        // models/default-int8.onnx declares 960x540; by path it is re-targeted at create
        // as the built-in model is, and gives the built-in model's rectangles and scores.
        let int8 = CString::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/models/default-int8.onnx"
        ))
        .unwrap();
        let f32 =
            CString::new(concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.onnx")).unwrap();
        for (w, h) in [(1024, 768), (1920, 1080), (3840, 2160)] {
            let built_in = config(w, h, MROI_PIXEL_I420, MROI_DETECTOR_AUTOENCODER);
            let mut by_path = built_in;
            by_path.model_path = int8.as_ptr();
            let mut float = built_in;
            float.model_path = f32.as_ptr();
            let mut contexts = [&built_in, &by_path, &float].map(|cfg| {
                let (status, ctx) = create_with(cfg);
                assert_eq!(status, MROI_OK, "{w}x{h}: {}", last_error(std::ptr::null()));
                ctx
            });
            let mut scores_differ = false;
            for t in 0..6 {
                let frame = pack(MROI_PIXEL_I420, w, h, &sea_luma(w, h, t).0);
                let found = contexts.map(|ctx| {
                    push(ctx, &frame, None);
                    rois(ctx)
                });
                assert_eq!(found[0].is_empty(), t < 4, "{w}x{h} frame {t}");
                assert_eq!(found[0], found[1], "{w}x{h} frame {t}");
                scores_differ |= found[0] != found[2];
            }
            // The f32 model, by path, is another model: its scores are not the int8's.
            assert!(
                scores_differ,
                "{w}x{h}: the built-in model gives the f32 model's rectangles"
            );
            for ctx in &mut contexts {
                unsafe { mroi_destroy(ctx) };
            }
        }
    }

    #[test]
    fn the_built_in_model_serves_every_analysis_resolution() {
        // model_path NULL, no model_data: the built-in default model, declared for
        // 960x540 and re-targeted at create to the analysis resolution in force.
        for (w, h) in [
            (1920, 1080),
            (3840, 2160),
            (1280, 720),
            (1000, 562),
            (320, 240),
        ] {
            let cfg = config(w, h, MROI_PIXEL_I420, MROI_DETECTOR_AUTOENCODER);
            let (status, mut ctx) = create_with(&cfg);
            assert_eq!(status, MROI_OK, "{w}x{h}: {}", last_error(std::ptr::null()));
            for t in 0..6 {
                let frame = pack(MROI_PIXEL_I420, w, h, &sea_luma(w, h, t).0);
                push(ctx, &frame, None);
                let found = rois(ctx);
                assert_eq!(found.is_empty(), t < 4, "{w}x{h} frame {t}");
                for r in &found {
                    assert!(r.x as u32 + r.width <= w && r.y as u32 + r.height <= h);
                }
            }
            unsafe { mroi_destroy(&mut ctx) };
        }
    }

    /// `model` with its metadata entry `key` set to `value`.
    fn with_metadata(model: &[u8], key: &str, value: &str) -> Vec<u8> {
        let mut proto = maritime_roi::model::network::decode(model).unwrap();
        proto.metadata_props.retain(|p| p.key != key);
        proto
            .metadata_props
            .push(maritime_roi::model::onnx::StringStringEntryProto {
                key: key.into(),
                value: value.into(),
            });
        prost::Message::encode_to_vec(&proto)
    }

    /// The model with its first convolution's `kernel_shape` attribute dropped (the
    /// executor reads the kernel's size from its weights; re-targeting needs it).
    fn without_kernel_shape(model: &[u8]) -> Vec<u8> {
        let mut proto = maritime_roi::model::network::decode(model).unwrap();
        let graph = proto.graph.as_mut().unwrap();
        let conv = graph.node.iter_mut().find(|n| n.op_type == "Conv").unwrap();
        conv.attribute.retain(|a| a.name != "kernel_shape");
        prost::Message::encode_to_vec(&proto)
    }

    #[test]
    fn a_model_file_of_another_resolution_is_re_targeted_to_the_analysis_size() {
        // A file exported at 640x360 serves 1080p input (analysis 960x540, padded to
        // 960x576), as the built-in model does, and gives the rectangles of the same
        // weights exported at that size; so does one exported for the analysis size.
        let small = onnx_bytes(&Architecture::base(640, 360));
        let exported = onnx_bytes(&Architecture::base(960, 576));
        let at_analysis_size = onnx_bytes(&Architecture::base(960, 540));
        let rectangles = |bytes: &[u8]| {
            let mut cfg = config(1920, 1080, MROI_PIXEL_NV12, MROI_DETECTOR_AUTOENCODER);
            cfg.model_data = bytes.as_ptr();
            cfg.model_size = bytes.len();
            let (status, mut ctx) = create_with(&cfg);
            assert_eq!(status, MROI_OK, "{}", last_error(std::ptr::null()));
            let mut found = Vec::new();
            for t in 0..6 {
                push(
                    ctx,
                    &pack(MROI_PIXEL_NV12, 1920, 1080, &sea_luma(1920, 1080, t).0),
                    None,
                );
                found.extend(rois(ctx));
            }
            unsafe { mroi_destroy(&mut ctx) };
            found
        };
        let from_small = rectangles(&small);
        assert!(!from_small.is_empty());
        assert_eq!(from_small, rectangles(&exported));
        assert_eq!(from_small, rectangles(&at_analysis_size));
        // What cannot be re-targeted is refused, and the message says why.
        let stripped = without_kernel_shape(&small);
        let mut cfg = config(1920, 1080, MROI_PIXEL_NV12, MROI_DETECTOR_AUTOENCODER);
        cfg.model_data = stripped.as_ptr();
        cfg.model_size = stripped.len();
        assert_eq!(create_with(&cfg).0, MROI_ERROR_MODEL);
        assert!(last_error(std::ptr::null()).contains("cannot be re-targeted"));
    }

    #[test]
    fn bad_models_are_refused_with_a_message() {
        let good = onnx_bytes(&Architecture::base(960, 540));
        let cases: Vec<(&str, Vec<u8>, mroi_status)> = vec![
            (
                "corrupt bytes",
                b"definitely not onnx".to_vec(),
                MROI_ERROR_MODEL,
            ),
            (
                "truncated",
                good[..good.len() / 2].to_vec(),
                MROI_ERROR_MODEL,
            ),
            (
                "another resolution, and a layer without its kernel shape (not re-targeted)",
                without_kernel_shape(&onnx_bytes(&Architecture::base(640, 360))),
                MROI_ERROR_MODEL,
            ),
            (
                "wrong history",
                onnx_bytes(&Architecture {
                    history: 3,
                    ..Architecture::base(960, 540)
                }),
                MROI_ERROR_MODEL,
            ),
            (
                "rgb channels declared luma",
                with_metadata(
                    &onnx_bytes(&Architecture {
                        channels: 3,
                        ..Architecture::base(960, 540)
                    }),
                    "mroi.color",
                    "luma",
                ),
                MROI_ERROR_MODEL,
            ),
            (
                "declares a scale output it does not have",
                with_metadata(&good, "mroi.output", "prediction_scale"),
                MROI_ERROR_MODEL,
            ),
            (
                "unknown mroi.output",
                with_metadata(&good, "mroi.output", "variance"),
                MROI_ERROR_MODEL,
            ),
        ];
        for (name, bytes, expected) in cases {
            let mut cfg = config(1920, 1080, MROI_PIXEL_NV12, MROI_DETECTOR_AUTOENCODER);
            cfg.model_data = bytes.as_ptr();
            cfg.model_size = bytes.len();
            let (status, ctx) = create_with(&cfg);
            assert_eq!(status, expected, "{name}: {}", last_error(std::ptr::null()));
            assert!(ctx.is_null());
            assert!(!last_error(std::ptr::null()).is_empty());
        }
        let mut cfg = config(1920, 1080, MROI_PIXEL_NV12, MROI_DETECTOR_AUTOENCODER);
        let missing = CString::new("/nonexistent/model.onnx").unwrap();
        cfg.model_path = missing.as_ptr();
        assert_eq!(create_with(&cfg).0, MROI_ERROR_MODEL);
        assert!(last_error(std::ptr::null()).contains("cannot read model"));
        let mut cfg = config(1920, 1080, MROI_PIXEL_NV12, MROI_DETECTOR_AUTOENCODER);
        cfg.model_size = 10;
        assert_eq!(create_with(&cfg).0, MROI_ERROR_NULL_POINTER);
    }
}

#[test]
fn a_retargeted_model_equals_the_one_exported_at_that_size() {
    use maritime_roi::model::network::retarget;
    for (w, h, skips) in [
        (131, 77, Skips::None),
        (64, 64, Skips::None),
        (250, 141, Skips::None),
        (131, 77, Skips::Concat),
        (250, 141, Skips::Add),
    ] {
        let at = |width, height| Architecture {
            skips,
            ..Architecture::base(width, height)
        };
        let mut proto = decode(&onnx_bytes(&at(960, 540))).unwrap();
        retarget(&mut proto, w, h).unwrap();
        let direct = decode(&onnx_bytes(&at(w, h))).unwrap();
        let (a, b) = (
            Network::parse(&proto).unwrap(),
            Network::parse(&direct).unwrap(),
        );
        assert_eq!(a.info, b.info);
        let (_, shape) = tract_plan(&proto, &a.info).unwrap();
        assert_eq!(shape, [1, 1, h, w]);
        let input = random_input(4 * w * h, 3);
        let (mut x, mut y) = (vec![0.0f32; w * h], vec![1.0f32; w * h]);
        Executor::new(a)
            .unwrap()
            .run(Input::Tensor(&input), Output::Tensor(&mut x));
        Executor::new(b)
            .unwrap()
            .run(Input::Tensor(&input), Output::Tensor(&mut y));
        assert!(
            x.iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits()),
            "{w}x{h} {skips:?}"
        );
    }
}

/// The int8 QDQ graph of `arch` follows tract's quantised plan to within `tolerance`
/// (relative L2; where a sum fell on a rounding boundary of the int8 grid, the two
/// could land one step apart).
fn compare_int8(arch: &Architecture, tolerance: f64) {
    let bytes = onnx_bytes(arch);
    let proto = decode(&bytes).unwrap();
    let network = Network::parse(&proto).unwrap();
    assert!(network.quantize_input.is_some());
    let missing: Vec<usize> = (0..network.layers.len())
        .filter(|&i| {
            !network.layers[i]
                .post
                .iter()
                .any(|op| matches!(op, PostOp::Quantize(_)))
        })
        .collect();
    assert!(
        missing.is_empty(),
        "layers without QDQ: {missing:?} of {}",
        network.layers.len()
    );
    let (plan, _) = tract_plan(&proto, &network.info).unwrap();
    let n = arch.history * arch.channels;
    let input = random_input(n * arch.height * arch.width, 3);
    let reference = tract_run(&plan, &network.info, &input).unwrap();
    let mut executor = Executor::build(network, 1, Arithmetic::Float).unwrap();
    let mut ours = vec![0.0f32; arch.height * arch.width];
    executor.run(Input::Tensor(&input), Output::Tensor(&mut ours));
    let error = relative_l2(&ours, &reference);
    eprintln!(
        "int8 {:?} {}x{} relative L2 {error:e}",
        arch.skips, arch.width, arch.height
    );
    assert!(
        error < tolerance,
        "int8 {:?} relative L2 {error}",
        arch.skips
    );
    // The integer path, where it runs the model: within a few quantisation steps of
    // the same plan (a sum that lands one step apart moves the layers after it).
    let network = Network::parse(&proto).unwrap();
    let mut integer = Executor::build(network, 1, Arithmetic::Auto).unwrap();
    assert_eq!(
        integer.runs_int8(),
        arch.skips == Skips::None,
        "{:?}",
        arch.skips
    );
    // (An identity output magnifies the early steps: measured only with the sigmoid.)
    if integer.runs_int8() && arch.output == Activation::Sigmoid {
        integer.run(Input::Tensor(&input), Output::Tensor(&mut ours));
        let error = relative_l2(&ours, &reference);
        eprintln!(
            "int8 kernels {}x{} relative L2 {error:e}",
            arch.width, arch.height
        );
        assert!(error < 1e-2, "int8 kernels: relative L2 {error}");
    }
}

/// Each layer of `network` alone on the integer path against the same layer in f32
/// (the roundings reproduced on dequantised weights), from random codes of the
/// layer's input grid: every value within one step of the layer's first rounding
/// (through the activation, slope at most 1) plus one of its last; returns the share
/// of values that differ.
fn int8_layers_within_one_step(network: &Network) -> f64 {
    let mut grid = network.quantize_input.unwrap();
    let (mut differing, mut total) = (0usize, 0usize);
    for (index, layer) in network.layers.iter().enumerate() {
        let mut single = network.clone();
        single.info.history = layer.in_channels;
        single.info.channels = 1;
        single.layers = vec![maritime_roi::model::network::Layer {
            inputs: vec![0],
            ..layer.clone()
        }];
        single.quantize_input = Some(grid);
        let (h, w) = layer.in_size;
        let mut state = 7 + index as u64;
        let input: Vec<f32> = (0..layer.in_channels * h * w)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                grid.value((state >> 56) as u8)
            })
            .collect();
        let (oh, ow) = layer.out_size;
        let mut outputs = [vec![0.0f32; layer.out_channels * oh * ow], vec![]];
        outputs[1] = outputs[0].clone();
        for (arithmetic, out) in [Arithmetic::Float, Arithmetic::Auto]
            .into_iter()
            .zip(&mut outputs)
        {
            let mut executor = Executor::build(single.clone(), 1, arithmetic).unwrap();
            assert_eq!(
                executor.runs_int8(),
                arithmetic == Arithmetic::Auto,
                "layer {index}"
            );
            executor.run(Input::Tensor(&input), Output::Tensor(out));
        }
        let step = |op: Option<&PostOp>| match op {
            Some(PostOp::Quantize(q)) => q.scale,
            _ => 0.0,
        };
        let bound = step(layer.post.first()) + step(layer.post.last()) + 1e-6;
        for (a, b) in outputs[0].iter().zip(&outputs[1]) {
            assert!(
                (a - b).abs() <= bound,
                "layer {index}: {a} against {b} (bound {bound})"
            );
            differing += usize::from(a != b);
        }
        total += outputs[0].len();

        if let Some(&PostOp::Quantize(next)) = layer.post.last() {
            grid = next;
        }
    }
    differing as f64 / total as f64
}

#[test]
fn int8_kernels_are_within_one_step_of_the_f32_reference_layer_by_layer() {
    // The shipped int8 file (uint8 activations, per-channel weights, int32 biases, as
    // onnxruntime writes them) at a small size, and an exported random QDQ model
    // (int8 activations, per-tensor weights, float biases).
    let mut proto = decode(include_bytes!("../models/default-int8.onnx")).unwrap();
    maritime_roi::model::network::retarget(&mut proto, 160, 96).unwrap();
    let shipped = Network::parse(&proto).unwrap();
    let share = int8_layers_within_one_step(&shipped);
    eprintln!(
        "shipped int8 model: {:.3}% of values one step apart",
        share * 100.0
    );
    assert!(share < 0.01, "{share}");
    let random = Network::parse(
        &decode(&onnx_bytes(&Architecture {
            int8: true,
            ..Architecture::base(330, 20)
        }))
        .unwrap(),
    )
    .unwrap();
    let share = int8_layers_within_one_step(&random);
    eprintln!(
        "random int8 model: {:.3}% of values one step apart",
        share * 100.0
    );
    assert!(share < 0.01, "{share}");
}

/// The shipped int8 file re-targeted to 330x64, and 5 frames of that size whose pixel
/// `i` (in row `row`) of frame `f` is `value(i, f, row)`.
fn shipped_int8_at_330x64(
    value: impl Fn(usize, usize, usize) -> usize,
) -> (maritime_roi::model::onnx::ModelProto, Vec<Vec<u8>>) {
    let mut proto = decode(include_bytes!("../models/default-int8.onnx")).unwrap();
    maritime_roi::model::network::retarget(&mut proto, 330, 64).unwrap();
    let frames = (0..5)
        .map(|f| (0..330 * 64).map(|i| value(i, f, i / 330) as u8).collect())
        .collect();
    (proto, frames)
}

#[test]
fn int8_path_equals_the_f32_reference_on_the_shipped_model() {
    // The whole shipped int8 file from frames to the error map: the integer path (its
    // inner layers' roundings and activations fused into one multiply per sign, its
    // input packed without the table) against the f32 reproduction of the QDQ graph,
    // every value bit for bit.
    let (proto, frames) = shipped_int8_at_330x64(|i, f, row| (i * 29 + f * 13 + row * 5) % 256);
    let (h, w) = (64, 330);
    let refs: Vec<&[u8]> = frames[..4].iter().map(|f| f.as_slice()).collect();
    // The file's input grid (every frame value its own code), and a coarser one that
    // packs the input through its table.
    for input_scale in [None, Some(1.0 / 127.0)] {
        let run = |arithmetic: Arithmetic| {
            let mut network = Network::parse(&proto).unwrap();
            if let (Some(scale), Some(grid)) = (input_scale, network.quantize_input.as_mut()) {
                grid.scale = scale;
            }
            let mut executor = Executor::build(network, 1, arithmetic).unwrap();
            assert_eq!(executor.runs_int8(), arithmetic == Arithmetic::Auto);
            let mut error = vec![f32::NAN; h * w];
            executor.run(
                Input::Frames(&refs),
                Output::Error {
                    target: &frames[4],
                    error: &mut error,
                    log_scale: None,
                },
            );
            error
        };
        let (integer, float) = (run(Arithmetic::Auto), run(Arithmetic::Float));
        let differing = integer
            .iter()
            .zip(&float)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(differing, 0, "{input_scale:?}: of {} values", integer.len());
    }
}

#[test]
fn int8_kernels_give_the_same_codes_at_every_level_and_thread_count() {
    let (proto, frames) = shipped_int8_at_330x64(|i, f, row| (i * 31 + f * 17 + row * 7) % 251);
    let network = Network::parse(&proto).unwrap();
    let (h, w) = (64, 330);
    let refs: Vec<&[u8]> = frames[..4].iter().map(|f| f.as_slice()).collect();
    let run = |threads: usize, level: CpuLevel| {
        let mut executor = Executor::with_threads(network.clone(), threads).unwrap();
        assert!(executor.runs_int8());
        let mut error = vec![f32::NAN; h * w];
        executor.run_with(
            level,
            Input::Frames(&refs),
            Output::Error {
                target: &frames[4],
                error: &mut error,
                log_scale: None,
            },
        );
        error
    };
    let reference = run(1, CpuLevel::Portable);
    assert!(reference.iter().all(|v| v.is_finite()));
    for threads in [1, 2] {
        for level in [
            CpuLevel::Portable,
            CpuLevel::Baseline,
            CpuLevel::Avx2,
            CpuLevel::Avx512,
        ] {
            let again = run(threads, level);
            assert!(
                again
                    .iter()
                    .zip(&reference)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{threads} threads at {level:?}"
            );
        }
    }
}

#[test]
fn int8_qdq_models_match_tract() {
    // Measured 4e-8 to 8e-8: the executor rounds to the int8 grid where the graph does
    // (the tensor input included: skipping that rounding had cost 0.9%, and 23% with
    // an identity output, which magnifies the early steps that sigmoid squashes).
    let base = Architecture {
        int8: true,
        ..Architecture::base(96, 54)
    };
    compare_int8(&base, 1e-5);
    compare_int8(
        &Architecture {
            output: Activation::Identity,
            ..base.clone()
        },
        1e-5,
    );
    for skips in [Skips::Add, Skips::Concat] {
        compare_int8(
            &Architecture {
                skips,
                ..base.clone()
            },
            1e-5,
        );
    }
    // Inner layers whose last group of four channels is partial (6, 5, 2 and 3
    // channels), with ReLUs, whose rounding between layers has the fused form (the
    // LeakyReLU's 0.1 on these grids has none): each word written from fewer than four
    // channels' sums.
    compare_int8(
        &Architecture {
            encoder: vec![6, 5, 2, 3],
            hidden: Activation::Relu,
            ..base.clone()
        },
        1e-5,
    );
}

/// The library's own protobuf messages decode every model of the family exactly as
/// tract's do (the same fields, re-encoded to the same bytes), and every model the
/// library's parser accepts, tract loads, type-checks and optimises with the contract's
/// output shape: the check `mroi_create` ran with tract before the library had its own
/// decoder, now made once here for the whole family.
#[test]
fn the_parser_accepts_what_tract_accepts_across_the_model_family() {
    use prost::Message;
    let base = Architecture::base(96, 54);
    let mut models: Vec<(String, Vec<u8>)> = vec![
        (
            "default.onnx".into(),
            include_bytes!("../models/default.onnx").to_vec(),
        ),
        (
            "default-int8.onnx".into(),
            include_bytes!("../models/default-int8.onnx").to_vec(),
        ),
    ];
    let family = [
        base.clone(),
        Architecture::base(77, 45),
        Architecture {
            channels: 3,
            ..base.clone()
        },
        Architecture {
            predicts_scale: true,
            ..base.clone()
        },
        Architecture {
            int8: true,
            ..base.clone()
        },
        Architecture {
            int8: true,
            skips: Skips::Concat,
            ..base.clone()
        },
        Architecture {
            skips: Skips::Add,
            ..base.clone()
        },
        Architecture {
            skips: Skips::AddBeforeActivation,
            ..base.clone()
        },
        Architecture {
            skips: Skips::Concat,
            ..Architecture::base(131, 77)
        },
        Architecture {
            history: 2,
            output: Activation::Identity,
            ..base.clone()
        },
    ];
    for arch in &family {
        models.push((format!("{arch:?}"), onnx_bytes(arch)));
    }
    // The shipped model re-targeted as `mroi_create` re-targets it.
    let retargeted =
        maritime_roi::model::network::retargeted_bytes(&models[0].1, 1920 / 2, 1088 / 2)
            .unwrap()
            .unwrap();
    models.push(("default.onnx re-targeted to 960x544".into(), retargeted));
    for (name, bytes) in &models {
        let ours = decode(bytes).unwrap();
        let theirs = tract_onnx::onnx()
            .proto_model_for_read(&mut &bytes[..])
            .unwrap();
        assert_eq!(ours.encode_to_vec(), theirs.encode_to_vec(), "{name}");
        // The exported files were written by prost too: nothing in them is unknown to
        // either decoder. (The shipped ones were written by PyTorch's exporter, whose
        // encoding of the same fields differs in bytes.)
        if !name.starts_with("default") {
            assert_eq!(&ours.encode_to_vec(), bytes, "{name}");
        }
        let network = Network::parse(&ours).unwrap();
        let info = &network.info;
        let (_, shape) = tract_plan(&ours, info).unwrap();
        assert_eq!(
            shape,
            [1, info.output_channels(), info.height, info.width],
            "{name}"
        );
    }
}

#[test]
fn a_chain_of_layers_keeps_its_tensors_in_two_shared_buffers() {
    // The base model at 960x576 (1080p analysed at 960x540, padded): the encoder's first
    // output (16 x 480 x 288) and the decoder's last inner one share a buffer, the
    // second largest (16 x 240 x 144) another, and every smaller tensor one of the two.
    let arch = Architecture::base(960, 576);
    let network = Network::parse(&decode(&onnx_bytes(&arch)).unwrap()).unwrap();
    let executor = Executor::new(network).unwrap();
    assert_eq!(
        executor.tensor_bytes(),
        (16 * 480 * 288 + 16 * 240 * 144) * 4
    );
    // On the integer path, the codes of every layer's input (4 channels per word): the
    // frames and the 16-channel tensors at 480 x 288, one buffer each.
    let int8 = Architecture { int8: true, ..arch };
    let network = Network::parse(&decode(&onnx_bytes(&int8)).unwrap()).unwrap();
    let executor = Executor::new(network).unwrap();
    assert!(executor.runs_int8());
    assert_eq!(executor.tensor_bytes(), (960 * 576 + 4 * 480 * 288) * 4);
    // With skips every encoder output a decoder layer adds is kept until then: more.
    let skips = Architecture {
        skips: Skips::Add,
        ..Architecture::base(960, 576)
    };
    let network = Network::parse(&decode(&onnx_bytes(&skips)).unwrap()).unwrap();
    let executor = Executor::new(network).unwrap();
    assert!(executor.tensor_bytes() > (16 * 480 * 288 + 16 * 240 * 144) * 4);
}

#[test]
fn fuzzer_found_models_are_refused_not_panicking() {
    // Found by the `model_bytes` fuzz target: a node without outputs made the parse
    // index out of bounds (a panic, which the C API would have reported as internal).
    // The mutation also broke a name, which the check of the graph's names finds first.
    let bytes = include_bytes!("../fuzz/seeds/model_bytes/node-without-output.onnx");
    let proto = decode(bytes).unwrap();
    let error = Network::parse(&proto).expect_err("refused");
    assert!(error.to_string().contains("which no input"), "{error}");
    // Two nodes of one name (one bit of a name changed): tract refuses to load it, so the
    // library must refuse it too.
    let bytes = include_bytes!("../fuzz/seeds/model_bytes/duplicate-node-name.onnx");
    let proto = decode(bytes).unwrap();
    let error = Network::parse(&proto).expect_err("refused");
    assert!(
        error
            .to_string()
            .contains("named \"QuantizeLinear_conv3_q\""),
        "{error}"
    );
    assert!(tract_plan(&proto, &metadata(&proto).unwrap()).is_err());
    // A zero point renamed to a tensor nothing defines: tract refuses it, and the library
    // no longer reads it as "no zero point".
    let bytes = include_bytes!("../fuzz/seeds/model_bytes/unresolved-input.onnx");
    let proto = decode(bytes).unwrap();
    let error = Network::parse(&proto).expect_err("refused");
    assert!(
        error.to_string().contains("\"actr_ze6o\", which no input"),
        "{error}"
    );
    assert!(tract_plan(&proto, &metadata(&proto).unwrap()).is_err());
}

/// A model of the analysis size rounded up to 64 (as the built-in model is re-targeted)
/// runs on the frames with their last column and row repeated: the pipeline's error map
/// is that model's error map on the padded frames, cropped to the analysis size.
#[test]
fn a_model_of_the_padded_size_sees_the_edge_repeated_and_its_error_map_is_cropped() {
    use common::sea_luma;
    use maritime_roi::{
        Config, DetectorKind, FrameView, ModelSource, Motion, Pipeline, PixelFormat,
    };
    let (w, h) = (200usize, 120usize);
    let (pw, ph) = maritime_roi::model::padded_size(w, h);
    assert_eq!((pw, ph), (256, 128));
    let bytes = onnx_bytes(&Architecture::base(pw, ph));
    let mut config = Config::new(w as u32, h as u32, PixelFormat::Gray8);
    config.detector = DetectorKind::Autoencoder;
    config.model = Some(ModelSource::Bytes(bytes.clone()));
    config.momentum = 1;
    config.motion = Motion::Off;
    let mut pipeline = Pipeline::new(&config).unwrap();
    let frames: Vec<Vec<u8>> = (0..6).map(|t| sea_luma(w as u32, h as u32, t).0).collect();
    for frame in &frames {
        let view = FrameView::packed(PixelFormat::Gray8, w as u32, h as u32, frame).unwrap();
        pipeline.push_frame(&view, None).unwrap();
    }
    assert!(pipeline.is_ready());
    let pad = |frame: &[u8]| -> Vec<u8> {
        (0..pw * ph)
            .map(|i| frame[(i / pw).min(h - 1) * w + (i % pw).min(w - 1)])
            .collect()
    };
    let padded: Vec<Vec<u8>> = frames[1..].iter().map(|f| pad(f)).collect();
    let inputs: Vec<&[u8]> = padded[..4].iter().map(|f| f.as_slice()).collect();
    let network = Network::parse(&decode(&bytes).unwrap()).unwrap();
    let mut error = vec![0.0f32; pw * ph];
    Executor::new(network).unwrap().run(
        Input::Frames(&inputs),
        Output::Error {
            target: &padded[4],
            error: &mut error,
            log_scale: None,
        },
    );
    for (y, row) in pipeline.error_map().chunks_exact(w).enumerate() {
        for (x, &value) in row.iter().enumerate() {
            let expected = error[y * pw + x];
            assert_eq!(value.to_bits(), expected.to_bits(), "({x}, {y})");
        }
    }
    // A model of neither size (the same weights) is re-targeted to the padded size and
    // gives the same error map, bit for bit.
    config.model = Some(ModelSource::Bytes(onnx_bytes(&Architecture::base(
        pw + 64,
        ph,
    ))));
    let mut other = Pipeline::new(&config).unwrap();
    for frame in &frames {
        let view = FrameView::packed(PixelFormat::Gray8, w as u32, h as u32, frame).unwrap();
        other.push_frame(&view, None).unwrap();
    }
    let bits = |map: &[f32]| map.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(other.error_map()), bits(pipeline.error_map()));
}
