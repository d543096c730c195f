//! Pixel and geometry transforms, features on hand-made skeletons, the temporal rule.

use image::RgbImage;
use pose_inference::classifier::{self, CLASSES};
use pose_inference::features::{self, Keypoints};
use pose_inference::frame::{
    FrameView, INPUT_BYTES, INPUT_SIDE, Letterbox, RegionSpec, Roi, RoiProvider, rgb_to_yuv,
    rgb_to_yuyv, yuv_to_rgb,
};
use pose_inference::temporal::{TemporalConfig, TemporalFilter};
use refsense_msgs::{Gesture, PixelFormat};

#[test]
fn yuv_round_trip_is_within_rounding() {
    let mut worst = 0;
    for r in (0..=255u8).step_by(15) {
        for g in (0..=255u8).step_by(15) {
            for b in (0..=255u8).step_by(15) {
                let [y, u, v] = rgb_to_yuv(r, g, b);
                let back = yuv_to_rgb(y, u, v);
                for (p, q) in [r, g, b].iter().zip(back) {
                    worst = worst.max((i16::from(*p) - i16::from(q)).abs());
                }
            }
        }
    }
    assert!(worst <= 2, "worst channel error {worst}");
    // Known values (BT.601 full range): grey stays grey, pure red.
    assert_eq!(yuv_to_rgb(128, 128, 128), [128, 128, 128]);
    assert_eq!(rgb_to_yuv(255, 0, 0), [76, 85, 255]);
}

fn test_image(w: u32, h: u32) -> RgbImage {
    // Colour constant over pixel pairs, so YUYV's shared chroma loses nothing.
    RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([
            (x / 2 * 7 % 256) as u8,
            (y * 5 % 256) as u8,
            ((x / 2 + y) * 3 % 256) as u8,
        ])
    })
}

#[test]
fn yuyv_crop_equals_the_rgb_crop() {
    let img = test_image(64, 48);
    let mut yuyv = Vec::new();
    rgb_to_yuyv(&img, &mut yuyv);
    let yv = FrameView::new(PixelFormat::Yuyv, 64, 48, 128, &yuyv).unwrap();
    let rv = FrameView::rgb(&img);
    // An odd x start: the pixel takes its pair's chroma.
    let roi = Roi {
        x: 13,
        y: 7,
        width: 21,
        height: 30,
    };
    let (mut a, mut b) = (RgbImage::new(1, 1), RgbImage::new(1, 1));
    yv.crop_rgb(roi, &mut a);
    rv.crop_rgb(roi, &mut b);
    assert_eq!(a.dimensions(), (21, 30));
    let worst = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(p, q)| (i16::from(*p) - i16::from(*q)).abs())
        .max()
        .unwrap();
    assert!(worst <= 2, "{worst}");
    assert_eq!(b.get_pixel(0, 0), img.get_pixel(13, 7));
}

#[test]
fn bad_frame_geometry_is_rejected() {
    let data = vec![0u8; 100];
    assert!(
        FrameView::new(PixelFormat::Yuyv, 5, 2, 10, &data).is_err(),
        "odd YUYV width"
    );
    assert!(
        FrameView::new(PixelFormat::Rgb24, 10, 10, 30, &data).is_err(),
        "too short"
    );
    assert!(
        FrameView::new(PixelFormat::Rgb24, 10, 1, 20, &data).is_err(),
        "stride < row"
    );
    assert!(FrameView::new(PixelFormat::Rgb24, 10, 3, 30, &data).is_ok());
}

#[test]
fn letterbox_maps_keypoints_back_to_frame_pixels() {
    for roi in [
        Roi {
            x: 240,
            y: 240,
            width: 160,
            height: 240,
        },
        Roi::full(640, 480),
        Roi::full(360, 640),
        Roi {
            x: 17,
            y: 3,
            width: 333,
            height: 101,
        },
    ] {
        let lb = Letterbox::new(roi);
        assert!(lb.resized_w as usize <= INPUT_SIDE && lb.resized_h as usize <= INPUT_SIDE);
        assert!(lb.resized_w as usize == INPUT_SIDE || lb.resized_h as usize == INPUT_SIDE);
        for (x, y) in [
            (roi.x as f32, roi.y as f32),
            (roi.x as f32 + 10.5, roi.y as f32 + 77.25),
        ] {
            let (xn, yn) = lb.to_input(x, y);
            let (xb, yb) = lb.to_frame(xn, yn);
            assert!(
                (xb - x).abs() < 1e-3 && (yb - y).abs() < 1e-3,
                "{roi:?}: {x},{y} -> {xb},{yb}"
            );
        }
        // The region's corners land on the letterboxed image's corners.
        let (x0, y0) = lb.to_input(roi.x as f32, roi.y as f32);
        assert!(
            (x0 * 192.0 - lb.pad_x as f32).abs() < 1e-3
                && (y0 * 192.0 - lb.pad_y as f32).abs() < 1e-3
        );
    }
    // 640x480 -> s = 0.3, 192x144, pad_y = 24 (the whole-frame comparison of the benchmark).
    let lb = Letterbox::new(Roi::full(640, 480));
    assert_eq!(
        (lb.resized_w, lb.resized_h, lb.pad_x, lb.pad_y),
        (192, 144, 0, 24)
    );
}

#[test]
fn a_marked_pixel_lands_where_the_letterbox_says() {
    // A white 8x8 square on black at frame (300, 330) inside the paper ROI of a 640x480 frame.
    let mut img = RgbImage::new(640, 480);
    for y in 330..338 {
        for x in 300..308 {
            img.put_pixel(x, y, image::Rgb([255, 255, 255]));
        }
    }
    let roi = RegionSpec::Paper.roi(640, 480, 0);
    assert_eq!(
        roi,
        Roi {
            x: 240,
            y: 240,
            width: 160,
            height: 240
        }
    );
    let mut crop = RgbImage::new(1, 1);
    FrameView::rgb(&img).crop_rgb(roi, &mut crop);
    let lb = Letterbox::new(roi);
    let mut input = [0u8; INPUT_BYTES];
    lb.apply(&crop, &mut input);
    // Brightness-weighted centre of the square in the input, mapped back.
    let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
    for y in 0..INPUT_SIDE {
        for x in 0..INPUT_SIDE {
            let v = f64::from(input[(y * INPUT_SIDE + x) * 3]);
            sx += v * (x as f64 + 0.5);
            sy += v * (y as f64 + 0.5);
            sw += v;
        }
    }
    let (xf, yf) = lb.to_frame((sx / sw / 192.0) as f32, (sy / sw / 192.0) as f32);
    assert!(
        (xf - 304.0).abs() < 1.0 && (yf - 334.0).abs() < 1.0,
        "{xf}, {yf}"
    );
}

/// The letterbox's own triangle resize gives `image`'s `resize(.., FilterType::Triangle)` byte
/// for byte, pasted where the letterbox says: down- and upscaling, odd sizes, a 1-pixel side.
#[test]
fn letterbox_resize_is_image_crates_triangle_filter_byte_for_byte() {
    let photo = pose_inference::load_image(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../models/movenet/testdata/pose2sim_cam01_f010.png"),
    )
    .unwrap();
    let sizes = [
        (160, 240),
        (640, 480),
        (97, 301),
        (192, 192),
        (50, 70),
        (1, 33),
        (250, 3),
    ];
    let crops = sizes.iter().map(|&(w, h)| test_image(w, h)).chain([
        photo.clone(),
        image::imageops::crop_imm(&photo, 13, 7, 151, 229).to_image(),
    ]);
    for crop in crops {
        let (w, h) = crop.dimensions();
        let lb = Letterbox::new(Roi {
            x: 0,
            y: 0,
            width: w,
            height: h,
        });
        let mut got = [0u8; INPUT_BYTES];
        lb.apply(&crop, &mut got);
        let resized = image::imageops::resize(
            &crop,
            lb.resized_w,
            lb.resized_h,
            image::imageops::FilterType::Triangle,
        );
        let mut want = RgbImage::new(INPUT_SIDE as u32, INPUT_SIDE as u32);
        image::imageops::overlay(
            &mut want,
            &resized,
            i64::from(lb.pad_x),
            i64::from(lb.pad_y),
        );
        let differing = got
            .iter()
            .zip(want.as_raw())
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(differing, 0, "{w}x{h}: {differing} bytes differ");
    }
}

#[test]
fn roi_parsing_and_clamping() {
    assert_eq!(
        Roi::parse("1,2,3,4").unwrap(),
        Roi {
            x: 1,
            y: 2,
            width: 3,
            height: 4
        }
    );
    assert!(Roi::parse("1,2,3").is_err());
    assert!(Roi::parse("1,2,0,4").is_err());
    assert!(Roi::parse("a,2,3,4").is_err());
    let r = Roi {
        x: 600,
        y: 400,
        width: 100,
        height: 100,
    };
    assert_eq!(
        r.clamp(640, 480),
        Some(Roi {
            x: 600,
            y: 400,
            width: 40,
            height: 80
        })
    );
    assert_eq!(
        Roi {
            x: 700,
            y: 0,
            width: 10,
            height: 10
        }
        .clamp(640, 480),
        None
    );
    let mut outside = RegionSpec::Fixed(Roi {
        x: 700,
        y: 0,
        width: 10,
        height: 10,
    });
    assert_eq!(outside.roi(640, 480, 0), Roi::full(640, 480));
    assert_eq!("full".parse::<RegionSpec>().unwrap(), RegionSpec::Full);
}

/// A frontal skeleton (person facing the camera, so their left is image-right), in pixels.
fn skeleton(lwri: [f32; 2], rwri: [f32; 2], lelb: [f32; 2], relb: [f32; 2]) -> Keypoints {
    let mut kp = [[0.0f32, 0.0, 0.0]; 17];
    let mut set = |j: usize, p: [f32; 2]| kp[j] = [p[0], p[1], 0.9];
    set(0, [100.0, 40.0]); // nose
    set(1, [104.0, 36.0]);
    set(2, [96.0, 36.0]);
    set(5, [120.0, 60.0]); // left shoulder (image right)
    set(6, [80.0, 60.0]);
    set(7, lelb);
    set(8, relb);
    set(9, lwri);
    set(10, rwri);
    set(11, [112.0, 120.0]); // hips: torso length 60
    set(12, [88.0, 120.0]);
    kp
}

#[test]
fn angles_on_hand_made_skeletons() {
    // Arms straight down: upper arm along the torso (angle 0), forearm straight (angle +-1).
    let down = skeleton([120.0, 140.0], [80.0, 140.0], [120.0, 100.0], [80.0, 100.0]);
    let f = features::compute(&down).values;
    // hip-shoulder-elbow: hip at (112,120), elbow at (120,100) from shoulder (120,60).
    let expect = ((40.0f64).atan2(0.0) - (60.0f64).atan2(-8.0)) / std::f64::consts::PI;
    assert!(
        (f64::from(f[0]) - expect).abs() < 1e-6,
        "{} vs {expect}",
        f[0]
    );
    assert!(
        (f[2].abs() - 1.0).abs() < 1e-6,
        "straight arm is +-pi: {}",
        f[2]
    );
    // Left arm horizontal, pointing to image right: shoulder-elbow-wrist straight, elbow
    // at shoulder height, wrist 1 torso length to the right.
    let side = skeleton([180.0, 60.0], [80.0, 140.0], [150.0, 60.0], [80.0, 100.0]);
    let f = features::compute(&side).values;
    let up_from_hip = ((0.0f64).atan2(30.0) - (60.0f64).atan2(-8.0)) / std::f64::consts::PI;
    assert!((f64::from(f[0]) - up_from_hip).abs() < 1e-6);
    assert!((f[2].abs() - 1.0).abs() < 1e-6);
    assert!(f[4].abs() < 1e-6 && (f[8] - 1.0).abs() < 1e-6 && f[10].abs() < 1e-6);
    // Both hands above the head: wrists 1 torso length above the nose.
    let ready = skeleton([125.0, -20.0], [75.0, -20.0], [125.0, 20.0], [75.0, 20.0]);
    let fr = features::compute(&ready);
    assert!((fr.values[6] - 1.0).abs() < 1e-6 && (fr.values[7] - 1.0).abs() < 1e-6);
    assert!(fr.ready_evidence());
    // A missing joint is not a zero angle: the feature is 0 and its presence flag says why.
    let mut no_elbow = ready;
    no_elbow[7][2] = 0.1;
    let f = features::compute(&no_elbow).values;
    assert_eq!((f[0], f[2], f[10], f[14]), (0.0, 0.0, 0.0, 0.0));
    assert_eq!(f[15], 1.0);
    // Translation and scale invariance.
    let moved: Keypoints = ready.map(|[x, y, s]| [3.0 * x + 50.0, 3.0 * y - 7.0, s]);
    let (a, b) = (
        features::compute(&ready).values,
        features::compute(&moved).values,
    );
    assert!(a.iter().zip(&b).all(|(p, q)| (p - q).abs() < 1e-5));
}

#[test]
fn ready_needs_wrists_head_and_scale() {
    let ready = skeleton([125.0, -20.0], [75.0, -20.0], [125.0, 20.0], [75.0, 20.0]);
    // The geometry decides `ready`, whatever the MLP says.
    for p in [[0.99, 0.0, 0.0, 0.01], [0.0, 0.0, 0.0, 1.0]] {
        assert_eq!(
            classifier::decide(&p, &features::compute(&ready).geometry).0,
            Gesture::Ready
        );
    }
    for drop in [[9].as_slice(), &[10], &[0, 1, 2], &[5, 6]] {
        let mut kp = ready;
        for &j in drop {
            kp[j][2] = 0.0;
        }
        let f = features::compute(&kp);
        assert!(!f.ready_evidence(), "without {drop:?}");
        assert_ne!(
            classifier::decide(&[0.99, 0.0, 0.0, 0.01], &f.geometry).0,
            Gesture::Ready
        );
    }
    // Hands at head height: never `ready`, even at p_ready 1; then the best of the other three
    // (no kick-in geometry here, so `none`).
    let head = skeleton([125.0, 40.0], [75.0, 40.0], [135.0, 45.0], [65.0, 45.0]);
    assert_eq!(
        classifier::decide(&[1.0, 0.0, 0.0, 0.0], &features::compute(&head).geometry),
        (Gesture::None, 0.0)
    );
    assert_eq!(CLASSES[3], Gesture::None);
    assert_eq!(
        classifier::in_code_order(&[0.1, 0.2, 0.3, 0.4]),
        [0.4, 0.1, 0.2, 0.3]
    );
}

#[test]
fn kick_in_geometry_decides_outside_the_band_and_the_mlp_inside() {
    // Left arm (image right) horizontal outward, 1 L; right arm straight down: kick_in_right
    // whatever the MLP says.
    let kick = skeleton([180.0, 60.0], [80.0, 120.0], [150.0, 60.0], [80.0, 90.0]);
    let g = features::compute(&kick).geometry;
    for p in [[0.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 0.0]] {
        assert_eq!(classifier::decide(&p, &g).0, Gesture::KickInRight);
    }
    // The same arm pointing inward (across the body to image left): never a kick-in.
    let inward = skeleton([60.0, 60.0], [80.0, 120.0], [90.0, 60.0], [80.0, 90.0]);
    let g = features::compute(&inward).geometry;
    assert_eq!(
        classifier::decide(&[0.0, 1.0, 0.0, 0.0], &g).0,
        Gesture::None
    );
    // Wrist 0.5 L above its shoulder (inside the band 0.35..0.55): the MLP decides.
    let band = skeleton([176.0, 30.0], [80.0, 120.0], [150.0, 50.0], [80.0, 90.0]);
    let g = features::compute(&band).geometry;
    assert_eq!(
        classifier::decide(&[0.0, 0.0, 0.9, 0.1], &g).0,
        Gesture::KickInRight
    );
    assert_eq!(
        classifier::decide(&[0.0, 0.0, 0.1, 0.9], &g).0,
        Gesture::None
    );
    // Both arms diagonal down (symmetric, both wrists 0.45 L below the shoulders, in the band
    // of both conditions): never a kick-in, even if the MLP says so.
    let diag = skeleton([160.0, 87.0], [40.0, 87.0], [140.0, 73.0], [60.0, 73.0]);
    let g = features::compute(&diag).geometry;
    for p in [[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]] {
        assert_eq!(classifier::decide(&p, &g).0, Gesture::None);
    }
}

use refsense_msgs::NS_PER_MS;

#[test]
fn four_consecutive_frames_make_one_event() {
    let mut rule = TemporalFilter::new(TemporalConfig::default());
    let t = |i: u64| 1_000 * NS_PER_MS + i * 33 * NS_PER_MS;
    for i in 0..3 {
        let s = rule.push(Gesture::Ready, 0.99, t(i));
        assert_eq!((s.gesture, s.event), (Gesture::None, None), "frame {i}");
    }
    let s = rule.push(Gesture::Ready, 0.97, t(3));
    let e = s.event.expect("event on the 4th frame");
    assert_eq!(s.gesture, Gesture::Ready);
    assert_eq!(
        (e.gesture, e.frames, e.first_frame_ns, e.last_frame_ns),
        (Gesture::Ready as u8, 4, t(0), t(3))
    );
    assert!((e.probability - 0.985).abs() < 1e-6);
    // Held on: confirmed, but no second event for the same run.
    let s = rule.push(Gesture::Ready, 0.99, t(4));
    assert_eq!(
        (s.gesture, s.event, s.run_frames),
        (Gesture::Ready, None, 5)
    );
}

#[test]
fn an_interrupted_run_starts_again() {
    let mut rule = TemporalFilter::new(TemporalConfig {
        min_frames: 4,
        max_gap_ns: 100 * NS_PER_MS,
    });
    let seq = [
        Gesture::KickInLeft,
        Gesture::KickInLeft,
        Gesture::KickInLeft,
        Gesture::None,
    ];
    for (i, g) in seq.into_iter().enumerate() {
        assert!(rule.push(g, 0.9, i as u64 * 33 * NS_PER_MS).event.is_none());
    }
    // `none` never confirms.
    for i in 4..20 {
        let s = rule.push(Gesture::None, 0.9, i * 33 * NS_PER_MS);
        assert!(s.event.is_none() && s.gesture == Gesture::None);
    }
    // A gap longer than max_gap restarts the count.
    for i in 0..3 {
        assert!(
            rule.push(
                Gesture::KickInRight,
                0.9,
                1_000 * NS_PER_MS + i * 33 * NS_PER_MS
            )
            .event
            .is_none()
        );
    }
    assert!(
        rule.push(Gesture::KickInRight, 0.9, 1_500 * NS_PER_MS)
            .event
            .is_none()
    );
    for i in 1..3 {
        assert!(
            rule.push(
                Gesture::KickInRight,
                0.9,
                1_500 * NS_PER_MS + i * 33 * NS_PER_MS
            )
            .event
            .is_none()
        );
    }
    assert!(
        rule.push(Gesture::KickInRight, 0.9, 1_600 * NS_PER_MS)
            .event
            .is_some()
    );
    // Configurable length; reset forgets.
    let mut two = TemporalFilter::new(TemporalConfig {
        min_frames: 2,
        max_gap_ns: 100 * NS_PER_MS,
    });
    two.push(Gesture::Ready, 1.0, 0);
    two.reset();
    assert!(
        two.push(Gesture::Ready, 1.0, 10 * NS_PER_MS)
            .event
            .is_none()
    );
    assert!(
        two.push(Gesture::Ready, 1.0, 20 * NS_PER_MS)
            .event
            .is_some()
    );
}
