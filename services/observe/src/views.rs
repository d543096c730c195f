//! Foxglove views of refsense samples: what `observe record` writes beside the raw channels and
//! what `observe live` serves over the Foxglove WebSocket protocol. One [`Converter`] turns a
//! sample (header + payload bytes, straight from shared memory) into the messages of its views:
//!
//! | view topic | from | schema (encoding) |
//! | --- | --- | --- |
//! | `/foxglove/camera` | `refsense/camera/frame` | `foxglove.RawImage` (protobuf): `yuyv` or `rgb8` |
//! | `/foxglove/keypoints` | `refsense/pose/keypoints` | `foxglove.ImageAnnotations` (protobuf) |
//! | `/foxglove/spectrogram` | `refsense/audio/spectrum` | `foxglove.RawImage` (protobuf): `mono8` |
//! | `/foxglove/whistle` | `refsense/whistle/event` | `refsense.WhistleEvent` (jsonschema) |
//! | `/foxglove/gesture` | `refsense/gesture/event` | `refsense.GestureEvent` (jsonschema) |
//! | `/foxglove/decision` | `refsense/team/decision` | `refsense.GameStateDecision` (jsonschema) |
//! | `/foxglove/log` | the three above | `foxglove.Log` (protobuf): one line per event, per decision change |
//!
//! Every view message carries the sample's capture time (CLOCK_MONOTONIC, as the raw channels'
//! log times), so a frame and the keypoints found in it have the same timestamp and Foxglove's
//! Image panel draws them together (frame id [`CAMERA_FRAME_ID`]).
//!
//! The caller says per view whether anyone consumes it (`wanted`): a view nobody watches is not
//! converted at all (`observe live` with no viewer does no work per sample). A sample that
//! cannot be shown (a frame whose size fields disagree, a payload of the wrong size) is counted
//! in [`Converter::dropped`] and skipped, with one warning per topic.

use std::collections::BTreeMap;

use foxglove::Encode as _;
use foxglove::schemas::{
    CircleAnnotation, Color, ImageAnnotations, Log, Point2, PointsAnnotation, RawImage,
    TextAnnotation, Timestamp, log, points_annotation,
};
use refsense_msgs::raw::copy_payload_from;
use refsense_msgs::{
    COCO_BONES, CameraFrame, FRAME_MAX_BYTES, GameStateDecision, Gesture, GestureEvent, Header,
    KEYPOINTS, KeypointSet, PixelFormat, SPECTRUM_BINS, Spectrum, Topic, WhistleEvent,
};
use serde_json::json;

/// Frame id of the camera image (annotations are drawn on the image of the same timestamp).
pub const CAMERA_FRAME_ID: &str = "camera";
/// Frame id of the spectrogram image.
pub const SPECTROGRAM_FRAME_ID: &str = "spectrogram";
/// STFT frames (columns, time running left to right) of the spectrogram image: 1.37 s at
/// 93.75 frames/s.
pub const SPECTROGRAM_FRAMES: usize = 128;
/// A spectrogram image is emitted every this many STFT frames (~11.7 images/s).
pub const SPECTROGRAM_EVERY: u64 = 8;
/// Keypoints below this score are not drawn.
pub const KEYPOINT_MIN_SCORE: f32 = 0.2;
/// Channel metadata key of a view channel in an MCAP file: its value is the source topic.
pub const VIEW_OF_KEY: &str = "refsense_view_of";

/// One Foxglove view channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum View {
    Camera,
    Keypoints,
    Spectrogram,
    Whistle,
    Gesture,
    Decision,
    Log,
}

impl View {
    pub const ALL: [View; 7] = [
        View::Camera,
        View::Keypoints,
        View::Spectrogram,
        View::Whistle,
        View::Gesture,
        View::Decision,
        View::Log,
    ];

    pub fn topic(self) -> &'static str {
        match self {
            View::Camera => "/foxglove/camera",
            View::Keypoints => "/foxglove/keypoints",
            View::Spectrogram => "/foxglove/spectrogram",
            View::Whistle => "/foxglove/whistle",
            View::Gesture => "/foxglove/gesture",
            View::Decision => "/foxglove/decision",
            View::Log => "/foxglove/log",
        }
    }

    /// The refsense topics this view is made from.
    pub fn sources(self) -> &'static [&'static str] {
        match self {
            View::Camera => &[CameraFrame::SERVICE],
            View::Keypoints => &[KeypointSet::SERVICE],
            View::Spectrogram => &[Spectrum::SERVICE],
            View::Whistle => &[WhistleEvent::SERVICE],
            View::Gesture => &[GestureEvent::SERVICE],
            View::Decision => &[GameStateDecision::SERVICE],
            View::Log => &[
                WhistleEvent::SERVICE,
                GestureEvent::SERVICE,
                GameStateDecision::SERVICE,
            ],
        }
    }

    /// Channel message encoding: `protobuf` or `json`.
    pub fn message_encoding(self) -> &'static str {
        match self {
            View::Whistle | View::Gesture | View::Decision => "json",
            _ => "protobuf",
        }
    }

    /// The schema Foxglove decodes the messages with.
    pub fn schema(self) -> foxglove::Schema {
        let known = match self {
            View::Camera | View::Spectrogram => RawImage::get_schema(),
            View::Keypoints => ImageAnnotations::get_schema(),
            View::Log => Log::get_schema(),
            View::Whistle | View::Gesture | View::Decision => None,
        };
        if let Some(s) = known {
            return s;
        }
        let (name, schema) = json_schema(self);
        foxglove::Schema::new(
            name,
            "jsonschema",
            serde_json::to_vec(&schema).expect("JSON of plain values"),
        )
    }

    /// Metadata of the view's channel: which topics it shows.
    pub fn channel_metadata(self) -> BTreeMap<String, String> {
        BTreeMap::from([(VIEW_OF_KEY.to_string(), self.sources().join(","))])
    }
}

/// The views made from any of `topics`, in [`View::ALL`] order.
pub fn views_of(topics: &[&str]) -> Vec<View> {
    View::ALL
        .into_iter()
        .filter(|v| v.sources().iter().any(|s| topics.contains(s)))
        .collect()
}

/// Whether an MCAP channel is a view channel (written by [`Converter`] via `observe record`).
pub fn is_view_channel(metadata: &BTreeMap<String, String>) -> bool {
    metadata.contains_key(VIEW_OF_KEY)
}

fn json_schema(view: View) -> (&'static str, serde_json::Value) {
    let num = json!({"type": ["number", "null"]});
    let int = json!({"type": "integer"});
    let (name, title, props, required): (_, _, serde_json::Value, &[&str]) = match view {
        View::Whistle => (
            "refsense.WhistleEvent",
            "A debounced referee whistle (refsense/whistle/event)",
            json!({
                "kind": {"type": "string", "enum": ["onset", "whole"]},
                "start_ns": int, "end_ns": int, "duration_s": num, "confidence": num,
                "channel_mask": int, "channels_used": int, "channels_voted": int,
                "peak_frequency_hz": num, "azimuth_rad": num, "direction_confidence": num,
                "distance_m": num, "coherence": num, "level_db": num,
                "seq": int, "capture_ns": int,
            }),
            &["kind", "start_ns", "end_ns", "confidence"],
        ),
        View::Gesture => (
            "refsense.GestureEvent",
            "A referee gesture seen in enough consecutive frames (refsense/gesture/event)",
            json!({
                "gesture": {"type": "string"},
                "first_frame_ns": int, "last_frame_ns": int, "frames": int,
                "probability": num, "seq": int, "capture_ns": int,
            }),
            &[
                "gesture",
                "first_frame_ns",
                "last_frame_ns",
                "frames",
                "probability",
            ],
        ),
        _ => (
            "refsense.GameStateDecision",
            "The state the team acts on (refsense/team/decision, GameStateDecision::to_json)",
            json!({
                "event": {"type": "string"}, "player": int, "t_ns": int,
                "state": {"type": "string"}, "gc_state": {"type": "string"},
                "source": {"type": "string"}, "since_ns": int,
                "expected_gc_confirmation_ns": int, "confidence": num, "set_play": int,
                "stopped": {"type": "boolean"}, "kicking_team": int, "supporters_mask": int,
                "seq": int, "capture_ns": int,
            }),
            &["state", "gc_state", "source", "since_ns", "confidence"],
        ),
    };
    (
        name,
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": title,
            "type": "object",
            "properties": props,
            "required": required,
        }),
    )
}

fn timestamp(ns: u64) -> Timestamp {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

fn colour(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

/// A rolling image of the last [`SPECTROGRAM_FRAMES`] feature frames of channel 0.
#[derive(Debug)]
struct Spectrogram {
    /// Column-major: column c (one STFT frame) at `c * SPECTRUM_BINS`.
    columns: Vec<u8>,
    /// Next column to write.
    head: usize,
    frames: u64,
}

impl Spectrogram {
    fn new() -> Spectrogram {
        Spectrogram {
            columns: vec![0; SPECTROGRAM_FRAMES * SPECTRUM_BINS],
            head: 0,
            frames: 0,
        }
    }

    /// Adds one frame; `true` when an image is due.
    fn push(&mut self, bins: impl Iterator<Item = f32>) -> bool {
        let col = &mut self.columns[self.head * SPECTRUM_BINS..(self.head + 1) * SPECTRUM_BINS];
        for (out, v) in col.iter_mut().zip(bins) {
            // NaN -> 0 (`as` saturates); features are in [0, 1].
            *out = (v * 255.0 + 0.5).clamp(0.0, 255.0) as u8;
        }
        self.head = (self.head + 1) % SPECTROGRAM_FRAMES;
        self.frames += 1;
        self.frames.is_multiple_of(SPECTROGRAM_EVERY)
    }

    /// The mono8 image, row-major: width = frames (oldest left), height = bins (0 Hz at the
    /// bottom).
    fn write_image(&self, out: &mut Vec<u8>) {
        out.reserve(SPECTROGRAM_FRAMES * SPECTRUM_BINS);
        for row in 0..SPECTRUM_BINS {
            let bin = SPECTRUM_BINS - 1 - row;
            for c in 0..SPECTROGRAM_FRAMES {
                let col = (self.head + c) % SPECTROGRAM_FRAMES;
                out.push(self.columns[col * SPECTRUM_BINS + bin]);
            }
        }
    }
}

/// The last decision's fields that make a log line when they change.
type DecisionKey = (u8, u8, u8, u8, u8, u8);

/// Turns samples into view messages; holds the state of the rolling views.
#[derive(Debug)]
pub struct Converter {
    spectrogram: Option<Spectrogram>,
    last_decision: Option<DecisionKey>,
    buf: Vec<u8>,
    image: Vec<u8>,
    dropped: BTreeMap<&'static str, u64>,
}

impl Default for Converter {
    fn default() -> Self {
        Converter::new()
    }
}

/// Writes a protobuf varint.
fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Encodes `image` (whose `data` is empty) followed by `data` as its `data` field (6): the
/// pixels are copied once, from shared memory into the message, not into a `Bytes` first.
fn encode_raw_image(image: &RawImage, data: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(image.encoded_len().unwrap_or(64) + data.len() + 12);
    image
        .encode(out)
        .expect("a Vec grows, protobuf encoding cannot run out of space");
    // Field 6, wire type 2 (length-delimited). Protobuf readers accept fields in any order.
    out.push(6 << 3 | 2);
    put_varint(out, data.len() as u64);
    out.extend_from_slice(data);
}

fn read<T: Topic + Default>(payload: &[u8]) -> Result<T, String> {
    let mut v = T::default();
    copy_payload_from(&mut v, payload)
        .map_err(|expected| format!("payload of {} bytes, expected {expected}", payload.len()))?;
    Ok(v)
}

fn u32_at(bytes: &[u8], offset: usize) -> u32 {
    u32::from_le_bytes(bytes[offset..offset + 4].try_into().expect("4 bytes"))
}

/// One sample being converted: its header, its payload, which views are wanted, and where
/// their messages go.
struct Sample<'a>(
    &'a Header,
    &'a [u8],
    &'a dyn Fn(View) -> bool,
    &'a mut dyn FnMut(View, &[u8]),
);

impl Converter {
    pub fn new() -> Converter {
        Converter {
            spectrogram: None,
            last_decision: None,
            buf: Vec::new(),
            image: Vec::new(),
            dropped: BTreeMap::new(),
        }
    }

    /// Samples per source topic that could not be shown.
    pub fn dropped(&self) -> &BTreeMap<&'static str, u64> {
        &self.dropped
    }

    /// Converts one sample of `topic` into the messages of its views for which `wanted` is
    /// true, calling `out(view, message bytes)` for each. Nothing is done for a view nobody
    /// wants. A bad sample is counted, logged once per topic and skipped.
    pub fn convert(
        &mut self,
        topic: &str,
        header: &Header,
        payload: &[u8],
        wanted: &dyn Fn(View) -> bool,
        out: &mut dyn FnMut(View, &[u8]),
    ) {
        let sample = Sample(header, payload, wanted, out);
        let result = match topic {
            t if t == CameraFrame::SERVICE => self.camera(sample),
            t if t == KeypointSet::SERVICE => self.keypoints(sample),
            t if t == Spectrum::SERVICE => self.spectrum(sample),
            t if t == WhistleEvent::SERVICE => self.whistle(sample),
            t if t == GestureEvent::SERVICE => self.gesture(sample),
            t if t == GameStateDecision::SERVICE => self.decision(sample),
            _ => Ok(()),
        };
        if let Err(reason) = result {
            let Some(source) = refsense_msgs::ALL_SERVICES.iter().find(|s| **s == topic) else {
                return;
            };
            let n = self.dropped.entry(source).or_default();
            *n += 1;
            if *n == 1 {
                tracing::warn!(topic, seq = header.seq, %reason,
                    "sample not shown in its Foxglove view (further ones only counted)");
            }
        }
    }

    fn camera(&mut self, s: Sample<'_>) -> Result<(), String> {
        let Sample(h, p, wanted, out) = s;
        if !wanted(View::Camera) {
            return Ok(());
        }
        // The fields at the start of CameraFrame, read without copying the pixels.
        const FIELDS: usize = 24;
        if p.len() != size_of::<CameraFrame>() {
            return Err(format!(
                "payload of {} bytes, expected {}",
                p.len(),
                size_of::<CameraFrame>()
            ));
        }
        let (width, height, format, stride, bytes_used) = (
            u32_at(p, 0),
            u32_at(p, 4),
            u32_at(p, 8),
            u32_at(p, 12),
            u32_at(p, 16),
        );
        let format = PixelFormat::from_code(format)
            .ok_or_else(|| format!("format: unknown pixel format code {format}"))?;
        let encoding = match format {
            PixelFormat::Yuyv => "yuyv",
            PixelFormat::Rgb24 => "rgb8",
        };
        if width == 0 || height == 0 {
            return Err(format!("width x height: {width}x{height}"));
        }
        let row = width as usize * format.bytes_per_pixel();
        if (stride as usize) < row {
            return Err(format!(
                "stride: {stride} bytes per row, a {width}-pixel {encoding} row needs {row}"
            ));
        }
        let need = stride as usize * height as usize;
        if bytes_used as usize > FRAME_MAX_BYTES || (bytes_used as usize) < need {
            return Err(format!(
                "bytes_used: {bytes_used}, {width}x{height} at stride {stride} needs {need} \
                 (at most {FRAME_MAX_BYTES})"
            ));
        }
        let image = RawImage {
            timestamp: Some(timestamp(h.capture_ns)),
            frame_id: CAMERA_FRAME_ID.into(),
            width,
            height,
            encoding: encoding.into(),
            step: stride,
            data: Default::default(),
        };
        encode_raw_image(&image, &p[FIELDS..FIELDS + need], &mut self.buf);
        out(View::Camera, &self.buf);
        Ok(())
    }

    fn keypoints(&mut self, s: Sample<'_>) -> Result<(), String> {
        let Sample(h, p, wanted, out) = s;
        if !wanted(View::Keypoints) {
            return Ok(());
        }
        let k: KeypointSet = read(p)?;
        let ts = Some(timestamp(h.capture_ns));
        let ok = |j: usize| {
            let [x, y, s] = k.keypoints[j];
            x.is_finite() && y.is_finite() && s.is_finite() && s >= KEYPOINT_MIN_SCORE
        };
        let pt = |j: usize| Point2 {
            x: f64::from(k.keypoints[j][0]),
            y: f64::from(k.keypoints[j][1]),
        };
        let mut ann = ImageAnnotations {
            timestamp: ts,
            ..ImageAnnotations::default()
        };
        let mut bones = Vec::new();
        for (a, b) in COCO_BONES {
            if ok(a) && ok(b) {
                bones.push(pt(a));
                bones.push(pt(b));
            }
        }
        if !bones.is_empty() {
            ann.points.push(PointsAnnotation {
                timestamp: ts,
                r#type: points_annotation::Type::LineList as i32,
                points: bones,
                outline_color: colour(0.1, 0.8, 1.0, 1.0),
                thickness: 2.0,
                ..PointsAnnotation::default()
            });
        }
        for j in (0..KEYPOINTS).filter(|j| ok(*j)) {
            let score = f64::from(k.keypoints[j][2]).min(1.0);
            ann.circles.push(CircleAnnotation {
                timestamp: ts,
                position: Some(pt(j)),
                diameter: 8.0,
                thickness: 2.0,
                fill_color: colour(1.0 - score, score, 0.0, 0.9),
                outline_color: colour(0.0, 0.0, 0.0, 1.0),
                ..CircleAnnotation::default()
            });
        }
        let [x, y, w, hgt] = k.roi.map(f64::from);
        if [x, y, w, hgt].iter().all(|v| v.is_finite()) && w > 0.0 && hgt > 0.0 {
            ann.points.push(PointsAnnotation {
                timestamp: ts,
                r#type: points_annotation::Type::LineLoop as i32,
                points: vec![
                    Point2 { x, y },
                    Point2 { x: x + w, y },
                    Point2 {
                        x: x + w,
                        y: y + hgt,
                    },
                    Point2 { x, y: y + hgt },
                ],
                outline_color: colour(1.0, 0.85, 0.0, 1.0),
                thickness: 1.5,
                ..PointsAnnotation::default()
            });
        }
        let gesture = Gesture::from_code(k.frame_gesture).map_or("?", Gesture::name);
        let p_gesture = k
            .probabilities
            .get(usize::from(k.frame_gesture))
            .copied()
            .unwrap_or(f32::NAN);
        ann.texts.push(TextAnnotation {
            timestamp: ts,
            position: Some(Point2 {
                x: if x.is_finite() { x.max(0.0) } else { 0.0 },
                y: if y.is_finite() { y.max(0.0) } else { 0.0 },
            }),
            text: format!("frame {}: {gesture} {p_gesture:.2}", k.frame_seq),
            font_size: 14.0,
            text_color: colour(1.0, 1.0, 1.0, 1.0),
            background_color: colour(0.0, 0.0, 0.0, 0.6),
            ..TextAnnotation::default()
        });
        self.buf.clear();
        ann.encode(&mut self.buf).expect("a Vec grows");
        out(View::Keypoints, &self.buf);
        Ok(())
    }

    fn spectrum(&mut self, s: Sample<'_>) -> Result<(), String> {
        let Sample(h, p, wanted, out) = s;
        if !wanted(View::Spectrogram) {
            return Ok(());
        }
        if p.len() != size_of::<Spectrum>() {
            return Err(format!(
                "payload of {} bytes, expected {}",
                p.len(),
                size_of::<Spectrum>()
            ));
        }
        let channels = u16::from_le_bytes(
            p[core::mem::offset_of!(Spectrum, channels)..][..2]
                .try_into()
                .expect("2 bytes"),
        );
        if channels == 0 {
            return Err("channels: 0".into());
        }
        // Channel 0 of `features`, read in place.
        let start = core::mem::offset_of!(Spectrum, features);
        let bins = p[start..start + 4 * SPECTRUM_BINS]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")));
        let spectrogram = self.spectrogram.get_or_insert_with(Spectrogram::new);
        if !spectrogram.push(bins) {
            return Ok(());
        }
        self.image.clear();
        spectrogram.write_image(&mut self.image);
        let image = RawImage {
            timestamp: Some(timestamp(h.capture_ns)),
            frame_id: SPECTROGRAM_FRAME_ID.into(),
            width: SPECTROGRAM_FRAMES as u32,
            height: SPECTRUM_BINS as u32,
            encoding: "mono8".into(),
            step: SPECTROGRAM_FRAMES as u32,
            data: Default::default(),
        };
        encode_raw_image(&image, &self.image, &mut self.buf);
        out(View::Spectrogram, &self.buf);
        Ok(())
    }

    fn emit_json(
        &mut self,
        view: View,
        value: &serde_json::Value,
        out: &mut dyn FnMut(View, &[u8]),
    ) {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, value).expect("JSON into a Vec");
        out(view, &self.buf);
    }

    fn emit_log(
        &mut self,
        h: &Header,
        name: &str,
        level: log::Level,
        message: String,
        out: &mut dyn FnMut(View, &[u8]),
    ) {
        let line = Log {
            timestamp: Some(timestamp(h.capture_ns)),
            level: level as i32,
            message,
            name: name.into(),
            file: String::new(),
            line: 0,
        };
        self.buf.clear();
        line.encode(&mut self.buf).expect("a Vec grows");
        out(View::Log, &self.buf);
    }

    /// The shared part of the three event views: reads a `T` when its JSON view or the log is
    /// wanted, emits the JSON view (`json` builds it), and returns the event when a log line
    /// is wanted.
    fn event<T: Topic + Default>(
        &mut self,
        p: &[u8],
        json_view: View,
        wanted: &dyn Fn(View) -> bool,
        out: &mut dyn FnMut(View, &[u8]),
        json: impl FnOnce(&T) -> Result<serde_json::Value, String>,
    ) -> Result<Option<T>, String> {
        let (json_wanted, log_wanted) = (wanted(json_view), wanted(View::Log));
        if !json_wanted && !log_wanted {
            return Ok(None);
        }
        let e: T = read(p)?;
        if json_wanted {
            let v = json(&e)?;
            self.emit_json(json_view, &v, out);
        }
        Ok(log_wanted.then_some(e))
    }

    fn whistle(&mut self, s: Sample<'_>) -> Result<(), String> {
        let Sample(h, p, wanted, out) = s;
        let kind = |e: &WhistleEvent| if e.is_onset() { "onset" } else { "whole" };
        let duration_s = |e: &WhistleEvent| e.end_ns.saturating_sub(e.start_ns) as f64 / 1e9;
        let logged = self.event(p, View::Whistle, wanted, out, |e: &WhistleEvent| {
            Ok(json!({
                "kind": kind(e), "start_ns": e.start_ns, "end_ns": e.end_ns,
                "duration_s": duration_s(e), "confidence": e.confidence,
                "channel_mask": e.channel_mask, "channels_used": e.channels_used,
                "channels_voted": e.channels_voted(), "peak_frequency_hz": e.peak_frequency_hz,
                "azimuth_rad": e.azimuth(), "direction_confidence": e.direction_confidence,
                "distance_m": e.distance(), "coherence": e.coherence, "level_db": e.level_db,
                "seq": h.seq, "capture_ns": h.capture_ns,
            }))
        })?;
        let Some(e) = logged else { return Ok(()) };
        let mut msg = format!(
            "whistle {}: {:.2} s, confidence {:.2}, {:.0} Hz, {} of {} mics",
            kind(&e),
            duration_s(&e),
            e.confidence,
            e.peak_frequency_hz,
            e.channels_voted(),
            e.channels_used
        );
        if let Some(a) = e.azimuth() {
            msg.push_str(&format!(", azimuth {:.0} deg", a.to_degrees()));
        }
        if let Some(d) = e.distance() {
            msg.push_str(&format!(", ~{d:.1} m"));
        }
        self.emit_log(h, "whistle-inference", log::Level::Info, msg, out);
        Ok(())
    }

    fn gesture(&mut self, s: Sample<'_>) -> Result<(), String> {
        let Sample(h, p, wanted, out) = s;
        let name = |g: &GestureEvent| {
            Gesture::from_code(g.gesture)
                .map(Gesture::name)
                .ok_or_else(|| format!("gesture: unknown code {}", g.gesture))
        };
        let logged = self.event(p, View::Gesture, wanted, out, |g: &GestureEvent| {
            Ok(json!({
                "gesture": name(g)?, "first_frame_ns": g.first_frame_ns,
                "last_frame_ns": g.last_frame_ns, "frames": g.frames,
                "probability": g.probability, "seq": h.seq, "capture_ns": h.capture_ns,
            }))
        })?;
        let Some(g) = logged else { return Ok(()) };
        let msg = format!(
            "gesture {}: {} frames, probability {:.2}",
            name(&g)?,
            g.frames,
            g.probability
        );
        self.emit_log(h, "pose-inference", log::Level::Info, msg, out);
        Ok(())
    }

    fn decision(&mut self, s: Sample<'_>) -> Result<(), String> {
        let Sample(h, p, wanted, out) = s;
        let logged = self.event(p, View::Decision, wanted, out, |d: &GameStateDecision| {
            // observe does not know the player number: 0.
            let published = h.stages().last().map_or(h.capture_ns, |s| s.published_ns);
            let mut v = d.to_json(0, published);
            v["seq"] = json!(h.seq);
            v["capture_ns"] = json!(h.capture_ns);
            Ok(v)
        })?;
        let Some(d) = logged else { return Ok(()) };
        let key = (
            d.state,
            d.gc_state,
            d.source,
            d.set_play,
            d.kicking_team,
            d.stopped,
        );
        if self.last_decision == Some(key) {
            return Ok(());
        }
        let level = if self.last_decision.is_some_and(|k| k.0 != d.state) {
            log::Level::Warning
        } else {
            log::Level::Info
        };
        self.last_decision = Some(key);
        let mut msg = format!(
            "decision {} ({}; GameController {}), confidence {:.2}",
            d.state_name(),
            d.source_name(),
            d.gc_state_name(),
            d.confidence
        );
        if d.set_play != 0 {
            msg.push_str(&format!(
                ", set play {} by team {}",
                d.set_play, d.kicking_team
            ));
        }
        if d.stopped != 0 {
            msg.push_str(", play stopped");
        }
        self.emit_log(h, "team-comms", level, msg, out);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::Decode as _;
    use refsense_msgs::raw::payload_bytes;

    fn collect(c: &mut Converter, topic: &str, h: &Header, p: &[u8]) -> Vec<(View, Vec<u8>)> {
        let mut got = Vec::new();
        c.convert(topic, h, p, &|_| true, &mut |v, b| {
            got.push((v, b.to_vec()))
        });
        got
    }

    #[test]
    fn a_frame_becomes_a_raw_image_that_decodes_with_its_pixels() {
        // SAFETY: CameraFrame is plain old data; all-zero is a valid value.
        let mut f: Box<CameraFrame> = Box::new(unsafe { core::mem::zeroed() });
        f.width = 4;
        f.height = 2;
        f.format = PixelFormat::Yuyv as u32;
        f.stride = 8;
        f.bytes_used = 16;
        for (i, b) in f.data[..16].iter_mut().enumerate() {
            *b = i as u8;
        }
        let h = Header::captured(1_500_000_007, 0);
        let mut c = Converter::new();
        let got = collect(&mut c, CameraFrame::SERVICE, &h, payload_bytes(&*f));
        assert_eq!(got.len(), 1);
        let img = RawImage::decode(&got[0].1[..]).unwrap();
        assert_eq!((img.width, img.height, img.step), (4, 2, 8));
        assert_eq!(img.encoding, "yuyv");
        assert_eq!(img.frame_id, CAMERA_FRAME_ID);
        assert_eq!(&img.data[..], &(0..16).collect::<Vec<u8>>()[..]);
        assert_eq!(img.timestamp, Some(Timestamp::new(1, 500_000_007)));

        // Disagreeing size fields: counted and dropped, nothing emitted.
        f.bytes_used = 15;
        assert!(collect(&mut c, CameraFrame::SERVICE, &h, payload_bytes(&*f)).is_empty());
        f.bytes_used = 16;
        f.format = 9;
        assert!(collect(&mut c, CameraFrame::SERVICE, &h, payload_bytes(&*f)).is_empty());
        assert!(collect(&mut c, CameraFrame::SERVICE, &h, &[0; 3]).is_empty());
        assert_eq!(c.dropped()[CameraFrame::SERVICE], 3);
    }

    #[test]
    fn unwanted_views_are_not_converted() {
        let mut c = Converter::new();
        let e = WhistleEvent::default();
        let mut n = 0;
        c.convert(
            WhistleEvent::SERVICE,
            &Header::default(),
            payload_bytes(&e),
            &|v| v == View::Log,
            &mut |v, _| {
                assert_eq!(v, View::Log);
                n += 1;
            },
        );
        assert_eq!(n, 1);
        // Nothing wanted: not even a bad payload is looked at.
        c.convert(
            WhistleEvent::SERVICE,
            &Header::default(),
            &[1, 2],
            &|_| false,
            &mut |_, _| panic!("nothing wanted"),
        );
        assert!(c.dropped().is_empty());
    }

    #[test]
    fn keypoints_events_and_decisions_decode() {
        let mut c = Converter::new();
        let h = Header::captured(5, 0);
        let mut k = KeypointSet {
            roi: [10.0, 20.0, 100.0, 200.0],
            frame_gesture: 2,
            ..KeypointSet::default()
        };
        for (j, p) in k.keypoints.iter_mut().enumerate() {
            *p = [j as f32, 2.0 * j as f32, 0.9];
        }
        let got = collect(&mut c, KeypointSet::SERVICE, &h, payload_bytes(&k));
        let ann = ImageAnnotations::decode(&got[0].1[..]).unwrap();
        assert_eq!(ann.circles.len(), KEYPOINTS);
        assert_eq!(ann.points.len(), 2, "skeleton and ROI");
        assert_eq!(ann.points[0].points.len(), 2 * COCO_BONES.len());
        assert!(ann.texts[0].text.contains("kick_in_left"));

        let d = GameStateDecision {
            state: 1,
            ..GameStateDecision::default()
        };
        let got = collect(&mut c, GameStateDecision::SERVICE, &h, payload_bytes(&d));
        assert_eq!(got.len(), 2, "JSON and a log line for the first decision");
        let v: serde_json::Value = serde_json::from_slice(&got[0].1).unwrap();
        assert_eq!(v["state"], "READY");
        let line = Log::decode(&got[1].1[..]).unwrap();
        assert!(line.message.contains("READY"), "{}", line.message);
        let got = collect(&mut c, GameStateDecision::SERVICE, &h, payload_bytes(&d));
        assert_eq!(got.len(), 1, "no log line for an unchanged decision");

        let g = GestureEvent {
            gesture: 9,
            ..GestureEvent::default()
        };
        assert!(collect(&mut c, GestureEvent::SERVICE, &h, payload_bytes(&g)).is_empty());
        assert_eq!(c.dropped()[GestureEvent::SERVICE], 1);
    }

    #[test]
    fn the_spectrogram_is_emitted_every_few_frames() {
        // SAFETY: Spectrum is plain old data; all-zero is a valid value.
        let mut s: Box<Spectrum> = Box::new(unsafe { core::mem::zeroed() });
        s.channels = 1;
        s.features[0][0] = 1.0;
        let mut c = Converter::new();
        let mut images = Vec::new();
        for i in 0..SPECTROGRAM_EVERY * 2 {
            s.frame_index = i;
            images.extend(collect(
                &mut c,
                Spectrum::SERVICE,
                &Header::default(),
                payload_bytes(&*s),
            ));
        }
        assert_eq!(images.len(), 2);
        let img = RawImage::decode(&images[1].1[..]).unwrap();
        assert_eq!(img.encoding, "mono8");
        assert_eq!(img.data.len(), SPECTROGRAM_FRAMES * SPECTRUM_BINS);
        // Bin 0 is the bottom row; the newest frame the rightmost column.
        let bottom = &img.data[(SPECTRUM_BINS - 1) * SPECTROGRAM_FRAMES..];
        assert_eq!(bottom[SPECTROGRAM_FRAMES - 1], 255);
        assert_eq!(img.data[SPECTROGRAM_FRAMES - 1], 0);
    }

    #[test]
    fn every_view_has_a_schema_and_sources() {
        for v in View::ALL {
            let s = v.schema();
            assert!(!s.data.is_empty(), "{v:?}");
            match v.message_encoding() {
                "json" => assert_eq!(s.encoding, "jsonschema"),
                _ => assert_eq!(s.encoding, "protobuf"),
            }
            assert!(s.name.starts_with("foxglove.") || s.name.starts_with("refsense."));
        }
        assert_eq!(
            views_of(&[WhistleEvent::SERVICE]),
            [View::Whistle, View::Log]
        );
        assert!(views_of(&["refsense/audio/chunk"]).is_empty());
    }
}
