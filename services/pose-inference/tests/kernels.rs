//! refsense's kernels in tract's plan give tract's own answers: on MoveNet and the real
//! reference frames, and on small models built from tract's Conv and Resize ops.

mod common;

use common::{max_abs, repo};
use pose_inference::features::SCORE_MIN;
use pose_inference::frame::INPUT_BYTES;
use pose_inference::kernels::{Kernels, Replaced, optimize};
use pose_inference::movenet::{MoveNet, RawKeypoints};
use pose_inference::{MOVENET_MODEL, load_image};
use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::array::GatherNd;
use tract_onnx::tract_core::ops::change_axes::wire_with_rank_broadcast;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat, PaddingSpec, PoolSpec};
use tract_onnx::tract_core::ops::einsum::EinSum;
use tract_onnx::tract_core::ops::math::{max, min};
use tract_onnx::tract_core::ops::nn::{
    CoordTransformer, DataFormat, Interpolator, Nearest, Resize,
};

const FRAMES: [&str; 4] = [
    "astronaut_lb192.png",
    "pose2sim_cam01_f010_lb192.png",
    "pose2sim_cam01_f050_lb192.png",
    "pose2sim_cam01_f090_lb192.png",
];

/// MoveNet with `kernels` and tract's own plan on the real reference frames, keypoints side by
/// side (ours, tract's) per frame.
fn movenet_both_ways(kernels: Kernels, expected: Replaced) -> Vec<(RawKeypoints, RawKeypoints)> {
    let model = repo().join(MOVENET_MODEL);
    let mut ours = MoveNet::load_with(&model, kernels).unwrap();
    let mut tract = MoveNet::load_with(&model, Kernels::Tract).unwrap();
    assert_eq!(ours.replaced(), expected);
    assert_eq!(tract.replaced(), Replaced::default());
    FRAMES
        .iter()
        .map(|name| {
            let rgb = load_image(&repo().join("models/movenet/testdata").join(name)).unwrap();
            let input: &[u8; INPUT_BYTES] = rgb.as_raw().as_slice().try_into().unwrap();
            (ours.infer(input).unwrap(), tract.infer(input).unwrap())
        })
        .collect()
}

/// The max abs difference of the keypoints (normalised coordinates and scores) over the frames.
fn movenet_against_tract(kernels: Kernels, expected: Replaced) -> f32 {
    let mut worst = 0.0f32;
    for (name, (a, b)) in FRAMES.iter().zip(movenet_both_ways(kernels, expected)) {
        let d = max_abs(a.as_flattened(), b.as_flattened());
        eprintln!("{name}: {kernels:?} kernels vs tract's max abs diff {d:.2e}");
        worst = worst.max(d);
    }
    worst
}

/// MoveNet's regression and offset heads at the cells read (each with its depthwise conv and
/// two 1x1 convs); every other depthwise conv and every resize, and the clamps that follow 17
/// of the convs (the other 5 feed their 1x1 projection directly); the keypoint grid's
/// broadcast `Sub`s and the small `Add`s beside them.
const DEPTHWISE_AND_RESIZES: Replaced = Replaced {
    uniform_consts: 2,
    depthwise: 22,
    clamps: 17,
    resizes: 3,
    pointwise: 0,
    convs: 0,
    scaled_inputs: 0,
    heads: 2,
    pairs: 0,
    broadcasts: 6,
};

#[test]
fn movenet_with_refsense_kernels_gives_tracts_keypoints_on_real_frames() {
    // The 1x1 convs are refsense's only where tract's matrix kernels lack FMA; this test's
    // CPUs have it.
    let d = movenet_against_tract(Kernels::Refsense, DEPTHWISE_AND_RESIZES);
    assert!(d < 1e-4, "{d}");
}

#[test]
fn movenet_with_every_refsense_kernel_finds_tracts_keypoints_within_a_pixel() {
    // What the NAO runs: the 1x1 convs too, in 16-bit integers (the 45 of MoveNet's 49 matrix
    // products not in the two gathered heads, the one-channel centre head's too), and the
    // first conv, a 3x3, as its patches and a 1x1 conv of 27 channels. Reduced precision
    // moves a keypoint by hundredths of a pixel, except where two heatmap cells nearly tie
    // and the other one wins: then by a cell (4 px) or more, and the score is the other
    // cell's. Issue #15's bound: a mean error <= 1 px at 192x192.
    // 16 of the 17 clamped depthwise convs write their 1x1 projection's integers directly
    // (the first, channels last, does not), and so do the first conv's patches, from the
    // image's integers (its cast and scaling in the conv's weights).
    let all = Replaced {
        pointwise: 45,
        convs: 1,
        scaled_inputs: 1,
        pairs: 17,
        ..DEPTHWISE_AND_RESIZES
    };
    let (mut sum, mut n, mut within) = (0.0f64, 0usize, 0usize);
    // the joints the classifier uses (score >= SCORE_MIN in tract's answer)
    let (mut used_sum, mut used_n, mut used_worst) = (0.0f64, 0usize, 0.0f64);
    for (name, (a, b)) in FRAMES
        .iter()
        .zip(movenet_both_ways(Kernels::RefsenseAll, all))
    {
        let px: Vec<f64> = a
            .iter()
            .zip(&b)
            .map(|(p, q)| f64::from((p[0] - q[0]).hypot(p[1] - q[1])) * 192.0)
            .collect();
        let worst = px.iter().copied().fold(0.0, f64::max);
        eprintln!(
            "{name}: int16 1x1 convs vs tract's, keypoints off by {:.3} px mean, {worst:.3} px \
             at most",
            px.iter().sum::<f64>() / 17.0
        );
        sum += px.iter().sum::<f64>();
        n += px.len();
        within += px.iter().filter(|&&d| d < 0.2).count();
        for (d, q) in px.iter().zip(&b) {
            if f64::from(q[2]) >= SCORE_MIN {
                used_sum += d;
                used_n += 1;
                used_worst = used_worst.max(*d);
            }
        }
    }
    let mean = sum / n as f64;
    let used_mean = used_sum / used_n as f64;
    eprintln!(
        "all frames: {mean:.3} px mean; {within} of {n} keypoints within 0.2 px; the {used_n} \
         joints the classifier uses: {used_mean:.3} px mean, {used_worst:.3} px at most"
    );
    assert!(mean <= 1.0, "mean keypoint error {mean:.3} px");
    // the near ties are the exception: nearly every keypoint stays where tract's is
    assert!(
        within * 100 >= n * 90,
        "{within} of {n} keypoints within 0.2 px"
    );
    assert!(
        used_mean <= 0.25,
        "the joints the classifier uses moved {used_mean:.3} px on average"
    );
}

fn values(n: usize, seed: f32) -> Vec<f32> {
    (0..n)
        .map(|i| ((i as f32 + seed) * 0.613).sin() * 3.0)
        .collect()
}

/// Runs `model` optimised both ways on `input`; returns what was replaced and the max abs diff.
fn both_ways(model: TypedModel, input: Tensor) -> (Replaced, f32) {
    let (replaced, d, _) = both_ways_with(model, input, Kernels::Refsense);
    (replaced, d)
}

/// [`both_ways`] with refsense's `kernels`, and the largest magnitude of tract's output.
fn both_ways_with(model: TypedModel, input: Tensor, kernels: Kernels) -> (Replaced, f32, f32) {
    both_ways_on(model, &[input], kernels)
}

/// [`both_ways_with`] on a model of several inputs.
fn both_ways_on(model: TypedModel, inputs: &[Tensor], kernels: Kernels) -> (Replaced, f32, f32) {
    let (tract, none) = optimize(model.clone(), Kernels::Tract).unwrap();
    assert_eq!(none, Replaced::default());
    let (ours, replaced) = optimize(model, kernels).unwrap();
    let run = |m: TypedModel| {
        let inputs = inputs.iter().map(|t| t.clone().into_tvalue()).collect();
        let out = m.into_runnable().unwrap().run(inputs).unwrap();
        out[0]
            .to_plain_array_view::<f32>()
            .unwrap()
            .iter()
            .copied()
            .collect::<Vec<f32>>()
    };
    let (a, b) = (run(ours), run(tract));
    let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    (replaced, max_abs(&a, &b), scale)
}

fn depthwise_model(
    fmt: DataFormat,
    c: usize,
    [h, w]: [usize; 2],
    padding: PaddingSpec,
    stride: usize,
    relu6: bool,
) -> (TypedModel, Tensor) {
    conv_model(fmt, [c, c, c], [h, w], padding, stride, relu6)
}

/// A 3x3 conv of `c` -> `o` channels in `group`s as tract's `Conv` op, optionally with a ReLU6.
fn conv_model(
    fmt: DataFormat,
    [c, o, group]: [usize; 3],
    [h, w]: [usize; 2],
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
    let y = wire_conv(&mut model, x, fmt, [c, o, group], padding, stride, relu6);
    model.select_output_outlets(&y).unwrap();
    let input = Tensor::from_shape(&shape, &values(shape.iter().product(), 0.5)).unwrap();
    (model, input)
}

/// [`conv_model`]'s conv (and ReLU6) on `x`.
fn wire_conv(
    model: &mut TypedModel,
    x: OutletId,
    fmt: DataFormat,
    [c, o, group]: [usize; 3],
    padding: PaddingSpec,
    stride: usize,
    relu6: bool,
) -> TVec<OutletId> {
    let k = model
        .add_const(
            "k",
            Tensor::from_shape(&[o, c / group, 3, 3], &values(9 * o * c / group, 5.0)).unwrap(),
        )
        .unwrap();
    let b = model
        .add_const("b", Tensor::from_shape(&[o], &values(o, 9.0)).unwrap())
        .unwrap();
    let pool_spec = PoolSpec {
        data_format: fmt,
        kernel_shape: tvec!(3, 3),
        padding,
        dilations: None,
        strides: Some(tvec!(stride, stride)),
        input_channels: c,
        output_channels: o,
    };
    let conv = Conv {
        pool_spec,
        kernel_fmt: KernelFormat::OIHW,
        group,
        q_params: None,
    };
    let mut y = model.wire_node("dw", conv, &[x, k, b]).unwrap();
    if relu6 {
        let lo = model.add_const("lo", tensor0(0f32)).unwrap();
        let hi = model.add_const("hi", tensor0(6f32)).unwrap();
        for (name, op, bound) in [("relu6.max", max(), lo), ("relu6.min", min(), hi)] {
            y = wire_with_rank_broadcast(name, model, op, &[y[0], bound]).unwrap();
        }
    }
    y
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
                            depthwise_model(fmt, c, [h, w], padding.clone(), stride, relu6);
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
fn three_by_three_convs_built_from_tracts_conv_op_give_tracts_answers() {
    // channels-last input, group 1: MoveNet's first conv (3 -> 32, stride 2, padding after)
    // and others; over CHW, or in groups, they stay tract's
    let mut n = 0;
    for (c, o) in [(3, 32), (3, 5), (8, 4), (1, 17)] {
        for [h, w] in [[12, 12], [7, 10], [3, 3], [16, 9]] {
            for padding in [
                PaddingSpec::Explicit(tvec!(0, 0), tvec!(1, 1)),
                PaddingSpec::SameUpper,
                PaddingSpec::Valid,
            ] {
                for stride in [1, 2] {
                    for relu6 in [false, true] {
                        let what = format!("{c}->{o} {h}x{w} {padding:?} s{stride} {relu6}");
                        let shape = [c, o, 1];
                        let (model, input) = conv_model(
                            DataFormat::NHWC,
                            shape,
                            [h, w],
                            padding.clone(),
                            stride,
                            relu6,
                        );
                        let (replaced, d, _) = both_ways_with(model, input, Kernels::RefsenseAll);
                        assert_eq!(replaced.convs, 1, "{what}: {replaced:?}");
                        assert_eq!(replaced.pointwise, 0, "{what}: {replaced:?}");
                        // as the 1x1 convs' test: 9 c products of weights and inputs up to 3
                        let tol = 1e-4 * (9 * c) as f32 * 9.0;
                        assert!(d <= tol, "{what}: max abs diff {d}, tolerance {tol}");
                        n += 1;
                    }
                }
            }
        }
    }
    assert_eq!(n, 4 * 4 * 3 * 2 * 2);
    for (fmt, shape) in [(DataFormat::NCHW, [3, 8, 1]), (DataFormat::NHWC, [4, 8, 2])] {
        let (model, input) = conv_model(fmt, shape, [9, 9], PaddingSpec::SameUpper, 1, true);
        let (replaced, d, _) = both_ways_with(model, input, Kernels::RefsenseAll);
        assert_eq!(replaced.convs, 0, "{fmt:?} {shape:?}");
        assert!(d < 1e-4, "{fmt:?} {shape:?}: {d}");
    }
}

/// Binary ops whose operands broadcast against each other, as tract leaves them on its
/// generic path (MoveNet's keypoint grid among them): refsense's, bit for bit tract's answer.
#[test]
fn broadcast_binary_ops_give_tracts_answers_exactly() {
    use tract_onnx::tract_core::ops::math::{add, mul, sub};
    type Wire = fn() -> tract_onnx::tract_core::ops::binary::TypedBinOp;
    let shapes: &[([usize; 3], [usize; 3])] = &[
        ([48, 48, 1], [1, 1, 17]),
        ([3, 1, 5], [3, 4, 1]),
        ([1, 6, 2], [4, 1, 1]),
    ];
    let ops: &[Wire] = &[add, sub, mul];
    for &(sa, sb) in shapes {
        for op in ops {
            let mut model = TypedModel::default();
            let a = model.add_source("a", f32::fact(sa)).unwrap();
            let b = model.add_source("b", f32::fact(sb)).unwrap();
            let y = wire_with_rank_broadcast("op", &mut model, op(), &[a, b]).unwrap();
            model.select_output_outlets(&y).unwrap();
            let inputs = [
                Tensor::from_shape(&sa, &values(sa.iter().product(), 0.5)).unwrap(),
                Tensor::from_shape(&sb, &values(sb.iter().product(), 2.5)).unwrap(),
            ];
            let (replaced, d, _) = both_ways_on(model, &inputs, Kernels::Refsense);
            let what = format!("{:?} {sa:?} {sb:?}", op());
            assert_eq!(replaced.broadcasts, 1, "{what}: {replaced:?}");
            assert_eq!(d, 0.0, "{what}");
        }
    }
}

/// MoveNet's input: an `i32` image cast to f32 and scaled (`x * 0.00784302 - 1`), then the
/// first conv; and other scalings, of f32 or integer inputs. The scaling and the cast go into
/// the conv (its weights, its bias, the padding's value), and its patches write the 1x1
/// conv's integers from the image's: the same answers as tract's, within the 16 bits.
#[test]
fn the_first_convs_input_scaling_goes_into_it_and_gives_tracts_answers() {
    use tract_onnx::tract_core::ops::cast::cast;
    use tract_onnx::tract_core::ops::math::{add, div, mul, sub};
    type Wire = fn() -> tract_onnx::tract_core::ops::binary::TypedBinOp;
    let movenet: &[(Wire, f32, bool)] = &[(mul, 0.00784302, false), (sub, 1.0, false)];
    let others: &[(Wire, f32, bool)] = &[(div, 64.0, false), (sub, 2.0, true), (add, 0.5, false)];
    let mut n = 0;
    for (integer, chain) in [
        (true, movenet),
        (false, movenet),
        (true, others),
        (false, others),
    ] {
        for (c, o, [h, w], stride) in [(3, 32, [12, 12], 2), (3, 5, [7, 10], 1), (2, 4, [9, 6], 2)]
        {
            let what = format!(
                "integer {integer}, {} ops, {c}->{o} {h}x{w} s{stride}",
                chain.len()
            );
            let shape = [1, h, w, c];
            let mut model = TypedModel::default();
            let (mut x, input) = if integer {
                let pixels: Vec<i32> = (0..h * w * c).map(|i| (i * 37 % 256) as i32).collect();
                let x = model.add_source("x", i32::fact(shape)).unwrap();
                let x = model
                    .wire_node("cast", cast(f32::datum_type()), &[x])
                    .unwrap()[0];
                (x, Tensor::from_shape(&shape, &pixels).unwrap())
            } else {
                let x = model.add_source("x", f32::fact(shape)).unwrap();
                (
                    x,
                    Tensor::from_shape(&shape, &values(h * w * c, 0.5)).unwrap(),
                )
            };
            for (i, &(op, k, flipped)) in chain.iter().enumerate() {
                let k = model.add_const(format!("k{i}"), tensor0(k)).unwrap();
                let operands = if flipped { [k, x] } else { [x, k] };
                let name = format!("scale{i}");
                x = wire_with_rank_broadcast(name, &mut model, op(), &operands).unwrap()[0];
            }
            let padding = PaddingSpec::Explicit(tvec!(0, 0), tvec!(1, 1));
            let y = wire_conv(
                &mut model,
                x,
                DataFormat::NHWC,
                [c, o, 1],
                padding,
                stride,
                true,
            );
            model.select_output_outlets(&y).unwrap();
            let (replaced, d, _) = both_ways_with(model, input, Kernels::RefsenseAll);
            assert_eq!(
                (replaced.convs, replaced.scaled_inputs, replaced.pairs),
                (1, 1, 1),
                "{what}: {replaced:?}"
            );
            // the scaled inputs are up to 1-4 (integers: exact), weights up to 2.5
            let tol = 1e-4 * (9 * c) as f32 * 10.0;
            assert!(d <= tol, "{what}: max abs diff {d}, tolerance {tol}");
            n += 1;
        }
    }
    assert_eq!(n, 4 * 3);
}

/// A 1x1 conv as MoveNet's decluttered graph has it: tract's `EinSum` with `axes` (input
/// `IHW` or `NIHW`, weights `OI`, output `OHW`, `NOHW` or `NHWO`), its bias add, the block
/// input added back (when `residual`: input and output alike), and a ReLU6.
fn pointwise_model(
    axes: &str,
    k: usize,
    o: usize,
    [h, w]: [usize; 2],
    residual: bool,
    clamp: Option<f32>,
) -> (TypedModel, Tensor) {
    let (inputs, output) = axes.split_once(",OI->").unwrap();
    let x_shape = match inputs {
        "IHW" => vec![k, h, w],
        "NIHW" => vec![1, k, h, w],
        "NHWI" => vec![1, h, w, k],
        other => panic!("input axes {other}"),
    };
    let (y_shape, bias_shape) = match output {
        "OHW" => (vec![o, h, w], vec![o, 1, 1]),
        "NOHW" => (vec![1, o, h, w], vec![1, o, 1, 1]),
        "NHWO" => (vec![1, h, w, o], vec![1, 1, 1, o]),
        other => panic!("output axes {other}"),
    };
    let mut model = TypedModel::default();
    let x = model.add_source("x", f32::fact(&x_shape)).unwrap();
    let weights = model
        .add_const(
            "w",
            Tensor::from_shape(&[o, k], &values(o * k, 5.0)).unwrap(),
        )
        .unwrap();
    let bias = model
        .add_const(
            "b",
            Tensor::from_shape(&bias_shape, &values(o, 9.0)).unwrap(),
        )
        .unwrap();
    let einsum = EinSum::new(axes.parse().unwrap(), f32::datum_type());
    let mut y = model.wire_node("conv", einsum, &[x, weights]).unwrap();
    y = model
        .wire_node(
            "conv.bias",
            tract_onnx::tract_core::ops::math::add(),
            &[y[0], bias],
        )
        .unwrap();
    if residual {
        assert_eq!(x_shape, y_shape);
        y = model
            .wire_node("add", tract_onnx::tract_core::ops::math::add(), &[y[0], x])
            .unwrap();
    }
    if let Some(bound) = clamp {
        let one = |v: f32| Tensor::from_shape(&vec![1; y_shape.len()], &[v]).unwrap();
        let lo = model.add_const("lo", one(0.0)).unwrap();
        y = model.wire_node("relu.max", max(), &[y[0], lo]).unwrap();
        // an infinite bound: a ReLU alone
        if bound.is_finite() {
            let hi = model.add_const("hi", one(bound)).unwrap();
            y = model.wire_node("relu6.min", min(), &[y[0], hi]).unwrap();
        }
    }
    model.select_output_outlets(&y).unwrap();
    let input = Tensor::from_shape(&x_shape, &values(k * h * w, 2.0)).unwrap();
    (model, input)
}

#[test]
fn one_by_one_convs_built_from_tracts_einsum_give_tracts_answers() {
    let mut n = 0;
    for axes in [
        "IHW,OI->OHW",
        "NIHW,OI->NOHW",
        "IHW,OI->NOHW",
        "IHW,OI->NHWO",
        "NHWI,OI->OHW",
    ] {
        for (k, o) in [
            (16, 96),
            (96, 24),
            (24, 24),
            (144, 32),
            (5, 7),
            (1, 1),
            (32, 32),
            (96, 17),
        ] {
            for hw in [[12, 12], [7, 9], [1, 3], [24, 24]] {
                let alike = k == o && axes.starts_with('N') == axes.contains("->N");
                for residual in [false, true].into_iter().filter(|r| !r || alike) {
                    for clamp in [None, Some(6.0), Some(f32::INFINITY)] {
                        let what =
                            format!("{axes} {k}->{o} {hw:?} residual {residual} clamp {clamp:?}");
                        let (model, input) = pointwise_model(axes, k, o, hw, residual, clamp);
                        // the clamp (a ReLU6, or a ReLU alone) goes into the conv
                        let (plan, _) = optimize(model.clone(), Kernels::RefsenseAll).unwrap();
                        let left: Vec<_> = plan.nodes().iter().map(|n| n.op.name()).collect();
                        assert!(
                            left.iter()
                                .all(|n| !n.contains("Max") && !n.contains("Min")),
                            "{what}: {left:?}"
                        );
                        let (replaced, d, _) = both_ways_with(model, input, Kernels::RefsenseAll);
                        assert_eq!(replaced.pointwise, 1, "{what}: {replaced:?}");
                        // 16-bit integers: within 1e-4 of the largest sum there could be (k
                        // products of weights and inputs up to 3); a bias, residual, clamp or
                        // layout wired wrong is off by the values themselves. The kernel's own
                        // tests check its rounding bound exactly.
                        let tol = 1e-4 * k as f32 * 9.0;
                        assert!(d <= tol, "{what}: max abs diff {d}, tolerance {tol}");
                        n += 1;
                    }
                }
            }
        }
    }
    // 5 layouts x 8 conv shapes x 4 sizes x 3 clamps, and the residual for the 3 square convs
    // where input and output are alike (OHW from IHW, NOHW from NIHW)
    assert_eq!(n, 5 * 8 * 4 * 3 + 2 * 3 * 4 * 3);
}

/// A depthwise conv (CHW) and a 1x1 conv of `o` channels after it (`NIHW,OI->NOHW` with its
/// bias); with `tee`, the depthwise conv's output is a model output too.
fn depthwise_then_pointwise(
    c: usize,
    o: usize,
    hw: [usize; 2],
    stride: usize,
    relu6: bool,
    tee: bool,
) -> (TypedModel, Tensor) {
    let padding = PaddingSpec::Explicit(tvec!(1, 1), tvec!(1, 1));
    let (mut model, input) = depthwise_model(DataFormat::NCHW, c, hw, padding, stride, relu6);
    let dw = model.outputs[0];
    let weights = Tensor::from_shape(&[o, c], &values(o * c, 3.0)).unwrap();
    let weights = model.add_const("w", weights).unwrap();
    let bias = Tensor::from_shape(&[1, o, 1, 1], &values(o, 4.0)).unwrap();
    let bias = model.add_const("pw.b", bias).unwrap();
    let einsum = EinSum::new("NIHW,OI->NOHW".parse().unwrap(), f32::datum_type());
    let y = model.wire_node("pw", einsum, &[dw, weights]).unwrap();
    let y = model
        .wire_node(
            "pw.bias",
            tract_onnx::tract_core::ops::math::add(),
            &[y[0], bias],
        )
        .unwrap();
    let outputs = if tee { vec![y[0], dw] } else { vec![y[0]] };
    model.select_output_outlets(&outputs).unwrap();
    (model, input)
}

#[test]
fn a_clamped_depthwise_conv_writes_its_one_by_one_convs_integers_and_gives_tracts_answers() {
    let mut n = 0;
    for (c, o, hw) in [
        (8, 4, [12, 12]),
        (13, 6, [7, 10]),
        (32, 8, [6, 6]),
        (6, 12, [24, 24]),
    ] {
        for stride in [1, 2] {
            for relu6 in [false, true] {
                for tee in [false, true] {
                    let what = format!("{c}->{o} {hw:?} s{stride} relu6 {relu6} tee {tee}");
                    let (model, input) = depthwise_then_pointwise(c, o, hw, stride, relu6, tee);
                    let (replaced, d, _) = both_ways_with(model, input, Kernels::RefsenseAll);
                    assert_eq!((replaced.depthwise, replaced.pointwise), (1, 1), "{what}");
                    // only a clamped conv read by the 1x1 conv alone
                    let fused = usize::from(relu6 && !tee);
                    assert_eq!(replaced.pairs, fused, "{what}: {replaced:?}");
                    // 16-bit integers, as the 1x1 conv test above: inputs up to 6 (the clamp)
                    // or the depthwise sums' ~10, weights up to 2.5
                    let tol = 1e-4 * c as f32 * 25.0;
                    assert!(d <= tol, "{what}: max abs diff {d}, tolerance {tol}");
                    n += 1;
                }
            }
        }
    }
    assert_eq!(n, 4 * 2 * 2 * 2);
}

#[test]
fn a_one_channel_conv_as_tract_declutters_it_gives_tracts_answers() {
    // tract drops the weights' O axis of 1 and names the output's unit channel axis anew
    for (k, hw) in [(96, [48, 48]), (5, [7, 9]), (1, [2, 12])] {
        for relu6 in [false, true] {
            let mut model = TypedModel::default();
            let x = model.add_source("x", f32::fact([k, hw[0], hw[1]])).unwrap();
            let w = model
                .add_const("w", Tensor::from_shape(&[k], &values(k, 5.0)).unwrap())
                .unwrap();
            let b = model
                .add_const("b", Tensor::from_shape(&[1, 1, 1, 1], &[0.25f32]).unwrap())
                .unwrap();
            let einsum = EinSum::new("IHW,I->NHWa".parse().unwrap(), f32::datum_type());
            let mut y = model.wire_node("conv", einsum, &[x, w]).unwrap();
            let add = tract_onnx::tract_core::ops::math::add();
            y = model.wire_node("conv.bias", add, &[y[0], b]).unwrap();
            if relu6 {
                let one = |v: f32| Tensor::from_shape(&[1, 1, 1, 1], &[v]).unwrap();
                let lo = model.add_const("lo", one(0.0)).unwrap();
                let hi = model.add_const("hi", one(6.0)).unwrap();
                y = model.wire_node("relu6.max", max(), &[y[0], lo]).unwrap();
                y = model.wire_node("relu6.min", min(), &[y[0], hi]).unwrap();
            }
            model.select_output_outlets(&y).unwrap();
            let input =
                Tensor::from_shape(&[k, hw[0], hw[1]], &values(k * hw[0] * hw[1], 2.0)).unwrap();
            let (replaced, d, _) = both_ways_with(model, input, Kernels::RefsenseAll);
            assert_eq!(replaced.pointwise, 1, "{k} {hw:?} {relu6}: {replaced:?}");
            // as the other 1x1 convs: within 1e-4 of the largest sum there could be
            let tol = 1e-4 * k as f32 * 9.0;
            assert!(
                d <= tol,
                "{k} {hw:?} {relu6}: max abs diff {d}, tolerance {tol}"
            );
        }
    }
}

/// A 1x1 conv of 4 -> 2 channels with `axes` on an input of `x_shape`, then the add of a
/// constant of `add_shape` (none if `None`): optimised both ways, it must stay tract's.
fn stays_tracts(axes: &str, x_shape: [usize; 3], add_shape: Option<[usize; 3]>) {
    let mut model = TypedModel::default();
    let x = model.add_source("x", f32::fact(x_shape)).unwrap();
    let weights = model
        .add_const("w", Tensor::from_shape(&[2, 4], &values(8, 1.0)).unwrap())
        .unwrap();
    let einsum = EinSum::new(axes.parse().unwrap(), f32::datum_type());
    let mut y = model.wire_node("conv", einsum, &[x, weights]).unwrap();
    if let Some(shape) = add_shape {
        let n = shape.iter().product();
        let c = model
            .add_const("b", Tensor::from_shape(&shape, &values(n, 9.0)).unwrap())
            .unwrap();
        y = model
            .wire_node(
                "conv.bias",
                tract_onnx::tract_core::ops::math::add(),
                &[y[0], c],
            )
            .unwrap();
    }
    model.select_output_outlets(&y).unwrap();
    let n = x_shape.iter().product();
    let input = Tensor::from_shape(&x_shape, &values(n, 2.0)).unwrap();
    let (replaced, d, _) = both_ways_with(model, input, Kernels::RefsenseAll);
    assert_eq!(
        replaced.pointwise, 0,
        "{axes} {x_shape:?} + {add_shape:?}: {replaced:?}"
    );
    assert!(d < 1e-6);
}

#[test]
fn a_one_by_one_conv_without_its_bias_or_in_another_layout_stays_tracts() {
    // without the bias add the pattern is not MoveNet's: left alone
    stays_tracts("IHW,OI->OHW", [4, 3, 3], None);
    // HWC planes in and out: another layout, tract's
    stays_tracts("HWI,OI->HWO", [3, 3, 4], Some([1, 1, 2]));
    // an add of one value per column (as many columns as output channels), not per channel
    stays_tracts("IHW,OI->OHW", [4, 3, 2], Some([1, 1, 2]));
}

/// How a test head is built: the depthwise conv's format, the 1x1 convs' widths, each one's
/// activation but the last's, and what else reads the chain.
struct HeadSpec {
    fmt: DataFormat,
    c: usize,
    hw: [usize; 2],
    widths: Vec<usize>,
    activation: Activation,
    /// The first 1x1 conv's output is a model output too (so the chain must stay whole).
    read_elsewhere: bool,
    /// The last 1x1 conv's output channels first (a `GatherNd` of 3 indices then reads
    /// single values, not a head's cell).
    channels_first_out: bool,
}

#[derive(Clone, Copy, Debug)]
enum Activation {
    None,
    Relu,
    Relu6,
}

/// A head as MoveNet's decluttered model has it: a 3x3 depthwise conv, 1x1 convs (tract's
/// `EinSum`, a bias add, the activation), then a `GatherNd` of the cells of `cells` (`[n, 3]`,
/// a second input). Returns the model and its two inputs.
fn head_model(spec: &HeadSpec, cells: &[[i64; 3]]) -> (TypedModel, [Tensor; 2]) {
    let (c, [h, w]) = (spec.c, spec.hw);
    let batch = spec.fmt == DataFormat::NCHW;
    let shape = if batch {
        vec![1, c, h, w]
    } else {
        vec![c, h, w]
    };
    let mut model = TypedModel::default();
    let x = model.add_source("x", f32::fact(&shape)).unwrap();
    let idx = model
        .add_source("cells", i64::fact([cells.len(), 3]))
        .unwrap();
    let konst = |model: &mut TypedModel, name: &str, shape: &[usize], seed: f32| {
        let n = shape.iter().product();
        let t = Tensor::from_shape(shape, &values(n, seed)).unwrap();
        model.add_const(name, t).unwrap()
    };
    let k = konst(&mut model, "dw.k", &[c, 1, 3, 3], 5.0);
    let b = konst(&mut model, "dw.b", &[c], 9.0);
    let pool_spec = PoolSpec {
        data_format: spec.fmt,
        kernel_shape: tvec!(3, 3),
        padding: PaddingSpec::SameUpper,
        dilations: None,
        strides: Some(tvec!(1, 1)),
        input_channels: c,
        output_channels: c,
    };
    let conv = Conv {
        pool_spec,
        kernel_fmt: KernelFormat::OIHW,
        group: c,
        q_params: None,
    };
    let mut y = model.wire_node("dw", conv, &[x, k, b]).unwrap()[0];
    let mut width = c;
    let mut outputs = vec![];
    for (i, &o) in spec.widths.iter().enumerate() {
        let last = i + 1 == spec.widths.len();
        let n = if batch { "N" } else { "" };
        let (axes, bias_shape) = if last && !spec.channels_first_out {
            (format!("{n}IHW,OI->NHWO"), vec![1, 1, 1, o])
        } else if batch {
            ("NIHW,OI->NOHW".to_string(), vec![1, o, 1, 1])
        } else {
            ("IHW,OI->OHW".to_string(), vec![o, 1, 1])
        };
        let wt = konst(&mut model, &format!("l{i}.w"), &[o, width], 2.0 + i as f32);
        let bt = konst(&mut model, &format!("l{i}.b"), &bias_shape, 3.0 + i as f32);
        let einsum = EinSum::new(axes.parse().unwrap(), f32::datum_type());
        y = model.wire_node(format!("l{i}"), einsum, &[y, wt]).unwrap()[0];
        y = model
            .wire_node(
                format!("l{i}.bias"),
                tract_onnx::tract_core::ops::math::add(),
                &[y, bt],
            )
            .unwrap()[0];
        if !last {
            let rank = model.outlet_fact(y).unwrap().rank();
            let one = |v: f32| Tensor::from_shape(&vec![1; rank], &[v]).unwrap();
            if !matches!(spec.activation, Activation::None) {
                let lo = model.add_const(format!("l{i}.lo"), one(0.0)).unwrap();
                y = model
                    .wire_node(format!("l{i}.max"), max(), &[y, lo])
                    .unwrap()[0];
            }
            if matches!(spec.activation, Activation::Relu6) {
                let hi = model.add_const(format!("l{i}.hi"), one(6.0)).unwrap();
                y = model
                    .wire_node(format!("l{i}.min"), min(), &[y, hi])
                    .unwrap()[0];
            }
            if i == 0 && spec.read_elsewhere {
                outputs.push(y);
            }
        }
        width = o;
    }
    let g = model
        .wire_node("gather", GatherNd::new(0), &[y, idx])
        .unwrap();
    outputs.insert(0, g[0]);
    model.select_output_outlets(&outputs).unwrap();
    let input = Tensor::from_shape(&shape, &values(shape.iter().product(), 0.5)).unwrap();
    let flat: Vec<i64> = cells.iter().flatten().copied().collect();
    let cells = Tensor::from_shape(&[cells.len(), 3], &flat).unwrap();
    (model, [input, cells])
}

#[test]
fn heads_read_at_a_few_cells_give_tracts_answers_at_those_cells() {
    let mut n = 0;
    for fmt in [DataFormat::CHW, DataFormat::NCHW] {
        for (c, widths) in [
            (24, vec![96, 34]),
            (5, vec![7, 3]),
            (4, vec![6]),
            (3, vec![4, 5, 2]),
        ] {
            for hw in [[48, 48], [7, 9], [2, 5]] {
                for activation in [Activation::None, Activation::Relu, Activation::Relu6] {
                    let [h, w] = hw.map(|v| v as i64);
                    // the corners (where the padding is), the middle, one cell twice
                    let cells = [
                        [0, 0, 0],
                        [0, h - 1, w - 1],
                        [0, h / 2, w / 2],
                        [0, 0, w - 1],
                        [0, 0, 0],
                    ];
                    let spec = HeadSpec {
                        fmt,
                        c,
                        hw,
                        widths: widths.clone(),
                        activation,
                        read_elsewhere: false,
                        channels_first_out: false,
                    };
                    let what = format!("{fmt:?} {c} -> {widths:?} {hw:?} {activation:?}");
                    for kernels in [Kernels::Refsense, Kernels::RefsenseAll] {
                        let (model, inputs) = head_model(&spec, &cells);
                        let (replaced, d, scale) = both_ways_on(model, &inputs, kernels);
                        assert_eq!(replaced.heads, 1, "{what}: {replaced:?}");
                        // the whole chain is the head's: no conv of it is left to replace
                        assert_eq!((replaced.depthwise, replaced.pointwise), (0, 0), "{what}");
                        // f32 both ways, summed in another order; a tap, bias or layer wired
                        // wrong is off by the values themselves
                        assert!(
                            d <= 1e-5 * scale.max(1.0),
                            "{what}: max abs diff {d} (scale {scale})"
                        );
                        n += 1;
                    }
                }
            }
        }
    }
    assert_eq!(n, 2 * 4 * 3 * 3 * 2);
}

#[test]
fn a_head_read_elsewhere_or_gathered_by_channel_stays_tracts() {
    let cells = [[0, 1, 2], [0, 0, 0]];
    for (read_elsewhere, channels_first_out) in [(true, false), (false, true)] {
        let spec = HeadSpec {
            fmt: DataFormat::CHW,
            c: 5,
            hw: [7, 9],
            widths: vec![7, 3],
            activation: Activation::Relu,
            read_elsewhere,
            channels_first_out,
        };
        let (model, inputs) = head_model(&spec, &cells);
        let (replaced, d, scale) = both_ways_on(model, &inputs, Kernels::Refsense);
        assert_eq!(
            replaced.heads, 0,
            "{read_elsewhere} {channels_first_out}: {replaced:?}"
        );
        assert_eq!(replaced.depthwise, 1);
        assert!(d <= 1e-5 * scale.max(1.0), "{d} (scale {scale})");
    }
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
