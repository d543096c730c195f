//! Per-frame cost on one thread, in one run: crop + YUYV->RGB + letterbox, MoveNet, features,
//! classifier, and the total; plus MoveNet's preparation on the whole letterboxed 640x480 frame
//! vs the paper's referee region, and MoveNet / the total with tract's own kernels instead of
//! refsense's (`kernels`), and MoveNet with the NAO's int16 1x1 convs (`Kernels::RefsenseAll`;
//! where the CPU has FMA, as here, the default leaves them to tract), side by side in the same
//! run. The frame is a real photo (pose2sim, scaled into a 640x480
//! NAO-sized YUYV frame).

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use image::RgbImage;
use pose_inference::features;
use pose_inference::frame::{FrameView, Roi, rgb_to_yuyv};
use pose_inference::kernels::Kernels;
use pose_inference::pipeline::PosePipeline;
use pose_inference::{GESTURE_MODEL, MOVENET_MODEL, load_image};
use refsense_msgs::PixelFormat;

fn repo(rel: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

/// A 640x480 YUYV frame with the pose2sim photo scaled to 135x240 (a distant referee) inside
/// the paper's region (centre quarter of the width, lower half), on a field-green background.
fn nao_frame() -> Vec<u8> {
    let person = load_image(&repo("models/movenet/testdata/pose2sim_cam01_f010.png")).unwrap();
    let person = image::imageops::resize(&person, 135, 240, image::imageops::FilterType::Triangle);
    let mut frame = RgbImage::from_pixel(640, 480, image::Rgb([40, 110, 40]));
    image::imageops::overlay(&mut frame, &person, 252, 240);
    let mut yuyv = Vec::new();
    rgb_to_yuyv(&frame, &mut yuyv);
    yuyv
}

fn bench(c: &mut Criterion) {
    let mut p = PosePipeline::load(&repo(MOVENET_MODEL), &repo(GESTURE_MODEL)).unwrap();
    let mut tract =
        PosePipeline::load_with(&repo(MOVENET_MODEL), &repo(GESTURE_MODEL), Kernels::Tract)
            .unwrap();
    let mut int16 = PosePipeline::load_with(
        &repo(MOVENET_MODEL),
        &repo(GESTURE_MODEL),
        Kernels::RefsenseAll,
    )
    .unwrap();
    eprintln!("refsense kernels for {}", p.movenet.replaced());
    eprintln!("the NAO's kernels for {}", int16.movenet.replaced());
    let data = nao_frame();
    let frame = FrameView::new(PixelFormat::Yuyv, 640, 480, 1280, &data).unwrap();
    let paper = Roi::paper(640, 480);
    let full = Roi::full(640, 480);
    let lb = p.prepare(&frame, paper);
    let kp = p.keypoints(&lb).unwrap();
    let f = features::compute(&kp);
    let mean_score = |roi: Roi, p: &mut PosePipeline| {
        let pose = p.process(&frame, roi).unwrap();
        pose.keypoints.iter().map(|k| k[2]).sum::<f32>() / 17.0
    };
    eprintln!(
        "mean keypoint score: referee region {:.3}, whole letterboxed frame {:.3}",
        mean_score(paper, &mut p),
        mean_score(full, &mut p)
    );

    let mut g = c.benchmark_group("pose_pipeline");
    g.sample_size(30);
    g.bench_function("1_crop_yuyv_letterbox_roi_160x240", |b| {
        b.iter(|| black_box(p.prepare(&frame, black_box(paper))))
    });
    g.bench_function("1b_crop_yuyv_letterbox_full_640x480", |b| {
        b.iter(|| black_box(p.prepare(&frame, black_box(full))))
    });
    p.prepare(&frame, paper);
    g.bench_function("2_movenet", |b| {
        b.iter(|| black_box(p.keypoints(&lb).unwrap()))
    });
    tract.prepare(&frame, paper);
    g.bench_function("2b_movenet_tract_kernels", |b| {
        b.iter(|| black_box(tract.keypoints(&lb).unwrap()))
    });
    int16.prepare(&frame, paper);
    g.bench_function("2c_movenet_int16_1x1_convs", |b| {
        b.iter(|| black_box(int16.keypoints(&lb).unwrap()))
    });
    g.bench_function("3_features", |b| {
        b.iter(|| black_box(features::compute(black_box(&kp))))
    });
    g.bench_function("4_classifier", |b| {
        b.iter(|| black_box(p.mlp.probabilities(black_box(&f.values)).unwrap()))
    });
    g.bench_function("5_total_roi", |b| {
        b.iter(|| black_box(p.process(&frame, black_box(paper)).unwrap()))
    });
    g.bench_function("5b_total_full_frame", |b| {
        b.iter(|| black_box(p.process(&frame, black_box(full)).unwrap()))
    });
    g.bench_function("5c_total_roi_tract_kernels", |b| {
        b.iter(|| black_box(tract.process(&frame, black_box(paper)).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
