//! tract vs the reference outputs shipped with the models (ONNX Runtime on the same files).

mod common;

use common::{max_abs, repo};
use pose_inference::classifier::{self, GestureMlp};
use pose_inference::features::{self, Keypoints};
use pose_inference::frame::{FrameView, INPUT_BYTES, Letterbox, Roi};
use pose_inference::movenet::MoveNet;
use pose_inference::pipeline::PosePipeline;
use pose_inference::{GESTURE_MODEL, MOVENET_MODEL, load_image};
use serde_json::Value;

fn json(rel: &str) -> Value {
    let text = std::fs::read_to_string(repo().join(rel)).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn keypoints(v: &Value) -> Keypoints {
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 17);
    core::array::from_fn(|j| {
        let r = f32s(&rows[j]);
        [r[0], r[1], r[2]]
    })
}

#[test]
fn movenet_matches_onnx_runtime_on_the_reference_inputs() {
    let reference = json("models/movenet/reference.json");
    let mut net = MoveNet::load(repo().join(MOVENET_MODEL)).unwrap();
    for image in reference["images"].as_array().unwrap() {
        let png = repo()
            .join("models/movenet")
            .join(image["input_png"].as_str().unwrap());
        let rgb = load_image(&png).unwrap();
        assert_eq!(rgb.dimensions(), (192, 192));
        let input: &[u8; INPUT_BYTES] = rgb.as_raw().as_slice().try_into().unwrap();
        let got = net.infer(input).unwrap();
        let got: Vec<f32> = got.iter().flatten().copied().collect();
        let want: Vec<f32> = image["output_ort"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(f32s)
            .collect();
        let d = max_abs(&got, &want);
        eprintln!("{}: tract vs ORT max abs diff {d:.2e}", png.display());
        // Measured 3e-6 here (README); the bound leaves room for other CPUs' kernels.
        assert!(d <= 1e-4, "{}: max abs diff {d}", png.display());
    }
}

/// Our own letterbox (image crate's triangle filter) of the source photos instead of PIL's:
/// the geometry is the reference's exactly and the keypoints stay close.
#[test]
fn own_letterbox_of_the_source_images_matches_the_reference_geometry() {
    let reference = json("models/movenet/reference.json");
    let mut pipeline =
        PosePipeline::load(&repo().join(MOVENET_MODEL), &repo().join(GESTURE_MODEL)).unwrap();
    for image in reference["images"].as_array().unwrap() {
        let src = load_image(
            &repo()
                .join("models/movenet")
                .join(image["source"].as_str().unwrap()),
        )
        .unwrap();
        let lb_ref = &image["letterbox"];
        let lb = Letterbox::new(Roi::full(src.width(), src.height()));
        assert_eq!(lb.scale, lb_ref["scale"].as_f64().unwrap());
        assert_eq!(
            u64::from(lb.resized_w),
            lb_ref["resized_w"].as_u64().unwrap()
        );
        assert_eq!(
            u64::from(lb.resized_h),
            lb_ref["resized_h"].as_u64().unwrap()
        );
        assert_eq!(u64::from(lb.pad_x), lb_ref["pad_x"].as_u64().unwrap());
        assert_eq!(u64::from(lb.pad_y), lb_ref["pad_y"].as_u64().unwrap());

        let pose = pipeline
            .process(&FrameView::rgb(&src), Roi::full(src.width(), src.height()))
            .unwrap();
        let want: Vec<[f32; 3]> = image["output_ort"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                let r = f32s(r);
                [r[0], r[1], r[2]]
            })
            .collect();
        // Compare confident joints in normalised units, after mapping back.
        let mut worst = 0.0f32;
        for (k, w) in pose.keypoints.iter().zip(&want) {
            if w[2] < 0.3 {
                continue;
            }
            let (x, y) = pose.letterbox.to_input(k[0], k[1]);
            worst = worst.max((x - w[1]).abs()).max((y - w[0]).abs());
        }
        eprintln!(
            "{}: own letterbox, confident joints max diff {worst:.4}",
            image["source"]
        );
        assert!(worst <= 0.01, "{}: {worst}", image["source"]);
    }
}

#[test]
fn features_match_the_python_reference() {
    let reference = json("models/gesture/reference.json");
    for (i, s) in reference["skeletons"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        let kp = keypoints(&s["keypoints"]);
        let got = features::compute(&kp).values;
        let want = f32s(&s["features"]);
        let d = max_abs(&got, &want);
        assert!(
            d <= 1e-5,
            "skeleton {i} ({}): max abs diff {d}\n{got:?}\n{want:?}",
            s["origin"]
        );
    }
}

#[test]
fn classifier_matches_onnx_runtime() {
    let reference = json("models/gesture/reference.json");
    let mlp = GestureMlp::load(repo().join(GESTURE_MODEL)).unwrap();
    let mut n = 0;
    for v in reference["feature_vectors"].as_array().unwrap() {
        let f: [f32; features::N_FEATURES] = f32s(&v["features"]).try_into().unwrap();
        let got = mlp.probabilities(&f).unwrap();
        let d = max_abs(&got, &f32s(&v["probabilities"]));
        assert!(
            d <= 1e-5,
            "{}: {got:?} vs {:?}",
            v["label"],
            v["probabilities"]
        );
        n += 1;
    }
    for s in reference["skeletons"].as_array().unwrap() {
        let f = features::compute(&keypoints(&s["keypoints"])).values;
        let got = mlp.probabilities(&f).unwrap();
        let d = max_abs(&got, &f32s(&s["probabilities"]));
        assert!(
            d <= 1e-5,
            "{}: {got:?} vs {:?}",
            s["origin"],
            s["probabilities"]
        );
        n += 1;
    }
    assert_eq!(n, 29);
}

/// The gated decision in Rust equals the Python one (`features.py` `decide`) on every reference
/// skeleton, and clearly labelled skeletons get their class.
#[test]
fn reference_skeletons_get_the_python_decision_and_their_class() {
    let reference = json("models/gesture/reference.json");
    let mlp = GestureMlp::load(repo().join(GESTURE_MODEL)).unwrap();
    for s in reference["skeletons"].as_array().unwrap() {
        let f = features::compute(&keypoints(&s["keypoints"]));
        let p = mlp.probabilities(&f.values).unwrap();
        let (g, _) = classifier::decide(&p, &f.geometry);
        assert_eq!(g.name(), s["decision"].as_str().unwrap(), "{}", s["origin"]);
        if let Some(label) = s["label"].as_str() {
            assert_eq!(g.name(), label, "{}", s["origin"]);
        }
    }
}

#[test]
fn a_missing_model_names_the_file_and_the_contract() {
    let e = MoveNet::load("/nonexistent/movenet.onnx")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/nonexistent/movenet.onnx") && e.contains("[1, 192, 192, 3]"),
        "{e}"
    );
    // The gesture MLP is not MoveNet: the shape check says so and names the file.
    let e = format!(
        "{:#}",
        MoveNet::load(repo().join(GESTURE_MODEL)).unwrap_err()
    );
    assert!(
        e.contains("gesture-mlp.onnx") && e.contains("int32 [1, 192, 192, 3]"),
        "{e}"
    );
}

/// The positive path end to end above MoveNet: real `ready` / `kick_in_*` reference skeletons
/// held for 4 frames through features -> tract MLP -> decision -> the temporal rule give
/// exactly one event of that class; interleaved with `none` frames, none.
#[test]
fn held_reference_gestures_give_one_event_each() {
    use pose_inference::temporal::{TemporalConfig, TemporalFilter};
    use refsense_msgs::Gesture;
    let reference = json("models/gesture/reference.json");
    let pipeline =
        PosePipeline::load(&repo().join(MOVENET_MODEL), &repo().join(GESTURE_MODEL)).unwrap();
    let skeleton = |label: &str| {
        let s = reference["skeletons"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["label"] == label)
            .unwrap();
        keypoints(&s["keypoints"])
    };
    for (label, gesture) in [
        ("ready", Gesture::Ready),
        ("kick_in_left", Gesture::KickInLeft),
        ("kick_in_right", Gesture::KickInRight),
    ] {
        let kp = skeleton(label);
        let mut rule = TemporalFilter::new(TemporalConfig::default());
        let mut events = Vec::new();
        for i in 0..8u64 {
            let c = pipeline.classify(&kp).unwrap();
            assert_eq!(c.gesture, gesture);
            events.extend(rule.push(c.gesture, c.probability, i * 33_000_000).event);
        }
        assert_eq!(events.len(), 1, "{label}");
        assert_eq!((events[0].gesture, events[0].frames), (gesture as u8, 4));
        // Every other frame `none`: never 4 in a row.
        let none = skeleton("none");
        let mut rule = TemporalFilter::new(TemporalConfig::default());
        for i in 0..16u64 {
            let c = pipeline
                .classify(if i % 4 == 3 { &none } else { &kp })
                .unwrap();
            assert!(
                rule.push(c.gesture, c.probability, i * 33_000_000)
                    .event
                    .is_none(),
                "{label}"
            );
        }
    }
}
