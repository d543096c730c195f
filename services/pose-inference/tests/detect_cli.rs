//! `pose-inference detect` on real, corrupt and truncated images.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

fn testdata(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models/movenet/testdata")
        .join(name)
        .display()
        .to_string()
}

fn detect(args: &[&str]) -> (bool, Vec<Value>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pose-inference"))
        .arg("detect")
        .args(args)
        .output()
        .unwrap();
    let lines = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (
        out.status.success(),
        lines,
        String::from_utf8(out.stderr).unwrap(),
    )
}

#[test]
fn corrupt_and_truncated_images_are_named_and_the_rest_still_processed() {
    let dir = tempfile::tempdir().unwrap();
    let good = testdata("pose2sim_cam01_f010.png");
    let bytes = std::fs::read(&good).unwrap();
    let truncated = dir.path().join("truncated.png");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let garbage = dir.path().join("garbage.jpg");
    std::fs::write(&garbage, b"\xff\xd8\xff\xe0 definitely not a jpeg").unwrap();
    let missing = dir.path().join("missing.png");
    let (t, g, m) = (
        truncated.display().to_string(),
        garbage.display().to_string(),
        missing.display().to_string(),
    );
    let (ok, lines, stderr) = detect(&[&t, &good, &g, &m]);
    assert!(!ok, "non-zero exit when an image failed");
    assert_eq!(
        lines.len(),
        1,
        "the good image is still processed: {lines:?}"
    );
    assert_eq!(lines[0]["file"], good.as_str());
    for bad in [&t, &g, &m] {
        assert!(stderr.contains(bad.as_str()), "error names {bad}: {stderr}");
    }
    assert!(stderr.contains("3 of 4 images"), "{stderr}");
}

#[test]
fn detect_prints_keypoints_in_image_pixels() {
    let (ok, lines, stderr) = detect(&[&testdata("pose2sim_cam01_f010.png")]);
    assert!(ok, "{stderr}");
    let l = &lines[0];
    assert_eq!(l["gesture"], "none", "a person standing with arms low");
    let kp = l["keypoints"].as_array().unwrap();
    assert_eq!(kp.len(), 17);
    // Reference (ORT on the letterboxed frame): left hip at normalised (x 0.4312, y 0.3984)
    // -> frame pixels x = (0.4312*192 - 42)/0.3, y = 0.3984*192/0.3.
    let hip = kp[11].as_array().unwrap();
    let (x, y) = (hip[0].as_f64().unwrap(), hip[1].as_f64().unwrap());
    assert!(
        x > 100.0 && x < 180.0 && y > 230.0 && y < 290.0,
        "hip at {x},{y}"
    );
    // A ROI: keypoints still in full-image pixels, the ROI reported. (MoveNet may swap the
    // person's left and right between the two inputs, so compare the hip midpoint.)
    let mid = |kp: &Value| {
        let p = |j: usize, c: usize| kp[j][c].as_f64().unwrap();
        ((p(11, 0) + p(12, 0)) / 2.0, (p(11, 1) + p(12, 1)) / 2.0)
    };
    let (mx, my) = mid(&l["keypoints"]);
    let (ok, lines, _) = detect(&[
        "--roi",
        "40,100,280,400",
        &testdata("pose2sim_cam01_f010.png"),
    ]);
    assert!(ok);
    assert_eq!(
        lines[0]["roi"],
        serde_json::json!([40.0, 100.0, 280.0, 400.0])
    );
    let (rx, ry) = mid(&lines[0]["keypoints"]);
    assert!(
        (rx - mx).abs() < 15.0 && (ry - my).abs() < 15.0,
        "{rx},{ry} vs {mx},{my}"
    );
}

#[test]
fn sequence_mode_adds_the_frame_answer() {
    let f = testdata("pose2sim_cam01_f010.png");
    let (ok, lines, _) = detect(&["--sequence", &f, &f, &f, &f, &f]);
    assert!(ok);
    assert_eq!(lines.len(), 5);
    for l in &lines {
        assert_eq!(l["frame_gesture"], "none");
        assert_eq!(l["gesture"], "none");
    }
    assert_eq!(lines[4]["run_frames"], 5);
}

/// Every real image in the test data: the reference frames (whole and letterboxed) and the
/// kick-in sequence.
fn real_images() -> Vec<String> {
    let mut all = Vec::new();
    for dir in ["", "kick_in_cam02"] {
        for e in std::fs::read_dir(testdata(dir)).unwrap() {
            let path = e.unwrap().path();
            let ext = path.extension().and_then(|e| e.to_str());
            if matches!(ext, Some("png" | "jpg")) {
                all.push(path.display().to_string());
            }
        }
    }
    all.sort();
    all
}

/// `pose-inference detect` with the 1x1 convs' kernels chosen by `REFSENSE_POINTWISE`.
fn detect_with(pointwise: &str, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pose-inference"))
        .env("REFSENSE_POINTWISE", pointwise)
        .arg("detect")
        .args(args)
        .output()
        .unwrap()
}

fn json_lines(out: &std::process::Output) -> Vec<Value> {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// A keypoint's distance between two answers, in pixels of MoveNet's 192x192 input (the image
/// pixels over the region's scale into it).
fn keypoint_px(a: &Value, b: &Value, k: usize) -> f64 {
    let roi = a["roi"].as_array().unwrap();
    let side = roi[2].as_f64().unwrap().max(roi[3].as_f64().unwrap());
    let xy = |v: &Value, i: usize| v["keypoints"][k][i].as_f64().unwrap();
    (xy(a, 0) - xy(b, 0)).hypot(xy(a, 1) - xy(b, 1)) * 192.0 / side
}

#[test]
fn int16_one_by_one_convs_give_tracts_gestures_on_every_real_frame() {
    // The NAO's path (refsense's 16-bit 1x1 convs) against tract's f32 kernels, on every real
    // image there is: the same gesture and region for each, keypoints within issue #15's mean
    // of 1 px at 192x192, and the same answers of the temporal rule over the kick-in sequence.
    let images = real_images();
    assert!(images.len() >= 25, "{images:?}");
    let args: Vec<&str> = images.iter().map(String::as_str).collect();
    let ours = json_lines(&detect_with("refsense", &args));
    let tracts = json_lines(&detect_with("tract", &args));
    assert_eq!(ours.len(), images.len());
    let (mut sum, mut n) = (0.0f64, 0usize);
    // the joints the classifier uses: score >= 0.25 (features::SCORE_MIN) in tract's answer
    let (mut used_sum, mut used_n, mut used_worst) = (0.0f64, 0usize, 0.0f64);
    for (a, b) in ours.iter().zip(&tracts) {
        assert_eq!(a["file"], b["file"]);
        assert_eq!(a["gesture"], b["gesture"], "{}", a["file"]);
        assert_eq!(a["roi"], b["roi"], "{}", a["file"]);
        let p = (a["probability"].as_f64().unwrap() - b["probability"].as_f64().unwrap()).abs();
        assert!(p < 0.05, "{}: probability {p}", a["file"]);
        for k in 0..17 {
            let d = keypoint_px(a, b, k);
            sum += d;
            n += 1;
            if b["keypoints"][k][2].as_f64().unwrap() >= 0.25 {
                used_sum += d;
                used_n += 1;
                used_worst = used_worst.max(d);
            }
        }
    }
    let mean = sum / n as f64;
    eprintln!(
        "{} real images: keypoints {mean:.3} px apart on average; the {used_n} joints the \
         classifier uses {:.3} px, {used_worst:.3} px at most",
        images.len(),
        used_sum / used_n as f64
    );
    assert!(mean <= 1.0, "mean keypoint difference {mean:.3} px");
    // a near-tie can move one of them by a fraction of a heatmap cell (4 px), never the gesture
    let used_mean = used_sum / used_n as f64;
    assert!(
        used_mean <= 0.25,
        "the used joints moved {used_mean:.3} px on average"
    );

    let mut seq: Vec<&str> = args
        .iter()
        .copied()
        .filter(|a| a.contains("kick_in"))
        .collect();
    seq.insert(0, "--sequence");
    let gestures = |out: &std::process::Output| -> Vec<Value> {
        json_lines(out)
            .iter()
            .map(|l| serde_json::json!([l["gesture"], l["frame_gesture"]]))
            .collect()
    };
    assert_eq!(
        gestures(&detect_with("refsense", &seq)),
        gestures(&detect_with("tract", &seq))
    );
}

#[test]
fn the_depthwise_override_runs_the_portable_build_or_refuses_an_unknown_value() {
    let img = testdata("pose2sim_cam01_f010_lb192.png");
    let detect_on = |depthwise: &str, image: &str| {
        Command::new(env!("CARGO_BIN_EXE_pose-inference"))
            .env("REFSENSE_DEPTHWISE", depthwise)
            .args(["detect", image])
            .output()
            .unwrap()
    };
    let with = |depthwise: &str| detect_on(depthwise, &img);
    // the NAO's SSE build gives the same answer as this machine's
    let (auto, portable) = (json_lines(&with("auto")), json_lines(&with("portable")));
    assert_eq!(auto.len(), 1);
    assert_eq!(auto[0]["gesture"], portable[0]["gesture"]);
    let values = |l: &Value| -> Vec<f64> {
        let kps = l["keypoints"].as_array().unwrap();
        kps.iter()
            .flat_map(|k| k.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
            .collect()
    };
    let (a, b) = (values(&auto[0]), values(&portable[0]));
    assert_eq!(a.len(), 17 * 3);
    // FMA against separate multiply and add: the last bits of f32, nothing more
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.01, "keypoints {worst} apart");
    let bad = with("avx");
    assert!(!bad.status.success());
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(
        stderr.contains("REFSENSE_DEPTHWISE=\"avx\"") && stderr.contains("auto or portable"),
        "{stderr}"
    );
    // refused when the model loads, before any frame: also with no image to run on
    let none = detect_on("avx", "/nonexistent/refsense-frame.png");
    assert!(!none.status.success());
    let stderr = String::from_utf8_lossy(&none.stderr);
    assert!(stderr.contains("REFSENSE_DEPTHWISE=\"avx\""), "{stderr}");
}

#[test]
fn the_1x1_conv_override_refuses_an_unknown_value() {
    let bad = detect_with("fast", &[&testdata("pose2sim_cam01_f010_lb192.png")]);
    assert!(!bad.status.success());
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(
        stderr.contains("REFSENSE_POINTWISE=\"fast\"")
            && stderr.contains("auto, refsense or tract"),
        "{stderr}"
    );
}
