//! refsense's kernels in tract's plan give tract's own answers: on MoveNet and the real
//! reference frames, and on small models built from tract's Conv and Resize ops.

mod common;

use common::{max_abs, repo};
use pose_inference::frame::INPUT_BYTES;
use pose_inference::kernels::{Kernels, Replaced, optimize};
use pose_inference::movenet::MoveNet;
use pose_inference::{MOVENET_MODEL, load_image};
use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::change_axes::wire_with_rank_broadcast;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat, PaddingSpec, PoolSpec};
use tract_onnx::tract_core::ops::math::{max, min};
use tract_onnx::tract_core::ops::nn::{
    CoordTransformer, DataFormat, Interpolator, Nearest, Resize,
};

#[test]
fn movenet_with_refsense_kernels_gives_tracts_keypoints_on_real_frames() {
    let model = repo().join(MOVENET_MODEL);
    let mut ours = MoveNet::load_with(&model, Kernels::Refsense).unwrap();
    let mut tract = MoveNet::load_with(&model, Kernels::Tract).unwrap();
    // every depthwise conv and resize of MoveNet, and the clamps that follow 17 of the convs
    // (the other 7 convs feed their 1x1 projection directly)
    assert_eq!(
        ours.replaced(),
        Replaced {
            uniform_consts: 2,
            depthwise: 24,
            clamps: 17,
            resizes: 3
        }
    );
    assert_eq!(tract.replaced(), Replaced::default());
    let frames = [
        "astronaut_lb192.png",
        "pose2sim_cam01_f010_lb192.png",
        "pose2sim_cam01_f050_lb192.png",
        "pose2sim_cam01_f090_lb192.png",
    ];
    for name in frames {
        let rgb = load_image(&repo().join("models/movenet/testdata").join(name)).unwrap();
        let input: &[u8; INPUT_BYTES] = rgb.as_raw().as_slice().try_into().unwrap();
        let flat = |net: &mut MoveNet| -> Vec<f32> {
            net.infer(input)
                .unwrap()
                .iter()
                .flatten()
                .copied()
                .collect()
        };
        let (a, b) = (flat(&mut ours), flat(&mut tract));
        let d = max_abs(&a, &b);
        eprintln!("{name}: refsense kernels vs tract's max abs diff {d:.2e}");
        assert!(d < 1e-4, "{name}: {d}");
    }
}

fn values(n: usize, seed: f32) -> Vec<f32> {
    (0..n)
        .map(|i| ((i as f32 + seed) * 0.613).sin() * 3.0)
        .collect()
}

/// Runs `model` optimised both ways on `input`; returns what was replaced and the max abs diff.
fn both_ways(model: TypedModel, input: Tensor) -> (Replaced, f32) {
    let (tract, none) = optimize(model.clone(), Kernels::Tract).unwrap();
    assert_eq!(none, Replaced::default());
    let (ours, replaced) = optimize(model, Kernels::Refsense).unwrap();
    let run = |m: TypedModel| {
        let out = m
            .into_runnable()
            .unwrap()
            .run(tvec!(input.clone().into_tvalue()))
            .unwrap();
        out[0]
            .to_plain_array_view::<f32>()
            .unwrap()
            .iter()
            .copied()
            .collect::<Vec<f32>>()
    };
    let (a, b) = (run(ours), run(tract));
    (replaced, max_abs(&a, &b))
}

#[allow(clippy::too_many_arguments)]
fn depthwise_model(
    fmt: DataFormat,
    c: usize,
    h: usize,
    w: usize,
    padding: PaddingSpec,
    stride: usize,
    relu6: bool,
) -> (TypedModel, Tensor) {
    let shape: Vec<usize> = if fmt == DataFormat::NHWC {
        vec![1, h, w, c]
    } else {
        vec![1, c, h, w]
    };
    let mut model = TypedModel::default();
    let x = model.add_source("x", f32::fact(&shape)).unwrap();
    let k = model
        .add_const(
            "k",
            Tensor::from_shape(&[c, 1, 3, 3], &values(9 * c, 5.0)).unwrap(),
        )
        .unwrap();
    let b = model
        .add_const("b", Tensor::from_shape(&[c], &values(c, 9.0)).unwrap())
        .unwrap();
    let pool_spec = PoolSpec {
        data_format: fmt,
        kernel_shape: tvec!(3, 3),
        padding,
        dilations: None,
        strides: Some(tvec!(stride, stride)),
        input_channels: c,
        output_channels: c,
    };
    let conv = Conv {
        pool_spec,
        kernel_fmt: KernelFormat::OIHW,
        group: c,
        q_params: None,
    };
    let mut y = model.wire_node("dw", conv, &[x, k, b]).unwrap();
    if relu6 {
        let lo = model.add_const("lo", tensor0(0f32)).unwrap();
        let hi = model.add_const("hi", tensor0(6f32)).unwrap();
        for (name, op, bound) in [("relu6.max", max(), lo), ("relu6.min", min(), hi)] {
            y = wire_with_rank_broadcast(name, &mut model, op, &[y[0], bound]).unwrap();
        }
    }
    model.select_output_outlets(&y).unwrap();
    let input = Tensor::from_shape(&shape, &values(shape.iter().product(), 0.5)).unwrap();
    (model, input)
}

#[test]
fn depthwise_convs_built_from_tracts_conv_op_give_tracts_answers() {
    let paddings = || {
        [
            PaddingSpec::SameUpper,
            PaddingSpec::Valid,
            PaddingSpec::Explicit(tvec!(1, 1), tvec!(1, 1)),
        ]
    };
    let mut n = 0;
    for fmt in [DataFormat::NCHW, DataFormat::NHWC] {
        for (c, h, w) in [(8, 12, 12), (13, 7, 10), (32, 9, 9), (6, 6, 6)] {
            for padding in paddings() {
                for stride in [1, 2] {
                    for relu6 in [false, true] {
                        let what = format!("{fmt:?} c={c} {h}x{w} {padding:?} s{stride} {relu6}");
                        let (model, input) =
                            depthwise_model(fmt, c, h, w, padding.clone(), stride, relu6);
                        let (replaced, d) = both_ways(model, input);
                        assert_eq!(replaced.depthwise, 1, "{what}: {replaced:?}");
                        assert_eq!(replaced.clamps, usize::from(relu6), "{what}: {replaced:?}");
                        assert!(d < 1e-4, "{what}: max abs diff {d}");
                        n += 1;
                    }
                }
            }
        }
    }
    assert_eq!(n, 96);
}

#[test]
fn bilinear_resizes_built_from_tracts_resize_op_give_tracts_answers() {
    for shape in [[1, 3, 5, 7], [1, 24, 24, 24], [2, 1, 1, 4]] {
        let mut model = TypedModel::default();
        let x = model.add_source("x", f32::fact(shape)).unwrap();
        let scales = model
            .add_const("scales", tensor1(&[1f32, 1., 2., 2.]))
            .unwrap();
        let resize = Resize {
            coord_transformer: CoordTransformer::HalfPixel,
            interpolator: Interpolator::Linear,
            nearest: Nearest::Floor,
            optional_scales_input: Some(1),
            optional_sizes_input: None,
        };
        let y = model.wire_node("resize", resize, &[x, scales]).unwrap();
        model.select_output_outlets(&y).unwrap();
        let input = Tensor::from_shape(&shape, &values(shape.iter().product(), 2.0)).unwrap();
        let (replaced, d) = both_ways(model, input);
        assert_eq!(replaced.resizes, 1, "{shape:?}: {replaced:?}");
        assert!(d < 1e-5, "{shape:?}: max abs diff {d}");
    }
}

#[test]
fn a_uniform_constant_operand_becomes_one_element_and_nothing_else_changes() {
    let mut model = TypedModel::default();
    let x = model.add_source("x", f32::fact([1, 4, 5, 3])).unwrap();
    let uniform = Tensor::from_shape(&[1, 1, 1, 3], &[0.25f32; 3]).unwrap();
    let mixed = Tensor::from_shape(&[1, 1, 1, 3], &[0.25f32, 0.5, 0.75]).unwrap();
    let u = model.add_const("uniform", uniform).unwrap();
    let m = model.add_const("mixed", mixed).unwrap();
    let y = model
        .wire_node("scale", tract_onnx::tract_core::ops::math::mul(), &[x, u])
        .unwrap();
    let z = model
        .wire_node(
            "weigh",
            tract_onnx::tract_core::ops::math::add(),
            &[y[0], m],
        )
        .unwrap();
    model.select_output_outlets(&z).unwrap();
    let input = Tensor::from_shape(&[1, 4, 5, 3], &values(60, 1.0)).unwrap();
    let (replaced, d) = both_ways(model, input);
    assert_eq!(replaced.uniform_consts, 1, "{replaced:?}");
    assert!(d < 1e-6, "max abs diff {d}");
}
