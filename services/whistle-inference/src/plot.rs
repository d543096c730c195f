//! `plot`: a picture of what the detector heard in one WAV file: the spectrogram of one channel
//! (the live feature code, through [`offline::detect_file_observed`], so it is exactly what the
//! model saw), the whistle probability per frame with the threshold, and the detected events.

use std::path::Path;

use anyhow::bail;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use refsense_dsp::{DB_RANGE, DEFAULT_HOP, MODEL_SAMPLE_RATE_HZ, WINDOW};
use refsense_plot::{FAMILY, draw_err, register_font};

use crate::Detector;
use crate::detector::BIN_HZ;
use crate::offline::{self, FileReport};

/// Shading of a detected event in the probability panel (drawn at [`EVENT_ALPHA`] over white).
pub const EVENT_RGB: RGBColor = RGBColor(255, 140, 0);
pub const EVENT_ALPHA: f64 = 0.35;
/// The fused probability line.
pub const PROBABILITY_RGB: RGBColor = RGBColor(31, 90, 200);
const CHANNEL_RGB: RGBColor = RGBColor(150, 160, 175);
const THRESHOLD_RGB: RGBColor = RGBColor(210, 30, 30);
const COLORBAR_W: u32 = 90;
/// Top of the probability axis: the band above 1 holds the event labels.
const P_TOP: f64 = 1.28;

#[derive(Debug, Clone)]
pub struct Options {
    /// Channel whose spectrogram is drawn (default 0).
    pub channel: usize,
    pub width: u32,
    pub height: u32,
    /// Top of the spectrogram's frequency axis.
    pub max_hz: f32,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            channel: 0,
            width: 1400,
            height: 800,
            max_hz: 8000.0,
        }
    }
}

/// What one file gave, frame by frame.
#[derive(Debug, Clone)]
pub struct Trace {
    pub report: FileReport,
    pub channels: usize,
    /// dBFS of bins `0..bins` of the drawn channel, frame after frame.
    pub db: Vec<f32>,
    pub bins: usize,
    /// Fused probability (mean over the healthy channels) per frame.
    pub fused: Vec<f32>,
    /// The drawn channel's own model probability per frame.
    pub channel: Vec<f32>,
}

impl Trace {
    pub fn frames(&self) -> usize {
        self.fused.len()
    }

    /// Seconds from the file start to the end of the last frame.
    pub fn duration_s(&self) -> f64 {
        let n = self.frames().max(1) - 1;
        (n * DEFAULT_HOP + WINDOW) as f64 / f64::from(MODEL_SAMPLE_RATE_HZ)
    }
}

/// Time of the centre of frame `k`: where its probability is drawn.
fn frame_centre_s(k: usize) -> f64 {
    (k * DEFAULT_HOP + WINDOW / 2) as f64 / f64::from(MODEL_SAMPLE_RATE_HZ)
}

/// Runs the detector over `file` as `detect` does, keeping what the picture needs.
pub fn trace_file(det: &mut Detector, file: &Path, opts: &Options) -> anyhow::Result<Trace> {
    let nyquist_hz = MODEL_SAMPLE_RATE_HZ as f32 / 2.0;
    if !(opts.max_hz >= 500.0 && opts.max_hz <= nyquist_hz) {
        bail!(
            "--max-hz {} outside 500 to {nyquist_hz} Hz (the features' range)",
            opts.max_hz
        );
    }
    let bins = ((opts.max_hz / BIN_HZ).ceil() as usize + 1).min(refsense_dsp::BINS);
    let (mut db, mut fused, mut channel) = (Vec::new(), Vec::new(), Vec::new());
    let mut channels = 0;
    let mut missing_channel = false;
    let report = offline::detect_file_observed(det, file, false, &mut |f, step, probs| {
        channels = f.features.len();
        let Some(features) = f.features.get(opts.channel) else {
            missing_channel = true;
            return;
        };
        // Undo the frame-max normalisation: absolute dBFS, so loudness reads across frames.
        let max_db = f.stats[opts.channel].max_db;
        db.extend(
            features[..bins]
                .iter()
                .map(|v| v * DB_RANGE + max_db - DB_RANGE),
        );
        fused.push(step.fused.probability);
        channel.push(probs.get(opts.channel).copied().unwrap_or(0.0));
    })?;
    if missing_channel {
        bail!(
            "{}: --channel {} but the file has {channels} channel(s) (0 to {})",
            file.display(),
            opts.channel,
            channels.saturating_sub(1)
        );
    }
    if fused.is_empty() {
        bail!(
            "{}: shorter than one STFT window ({WINDOW} samples at 48 kHz): nothing to plot",
            file.display()
        );
    }
    Ok(Trace {
        report,
        channels,
        db,
        bins,
        fused,
        channel,
    })
}

/// Pixel geometry of a rendered picture (tests check the pixels under an event).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    pub width: u32,
    pub height: u32,
    /// Plot areas `(x0, y0, x1, y1)` in pixels.
    pub spectrogram: (i32, i32, i32, i32),
    pub probability: (i32, i32, i32, i32),
    pub duration_s: f64,
}

impl Layout {
    /// Pixel column of time `t_s` in both panels.
    pub fn x_of(&self, t_s: f64) -> i32 {
        let (x0, _, x1, _) = self.probability;
        x0 + ((t_s / self.duration_s).clamp(0.0, 1.0) * f64::from(x1 - x0 - 1)).round() as i32
    }

    /// Pixel row of probability `p` in the probability panel.
    pub fn y_of_probability(&self, p: f64) -> i32 {
        let (_, y0, _, y1) = self.probability;
        y1 - 1 - ((p.clamp(0.0, 1.0)) * f64::from(y1 - y0 - 1)).round() as i32
    }
}

/// Draws `trace` into an RGB8 buffer of `opts.width` x `opts.height`.
pub fn render(
    trace: &Trace,
    config: &crate::Config,
    model: &str,
    opts: &Options,
) -> anyhow::Result<(Vec<u8>, Layout)> {
    register_font();
    let (w, h) = (opts.width, opts.height);
    if w < 400 || h < 300 {
        bail!("picture {w}x{h} too small: at least 400x300");
    }
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let layout = {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let layout = draw(&root, trace, config, model, opts)?;
        root.present().map_err(draw_err)?;
        layout
    };
    Ok((buf, layout))
}

fn draw(
    canvas: &DrawingArea<BitMapBackend<'_>, Shift>,
    trace: &Trace,
    config: &crate::Config,
    model: &str,
    opts: &Options,
) -> anyhow::Result<Layout> {
    let (w, h) = (opts.width, opts.height);
    let dur = trace.duration_s();
    let r = &trace.report;
    let file_name = Path::new(&r.file)
        .file_name()
        .map_or(r.file.clone(), |n| n.to_string_lossy().into_owned());
    let title = format!(
        "{file_name}: {} channel(s), {dur:.2} s, {} whistle(s), max p {:.2}",
        trace.channels,
        r.events.len(),
        r.max_probability
    );
    // `canvas` is the whole picture in backend pixels (what `get_pixel_range` and
    // `backend_coord` return); `root` is the part below the title.
    let root = canvas
        .titled(&title, (FAMILY, 22).into_font())
        .map_err(draw_err)?;
    let (top, bottom) = root.split_vertically((h as f64 * 0.56) as u32);
    let label = (FAMILY, 15).into_font();

    // Spectrogram: axes by plotters, the pixels themselves computed per pixel column/row.
    let mut spec = ChartBuilder::on(&top)
        .margin(8)
        .margin_right(8 + COLORBAR_W)
        .x_label_area_size(34)
        .y_label_area_size(70)
        .caption(
            format!(
                "spectrogram of channel {} (live feature frames: 1024-sample Hann, hop 512, dBFS)",
                opts.channel
            ),
            (FAMILY, 16).into_font(),
        )
        .build_cartesian_2d(0f64..dur, 0f64..f64::from(opts.max_hz))
        .map_err(draw_err)?;
    spec.configure_mesh()
        .disable_mesh()
        .x_desc("time (s)")
        .y_desc("frequency (Hz)")
        .x_label_formatter(&|t| format!("{t:.1}"))
        .y_label_formatter(&|f| format!("{f:.0}"))
        .label_style(label.clone())
        .axis_desc_style(label.clone())
        .draw()
        .map_err(draw_err)?;
    let (xr, yr) = spec.plotting_area().get_pixel_range();
    let (sx0, sx1, sy0, sy1) = (xr.start, xr.end, yr.start, yr.end);
    let db_max = trace.db.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let db_min = db_max - DB_RANGE;
    let frames = trace.frames();
    let hop_s = DEFAULT_HOP as f64 / f64::from(MODEL_SAMPLE_RATE_HZ);
    let half_window_s = WINDOW as f64 / 2.0 / f64::from(MODEL_SAMPLE_RATE_HZ);
    for px in sx0..sx1 {
        let t = (f64::from(px - sx0) + 0.5) / f64::from(sx1 - sx0) * dur;
        let k = (((t - half_window_s) / hop_s).round().max(0.0) as usize).min(frames - 1);
        let row = &trace.db[k * trace.bins..(k + 1) * trace.bins];
        for py in sy0..sy1 {
            let hz =
                (f64::from(sy1 - 1 - py) + 0.5) / f64::from(sy1 - sy0) * f64::from(opts.max_hz);
            let b = ((hz / f64::from(BIN_HZ)).round() as usize).min(trace.bins - 1);
            let c = ViridisRGB.get_color_normalized(row[b], db_min, db_max);
            canvas.draw_pixel((px, py), &c).map_err(draw_err)?;
        }
    }
    for e in &r.events {
        spec.draw_series(std::iter::once(Rectangle::new(
            [(e.start_s, 0.0), (e.end_s, f64::from(opts.max_hz))],
            WHITE.stroke_width(2),
        )))
        .map_err(draw_err)?;
    }
    // Colour bar in the right margin.
    let cb_x0 = sx1 + 24;
    for py in sy0..sy1 {
        let v = db_max - (py - sy0) as f32 / (sy1 - sy0) as f32 * DB_RANGE;
        let c = ViridisRGB.get_color_normalized(v, db_min, db_max);
        canvas
            .draw(&Rectangle::new(
                [(cb_x0, py), (cb_x0 + 16, py + 1)],
                c.filled(),
            ))
            .map_err(draw_err)?;
    }
    for (i, frac) in [0.0f32, 0.25, 0.5, 0.75, 1.0].iter().enumerate() {
        let py = sy0 + (frac * (sy1 - sy0 - 1) as f32) as i32;
        let v = db_max - frac * DB_RANGE;
        let text = if i == 0 {
            format!("{v:.0} dB")
        } else {
            format!("{v:.0}")
        };
        canvas
            .draw(&Text::new(text, (cb_x0 + 20, py - 7), label.clone()))
            .map_err(draw_err)?;
    }

    // Probability panel, on the same time axis (same margins and label widths); its heading
    // row carries the legend, so no box hides the curve.
    let mut prob = ChartBuilder::on(&bottom)
        .margin(8)
        .margin_top(30)
        .margin_right(8 + COLORBAR_W)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..dur, 0f64..P_TOP)
        .map_err(draw_err)?;
    prob.configure_mesh()
        .x_desc("time (s)")
        .y_desc("probability")
        .x_label_formatter(&|t| format!("{t:.1}"))
        // Above 1 is room for the event labels, not a probability.
        .y_label_formatter(&|p| {
            if *p <= 1.0 {
                format!("{p:.1}")
            } else {
                String::new()
            }
        })
        .label_style(label.clone())
        .axis_desc_style(label.clone())
        .light_line_style(WHITE)
        .bold_line_style(RGBColor(225, 225, 225))
        .draw()
        .map_err(draw_err)?;
    let event_fill = EVENT_RGB.mix(EVENT_ALPHA).filled();
    for e in &r.events {
        prob.draw_series(std::iter::once(Rectangle::new(
            [(e.start_s, 0.0), (e.end_s, P_TOP)],
            event_fill,
        )))
        .map_err(draw_err)?;
    }
    let threshold = f64::from(config.threshold);
    prob.draw_series(LineSeries::new(
        [(0.0, threshold), (dur, threshold)],
        THRESHOLD_RGB.stroke_width(1),
    ))
    .map_err(draw_err)?;
    let series = |p: &[f32]| -> Vec<(f64, f64)> {
        p.iter()
            .enumerate()
            .map(|(k, p)| (frame_centre_s(k), f64::from(*p)))
            .collect()
    };
    if trace.channels > 1 {
        prob.draw_series(LineSeries::new(
            series(&trace.channel),
            CHANNEL_RGB.stroke_width(1),
        ))
        .map_err(draw_err)?;
    }
    prob.draw_series(LineSeries::new(
        series(&trace.fused),
        PROBABILITY_RGB.stroke_width(2),
    ))
    .map_err(draw_err)?;
    let small = (FAMILY, 14).into_font();
    for e in &r.events {
        let (x, y) = prob.backend_coord(&(e.start_s, P_TOP));
        for (i, text) in [
            format!("{:.2}-{:.2} s", e.start_s, e.end_s),
            format!("confidence {:.2}", e.confidence),
        ]
        .into_iter()
        .enumerate()
        {
            canvas
                .draw(&Text::new(
                    text,
                    (x + 4, y + 4 + 16 * i as i32),
                    small.clone(),
                ))
                .map_err(draw_err)?;
        }
    }
    let (pxr, pyr) = prob.plotting_area().get_pixel_range();
    let heading_y = pyr.start - 24;
    canvas
        .draw(&Text::new(
            format!(
                "whistle probability ({model}), event after {} frames over the threshold",
                config.debounce_frames
            ),
            (pxr.start, heading_y),
            (FAMILY, 16).into_font(),
        ))
        .map_err(draw_err)?;
    let fused_name = if trace.channels > 1 {
        "fused (mean of healthy channels)".to_string()
    } else {
        "probability".to_string()
    };
    let mut legend: Vec<(String, ShapeStyle, bool)> = vec![
        (fused_name, PROBABILITY_RGB.stroke_width(2), false),
        (
            format!("threshold {:.2}", config.threshold),
            THRESHOLD_RGB.stroke_width(1),
            false,
        ),
        ("detected whistle".to_string(), event_fill, true),
    ];
    if trace.channels > 1 {
        legend.insert(
            1,
            (
                format!("channel {}", opts.channel),
                CHANNEL_RGB.stroke_width(1),
                false,
            ),
        );
    }
    // Right-aligned to the plot's right edge, one row.
    let mut x = pxr.end;
    for (text, style, filled) in legend.iter().rev() {
        let (tw, _) = canvas
            .estimate_text_size(text, &TextStyle::from(small.clone()))
            .map_err(draw_err)?;
        x -= tw as i32 + 40;
        let y = heading_y + 8;
        if *filled {
            canvas
                .draw(&Rectangle::new([(x, y - 6), (x + 22, y + 6)], *style))
                .map_err(draw_err)?;
        } else {
            canvas
                .draw(&PathElement::new([(x, y), (x + 22, y)], *style))
                .map_err(draw_err)?;
        }
        canvas
            .draw(&Text::new(text.as_str(), (x + 28, y - 8), small.clone()))
            .map_err(draw_err)?;
    }
    let (pxr, pyr) = prob.plotting_area().get_pixel_range();
    Ok(Layout {
        width: w,
        height: h,
        spectrogram: (sx0, sy0, sx1, sy1),
        probability: (pxr.start, pyr.start, pxr.end, pyr.end),
        duration_s: dur,
    })
}

/// `whistle-inference plot`: runs `file` and writes the picture to `out` (PNG).
pub fn plot_file(
    det: &mut Detector,
    file: &Path,
    out: &Path,
    opts: &Options,
) -> anyhow::Result<(Trace, Layout)> {
    let trace = trace_file(det, file, opts)?;
    let model = det
        .model
        .path()
        .file_stem()
        .map_or_else(|| "model".into(), |s| s.to_string_lossy().into_owned());
    let (buf, layout) = render(&trace, &det.config, &model, opts)?;
    refsense_plot::save_png(out, &buf, opts.width, opts.height)?;
    Ok((trace, layout))
}
