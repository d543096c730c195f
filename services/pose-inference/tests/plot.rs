//! `pose-inference plot` and the progress bar: the picture of a real frame carries the
//! skeleton and the region, bad input gives a clear error, and piped `detect` output carries no
//! progress bytes.

use std::path::Path;
use std::process::Command;

use pose_inference::plot::{ROI_RGB, SKELETON_RGB};
use refsense_plot::testing::{assert_json_lines_without_progress, assert_plot_refuses};

const EXE: &str = env!("CARGO_BIN_EXE_pose-inference");

fn testdata(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models/movenet/testdata")
        .join(name)
        .display()
        .to_string()
}

fn count(img: &image::RgbImage, c: plotters::style::RGBColor) -> usize {
    img.pixels().filter(|p| p.0 == [c.0, c.1, c.2]).count()
}

#[test]
fn plot_of_the_astronaut_draws_skeleton_and_region_at_the_frame_size() {
    let dir = tempfile::tempdir().unwrap();
    let input = testdata("astronaut.png");
    let png = dir.path().join("astronaut-pose.png");
    let out = Command::new(EXE)
        .args(["plot", &input, "--roi", "40,40,440,472", "-o"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let original = image::open(&input).unwrap().to_rgb8();
    let picture = image::open(&png).unwrap().to_rgb8();
    assert_eq!(picture.dimensions(), original.dimensions());
    let (bones, region) = (count(&picture, SKELETON_RGB), count(&picture, ROI_RGB));
    assert!(
        bones > 500 && count(&original, SKELETON_RGB) < 10,
        "skeleton pixels: {bones}"
    );
    // The region's outline: its left edge at x = 40 is in the region colour.
    assert!(region > 1000, "region pixels: {region}");
    assert_eq!(
        picture.get_pixel(40, 300).0,
        [ROI_RGB.0, ROI_RGB.1, ROI_RGB.2]
    );
    // The skeleton lies where detect put the joints: the nose's pixel is a joint dot.
    let detect = Command::new(EXE)
        .args(["detect", "--roi", "40,40,440,472", &input])
        .output()
        .unwrap();
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8(detect.stdout).unwrap().trim()).unwrap();
    let nose = &v["keypoints"][0];
    let (x, y) = (nose[0].as_f64().unwrap(), nose[1].as_f64().unwrap());
    assert!(nose[2].as_f64().unwrap() >= 0.25);
    assert_eq!(
        picture.get_pixel(x.round() as u32, y.round() as u32).0,
        [SKELETON_RGB.0, SKELETON_RGB.1, SKELETON_RGB.2]
    );
}

#[test]
fn plot_of_a_missing_or_broken_image_names_it_and_exits_non_zero() {
    let dir = tempfile::tempdir().unwrap();
    let garbage = dir.path().join("garbage.png");
    std::fs::write(&garbage, b"\x89PNG not really").unwrap();
    let missing = dir.path().join("missing.png");
    for file in [&garbage, &missing] {
        assert_plot_refuses(EXE, file, "");
    }
}

#[test]
fn piped_detect_prints_json_lines_only_and_no_progress_bar() {
    let files = [
        testdata("pose2sim_cam01_f010.png"),
        testdata("pose2sim_cam01_f050.png"),
        testdata("pose2sim_cam01_f090.png"),
    ];
    let out = Command::new(EXE)
        .arg("detect")
        .args(&files)
        .output()
        .unwrap();
    assert_json_lines_without_progress(&out, &files, "images");
}
