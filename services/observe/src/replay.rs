//! Reading recordings: `observe replay` (MCAP -> topics, at the recorded pace or as fast as the
//! pipeline keeps up), `observe info` and `observe dump`.

use std::collections::{BTreeMap, HashMap};
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use mcap::Message;
use refsense_msgs::raw::{HEADER_BYTES, header_from_bytes};
use refsense_msgs::{Header, monotonic_ns};
use refsense_transport::Transport;
use serde::Serialize;
use serde_json::json;

use crate::format;
use crate::ports::{self, AnyPublisher};

/// How a file ended when read from start to end.
#[derive(Debug, Default, Serialize)]
pub struct ReadEnd {
    pub messages: u64,
    /// The reader's error when the file is cut short or damaged after `messages` messages.
    pub truncated: Option<String>,
}

/// Calls `f` with every message of `path`, in file order (the recorder writes in receive
/// order). `f` returns `false` to stop. Not an MCAP file, or no readable message at all, is an
/// error naming the file; a file cut short after some messages ends with `truncated` set.
pub fn read_messages(
    path: &Path,
    mut f: impl FnMut(&Message<'static>) -> anyhow::Result<bool>,
) -> anyhow::Result<ReadEnd> {
    let mut file =
        std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut magic = [0u8; 8];
    let n = file
        .read(&mut magic)
        .with_context(|| format!("cannot read {}", path.display()))?;
    if n < magic.len() || magic != mcap::MAGIC {
        anyhow::bail!(
            "{} is not an MCAP file: it does not start with the MCAP magic bytes (expected a \
             recording made by `observe record`)",
            path.display()
        );
    }
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut end = ReadEnd::default();
    for m in mcap::io::MessageReader::new(std::io::BufReader::new(file)) {
        match m {
            Ok(m) => {
                end.messages += 1;
                if !f(&m)? {
                    break;
                }
            }
            Err(e) => {
                let what = match e {
                    mcap::McapError::UnexpectedEof => {
                        "the file ends in the middle of a record (cut short while recording?)"
                            .to_string()
                    }
                    e => format!("damaged MCAP: {e}"),
                };
                if end.messages == 0 {
                    anyhow::bail!("{}: no readable message: {what}", path.display());
                }
                end.truncated = Some(what);
                break;
            }
        }
    }
    Ok(end)
}

/// A channel's fate in this replay.
#[derive(Debug, Clone, Copy)]
enum ChannelUse {
    Replay(usize),
    Skip,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// The recorded pace divided by this factor (1 = real time).
    Factor(f64),
    /// As fast as the pipeline's processes keep up.
    Max,
}

impl std::str::FromStr for Speed {
    type Err = String;
    fn from_str(s: &str) -> Result<Speed, String> {
        match s {
            "realtime" => Ok(Speed::Factor(1.0)),
            "max" => Ok(Speed::Max),
            f => match f.trim_end_matches('x').parse::<f64>() {
                Ok(v) if v > 0.0 && v.is_finite() => Ok(Speed::Factor(v)),
                _ => Err(format!(
                    "{s:?}: expected realtime, max or a factor such as 2 or 0.5x"
                )),
            },
        }
    }
}

#[derive(Debug)]
pub struct ReplayOptions {
    pub file: PathBuf,
    pub topics: Option<Vec<&'static str>>,
    pub speed: Speed,
    pub looped: bool,
    /// Keep the recorded CLOCK_MONOTONIC times instead of moving them to the replay's now.
    pub original_times: bool,
}

#[derive(Debug, Default, Serialize)]
pub struct SkippedChannel {
    pub messages: u64,
    pub reason: String,
}

#[derive(Debug, Default, Serialize)]
pub struct ReplaySummary {
    pub file: PathBuf,
    pub passes: u64,
    pub replayed: BTreeMap<String, u64>,
    pub skipped: BTreeMap<String, SkippedChannel>,
    /// Added to every recorded time in the last pass (replay clock - recording clock).
    pub time_offset_ns: i64,
    pub truncated: Option<String>,
    /// Times the pacing gave up waiting for the pipeline to go idle (max speed).
    pub pacing_timeouts: u64,
}

/// Samples published between two checks that the pipeline is idle (max speed): a quarter of
/// the smallest subscriber buffer, so even a consumer that looked idle too early cannot be
/// overrun before the next check.
fn burst_len(p: &dyn AnyPublisher) -> usize {
    (p.info().subscriber_buffer / 4).max(1)
}

/// Waits until every service process on this prefix (other than this one) sleeps, i.e. has
/// drained its input and blocks in its wait set, seen twice 1 ms apart. `false` after `timeout`.
fn wait_pipeline_idle(timeout: Duration) -> bool {
    let deadline = Instant::now() + timeout;
    let prefix = crate::procs::own_prefix();
    let me = std::process::id();
    let pids: Vec<u32> = crate::procs::services_on(&prefix)
        .iter()
        .map(|p| p.pid)
        .filter(|pid| *pid != me)
        .collect();
    let mut idle_polls = 0;
    std::thread::sleep(Duration::from_micros(500));
    loop {
        let busy = pids
            .iter()
            .any(|pid| crate::procs::read_stat(*pid).is_some_and(|s| s.state == 'R'));
        idle_polls = if busy { 0 } else { idle_polls + 1 };
        if idle_polls >= 2 {
            return true;
        }
        if Instant::now() > deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

pub fn replay(opts: &ReplayOptions) -> anyhow::Result<ReplaySummary> {
    let transport = Transport::new("observe-replay")?;
    let mut summary = ReplaySummary {
        file: opts.file.clone(),
        ..ReplaySummary::default()
    };
    let mut publishers: Vec<Box<dyn AnyPublisher>> = Vec::new();
    let mut stopped = false;
    while !stopped {
        summary.passes += 1;
        // Per pass: the channel table (ids are per file) and the time base.
        let mut uses: HashMap<u16, ChannelUse> = HashMap::new();
        let mut base: Option<(u64, Instant, i64)> = None;
        let mut in_burst = 0usize;
        let end = read_messages(&opts.file, |m| {
            let id = m.channel.id;
            if let std::collections::hash_map::Entry::Vacant(slot) = uses.entry(id) {
                let u = channel_use(m, opts, &transport, &mut publishers)?;
                if let Err(reason) = &u {
                    tracing::warn!(topic = %m.channel.topic, %reason, "channel skipped");
                    summary.skipped.insert(
                        m.channel.topic.clone(),
                        SkippedChannel {
                            messages: 0,
                            reason: reason.clone(),
                        },
                    );
                }
                slot.insert(u.map_or(ChannelUse::Skip, ChannelUse::Replay));
            }
            let p = match uses[&id] {
                ChannelUse::Replay(i) => i,
                ChannelUse::Skip => {
                    if let Some(s) = summary.skipped.get_mut(&m.channel.topic) {
                        s.messages += 1;
                    }
                    return Ok(true);
                }
            };
            let header = header_from_bytes(&m.data).expect("size checked per channel");
            let payload = &m.data[HEADER_BYTES..];
            let (log0, wall0, offset) = *base.get_or_insert_with(|| {
                let offset = if opts.original_times {
                    0
                } else {
                    monotonic_ns() as i64 - m.log_time as i64
                };
                (m.log_time, Instant::now(), offset)
            });
            match opts.speed {
                Speed::Factor(f) => {
                    let due = wall0
                        + Duration::from_secs_f64(m.log_time.saturating_sub(log0) as f64 / 1e9 / f);
                    let wait = due.saturating_duration_since(Instant::now());
                    if !wait.is_zero() && transport.sleep(wait).is_break() {
                        stopped = true;
                        return Ok(false);
                    }
                }
                Speed::Max => {
                    if in_burst >= burst_len(publishers[p].as_ref()) {
                        in_burst = 0;
                        if !wait_pipeline_idle(Duration::from_secs(1)) {
                            summary.pacing_timeouts += 1;
                        }
                        if refsense_transport::shutdown_requested() {
                            stopped = true;
                            return Ok(false);
                        }
                    }
                    in_burst += 1;
                }
            }
            publishers[p].publish(&header, payload, offset)?;
            *summary.replayed.entry(m.channel.topic.clone()).or_default() += 1;
            summary.time_offset_ns = offset;
            Ok(true)
        })?;
        if summary.replayed.is_empty() {
            let skipped: Vec<String> = summary
                .skipped
                .iter()
                .map(|(t, s)| format!("{t} ({})", s.reason))
                .collect();
            anyhow::bail!(
                "{}: nothing to replay: no refsense channel{} (expected channels with message \
                 encoding {:?} written by `observe record`); skipped: {}",
                opts.file.display(),
                if opts.topics.is_some() {
                    " of the chosen --topics"
                } else {
                    ""
                },
                format::MESSAGE_ENCODING,
                if skipped.is_empty() {
                    "none".to_string()
                } else {
                    skipped.join(", ")
                }
            );
        }
        if let Some(t) = end.truncated {
            eprintln!(
                "observe replay: warning: {}: {t}; replayed the {} messages before it",
                opts.file.display(),
                end.messages
            );
            summary.truncated = Some(t);
        }
        if !opts.looped || refsense_transport::shutdown_requested() {
            break;
        }
    }
    Ok(summary)
}

/// Whether a channel can be replayed, creating its publisher on first use. `Err(reason)` for a
/// skipped channel.
fn channel_use(
    m: &Message<'static>,
    opts: &ReplayOptions,
    transport: &Transport,
    publishers: &mut Vec<Box<dyn AnyPublisher>>,
) -> anyhow::Result<Result<usize, String>> {
    let c = &m.channel;
    if crate::views::is_view_channel(&c.metadata) {
        return Ok(Err(
            "Foxglove view channel (not replayed: its topic's raw channel is)".into(),
        ));
    }
    if let Some(t) = &opts.topics
        && !t.contains(&c.topic.as_str())
    {
        return Ok(Err("not in --topics".into()));
    }
    if let Some(reason) = format::incompatibility(
        &c.topic,
        &c.message_encoding,
        c.schema.as_ref().map(|s| s.name.as_str()),
    ) {
        return Ok(Err(reason));
    }
    let info = ports::topic_info(&c.topic).expect("checked by incompatibility");
    if m.data.len() != HEADER_BYTES + info.payload_size {
        return Ok(Err(format!(
            "{}: message of {} bytes, expected {} (header {HEADER_BYTES} + payload {})",
            c.topic,
            m.data.len(),
            HEADER_BYTES + info.payload_size,
            info.payload_size
        )));
    }
    if let Some(i) = publishers
        .iter()
        .position(|p| p.info().service == info.service)
    {
        return Ok(Ok(i));
    }
    publishers.extend(ports::publishers(transport, &[info.service])?);
    Ok(Ok(publishers.len() - 1))
}

/// Per channel of a file: what it holds and whether this build can replay it.
pub fn info(path: &Path) -> anyhow::Result<serde_json::Value> {
    #[derive(Default)]
    struct Ch {
        encoding: String,
        schema: Option<String>,
        schema_encoding: Option<String>,
        view_of: Option<String>,
        messages: u64,
        first: u64,
        last: u64,
    }
    let mut channels: BTreeMap<String, Ch> = BTreeMap::new();
    let end = read_messages(path, |m| {
        let c = channels
            .entry(m.channel.topic.clone())
            .or_insert_with(|| Ch {
                encoding: m.channel.message_encoding.clone(),
                schema: m.channel.schema.as_ref().map(|s| s.name.clone()),
                schema_encoding: m.channel.schema.as_ref().map(|s| s.encoding.clone()),
                view_of: m.channel.metadata.get(crate::views::VIEW_OF_KEY).cloned(),
                first: m.log_time,
                ..Ch::default()
            });
        c.messages += 1;
        c.first = c.first.min(m.log_time);
        c.last = c.last.max(m.log_time);
        Ok(true)
    })?;
    // Foxglove view channels apart: they are for looking at, not for replay.
    let views: Vec<_> = channels
        .iter()
        .filter(|(_, c)| c.view_of.is_some())
        .map(|(t, c)| {
            json!({"topic": t, "message_encoding": c.encoding, "schema": c.schema,
                "schema_encoding": c.schema_encoding, "view_of": c.view_of,
                "messages": c.messages})
        })
        .collect();
    let list: Vec<_> = channels
        .iter()
        .filter(|(_, c)| c.view_of.is_none())
        .map(|(t, c)| {
            let why = format::incompatibility(t, &c.encoding, c.schema.as_deref());
            json!({"topic": t, "message_encoding": c.encoding, "schema": c.schema,
                "messages": c.messages, "first_log_time_ns": c.first, "last_log_time_ns": c.last,
                "replayable": why.is_none(), "reason": why})
        })
        .collect();
    let first = channels.values().map(|c| c.first).min().unwrap_or(0);
    let last = channels.values().map(|c| c.last).max().unwrap_or(0);
    Ok(json!({
        "file": path, "complete": end.truncated.is_none(), "truncated": end.truncated,
        "messages": end.messages, "duration_s": last.saturating_sub(first) as f64 / 1e9,
        "channels": list, "views": views,
    }))
}

fn header_json(h: &Header) -> serde_json::Value {
    let stages: Vec<_> = h
        .stages()
        .iter()
        .map(|s| {
            json!({"stage": s.stage().map_or("?", |s| s.name()), "received_ns": s.received_ns,
                "published_ns": s.published_ns})
        })
        .collect();
    json!({"seq": h.seq, "capture_ns": h.capture_ns, "stream_id": h.stream_id, "stages": stages})
}

/// The payload's main fields as JSON (all of them for the small event types).
fn payload_json(topic: &str, bytes: &[u8]) -> serde_json::Value {
    use refsense_msgs::raw::copy_payload_from;
    use refsense_msgs::*;
    fn read<T: Topic + Default>(bytes: &[u8]) -> Option<T> {
        let mut v = T::default();
        copy_payload_from(&mut v, bytes).ok().map(|()| v)
    }
    match topic {
        t if t == WhistleEvent::SERVICE => read::<WhistleEvent>(bytes).map(|e| {
            json!({"start_ns": e.start_ns, "end_ns": e.end_ns, "confidence": e.confidence,
                "channel_mask": e.channel_mask, "channels_used": e.channels_used,
                "peak_frequency_hz": e.peak_frequency_hz,
                "kind": e.kind, "onset": e.is_onset()})
        }),
        t if t == GestureEvent::SERVICE => read::<GestureEvent>(bytes).map(|g| {
            json!({"first_frame_ns": g.first_frame_ns, "last_frame_ns": g.last_frame_ns,
                "frames": g.frames, "probability": g.probability,
                "gesture": Gesture::from_code(g.gesture).map_or("?", Gesture::name)})
        }),
        t if t == GameStateDecision::SERVICE => read::<GameStateDecision>(bytes).map(|d| {
            json!({"since_ns": d.since_ns, "expected_gc_confirmation_ns": d.expected_gc_confirmation_ns,
                "confidence": d.confidence,
                "state": GameState::from_code(d.state).map_or("?", GameState::name),
                "gc_state": GameState::from_code(d.gc_state).map_or("?", GameState::name),
                "source": d.source, "supporters_mask": d.supporters_mask})
        }),
        t if t == KeypointSet::SERVICE => read::<KeypointSet>(bytes).map(|k| {
            json!({"frame_seq": k.frame_seq, "roi": k.roi, "probabilities": k.probabilities,
                "frame_gesture": Gesture::from_code(k.frame_gesture).map_or("?", Gesture::name)})
        }),
        // The big ones: the fields at their start, read without copying the samples.
        t if t == AudioChunk::SERVICE && bytes.len() >= 24 => {
            let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4"));
            let u16_at = |o: usize| u16::from_le_bytes(bytes[o..o + 2].try_into().expect("2"));
            let first = u64::from_le_bytes(bytes[16..24].try_into().expect("8"));
            Some(json!({"sample_rate_hz": u32_at(0), "channels": u16_at(4),
                "frames": u32_at(8), "first_frame": first}))
        }
        t if t == Spectrum::SERVICE && bytes.len() >= 32 => {
            let u64_at = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().expect("8"));
            let u16_at = |o: usize| u16::from_le_bytes(bytes[o..o + 2].try_into().expect("2"));
            Some(json!({"frame_index": u64_at(0), "channels": u16_at(20), "start_ns": u64_at(24)}))
        }
        t if t == CameraFrame::SERVICE && bytes.len() >= 24 => {
            let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4"));
            Some(json!({"width": u32_at(0), "height": u32_at(4), "format": u32_at(8),
                "bytes_used": u32_at(16)}))
        }
        _ => None,
    }
    .unwrap_or_else(|| json!({"bytes": bytes.len()}))
}

/// One JSON line per message of `topics` (all when `None`).
pub fn dump(
    path: &Path,
    topics: Option<&[&'static str]>,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<ReadEnd> {
    let end = read_messages(path, |m| {
        let t = m.channel.topic.as_str();
        if topics.is_some_and(|ts| !ts.contains(&t)) {
            return Ok(true);
        }
        let header = (m.channel.message_encoding == format::MESSAGE_ENCODING)
            .then(|| header_from_bytes(&m.data))
            .flatten();
        let line = match header {
            Some(h) => json!({"topic": t, "log_time_ns": m.log_time,
                "publish_time_ns": m.publish_time, "sequence": m.sequence,
                "header": header_json(&h), "payload": payload_json(t, &m.data[HEADER_BYTES..])}),
            None => {
                let mut line = json!({"topic": t, "log_time_ns": m.log_time,
                    "publish_time_ns": m.publish_time, "sequence": m.sequence,
                    "message_encoding": m.channel.message_encoding, "bytes": m.data.len()});
                // The JSON views' messages as they are (events, decisions).
                if m.channel.message_encoding == "json"
                    && let Ok(v) = serde_json::from_slice::<serde_json::Value>(&m.data)
                {
                    line["json"] = v;
                }
                line
            }
        };
        writeln!(out, "{line}").context("writing to stdout")?;
        Ok(true)
    })?;
    Ok(end)
}
