//! `observe record`: topics -> MCAP. Complete chunks are flushed every second, so a recorder
//! killed hard leaves a file readable up to the last flush; SIGINT/SIGTERM or the end of
//! `--duration` write the summary and the file is complete.
//!
//! Beside each topic's raw channel (what `replay` reads) the recorder writes the topic's
//! Foxglove views (`crate::views`: `/foxglove/camera`, ...), so Foxglove shows the file as it
//! is; `--no-views` leaves them out (the camera view doubles the size of a camera recording).

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use mcap::records::MessageHeader;
use refsense_msgs::raw::header_bytes;
use refsense_transport::{Transport, Waiter, Wakeable};
use serde::Serialize;

use crate::format::{self, PROFILE};
use crate::ports::{self, AnySubscriber};
use crate::views::{self, Converter, View};

#[derive(Debug)]
pub struct RecordOptions {
    pub out: PathBuf,
    pub topics: Vec<&'static str>,
    pub duration: Option<Duration>,
    pub compress: bool,
    /// Write the Foxglove view channels too.
    pub views: bool,
}

#[derive(Debug, Serialize)]
pub struct RecordSummary {
    pub file: PathBuf,
    pub messages: BTreeMap<&'static str, u64>,
    /// Samples the recorder's subscribers missed (sequence gaps).
    pub lost: BTreeMap<&'static str, u64>,
    pub duration_s: f64,
    pub bytes: u64,
    /// Messages per Foxglove view channel.
    pub views: BTreeMap<&'static str, u64>,
    /// Samples per topic that could not be shown in their view (still recorded raw).
    pub view_dropped: BTreeMap<&'static str, u64>,
}

fn mcap_err(path: &Path) -> impl Fn(mcap::McapError) -> anyhow::Error + '_ {
    move |e| anyhow::anyhow!("writing MCAP {}: {e}", path.display())
}

type McapWriter = mcap::Writer<std::io::BufWriter<std::fs::File>>;

fn open_writer(opts: &RecordOptions) -> anyhow::Result<McapWriter> {
    let path = &opts.out;
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let write_options = mcap::WriteOptions::new()
        .profile(PROFILE)
        .compression(opts.compress.then_some(mcap::Compression::Lz4));
    mcap::Writer::with_options(std::io::BufWriter::new(file), write_options).map_err(mcap_err(path))
}

/// One MCAP channel per subscribed topic, carrying its raw samples; ids in `subs`' order.
fn raw_channels(
    writer: &mut McapWriter,
    subs: &[Box<dyn AnySubscriber>],
    path: &Path,
) -> anyhow::Result<Vec<u16>> {
    let mut channels = Vec::new();
    for s in subs {
        let info = s.info();
        let (name, data) = format::schema(info);
        let schema = writer
            .add_schema(&name, format::SCHEMA_ENCODING, &data)
            .map_err(mcap_err(path))?;
        let channel = writer
            .add_channel(
                schema,
                info.service,
                format::MESSAGE_ENCODING,
                &format::channel_metadata(info),
            )
            .map_err(mcap_err(path))?;
        channels.push(channel);
    }
    Ok(channels)
}

/// Per recorded view: its MCAP channel id and message count (0).
fn view_channels(
    writer: &mut McapWriter,
    views: &[View],
    path: &Path,
) -> anyhow::Result<BTreeMap<View, (u16, u64)>> {
    let mut channels = BTreeMap::new();
    for v in views {
        let schema = v.schema();
        let schema_id = writer
            .add_schema(&schema.name, &schema.encoding, &schema.data)
            .map_err(mcap_err(path))?;
        let channel = writer
            .add_channel(
                schema_id,
                v.topic(),
                v.message_encoding(),
                &v.channel_metadata(),
            )
            .map_err(mcap_err(path))?;
        channels.insert(*v, (channel, 0));
    }
    Ok(channels)
}

/// The recording's metadata record: clocks, start times, prefix, topics and views.
fn write_start_metadata(
    writer: &mut McapWriter,
    opts: &RecordOptions,
    views: &[View],
) -> anyhow::Result<()> {
    let started_ns = refsense_msgs::monotonic_ns();
    let unix_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let view_names: Vec<&str> = views.iter().map(|v| v.topic()).collect();
    writer
        .write_metadata(&mcap::records::Metadata {
            name: "refsense".into(),
            metadata: BTreeMap::from([
                (
                    "clock".into(),
                    "CLOCK_MONOTONIC ns (log_time = receive by the recorder, publish_time = \
                     the last stage's publish)"
                        .into(),
                ),
                ("started_monotonic_ns".into(), started_ns.to_string()),
                ("started_unix_ns".into(), unix_ns.to_string()),
                ("iceoryx_prefix".into(), crate::procs::own_prefix()),
                ("topics".into(), opts.topics.join(",")),
                ("views".into(), view_names.join(",")),
            ]),
        })
        .map_err(mcap_err(&opts.out))?;
    writer.flush().map_err(mcap_err(&opts.out))
}

pub fn record(opts: &RecordOptions) -> anyhow::Result<RecordSummary> {
    let path = &opts.out;
    let mut writer = open_writer(opts)?;
    let transport = Transport::new("observe-record")?;
    let subs = ports::subscribe(&transport, &opts.topics)?;
    let channels = raw_channels(&mut writer, &subs, path)?;
    let view_list = if opts.views {
        views::views_of(&opts.topics)
    } else {
        Vec::new()
    };
    let mut view_channels = view_channels(&mut writer, &view_list, path)?;
    let mut converter = Converter::new();
    write_start_metadata(&mut writer, opts, &view_list)?;

    println!(
        "{}",
        serde_json::json!({"recording": path, "topics": opts.topics,
            "views": view_list.iter().map(|v| v.topic()).collect::<Vec<_>>()})
    );
    std::io::stdout().flush().ok();
    tracing::info!(file = %path.display(), topics = ?opts.topics, "recording");

    let mut counts = vec![0u64; subs.len()];
    let mut buf = Vec::new();
    let mut last_flush = Instant::now();
    let started = Instant::now();
    let sources: Vec<&dyn Wakeable> = subs.iter().map(|s| s.wakeable()).collect();
    let mut result: anyhow::Result<()> = Ok(());
    Waiter::new()?.run(
        &sources,
        Some(Duration::from_millis(100)),
        || -> anyhow::Result<_> {
            for (i, s) in subs.iter().enumerate() {
                let topic = s.info().service;
                s.drain(&mut |h, payload, received_ns| {
                    if result.is_err() {
                        return;
                    }
                    buf.clear();
                    buf.extend_from_slice(header_bytes(h));
                    buf.extend_from_slice(payload);
                    let publish_time = h.stages().last().map_or(h.capture_ns, |s| s.published_ns);
                    let header = MessageHeader {
                        channel_id: channels[i],
                        sequence: h.seq as u32,
                        log_time: received_ns,
                        publish_time,
                    };
                    match writer.write_to_known_channel(&header, &buf) {
                        Ok(()) => counts[i] += 1,
                        Err(e) => result = Err(mcap_err(path)(e)),
                    }
                    if view_channels.is_empty() || result.is_err() {
                        return;
                    }
                    converter.convert(
                        topic,
                        h,
                        payload,
                        &|v| view_list.contains(&v),
                        &mut |v, bytes| {
                            let Some((channel_id, n)) = view_channels.get_mut(&v) else {
                                return;
                            };
                            let header = MessageHeader {
                                channel_id: *channel_id,
                                sequence: *n as u32,
                                log_time: received_ns,
                                publish_time,
                            };
                            match writer.write_to_known_channel(&header, bytes) {
                                Ok(()) => *n += 1,
                                Err(e) => result = Err(mcap_err(path)(e)),
                            }
                        },
                    );
                });
            }
            if result.is_err() {
                return Ok(core::ops::ControlFlow::Break(()));
            }
            if last_flush.elapsed() >= Duration::from_secs(1) {
                writer.flush().map_err(mcap_err(path))?;
                last_flush = Instant::now();
            }
            if opts.duration.is_some_and(|d| started.elapsed() >= d) {
                return Ok(core::ops::ControlFlow::Break(()));
            }
            Ok(core::ops::ControlFlow::Continue(()))
        },
    )?;
    result?;
    writer.finish().map_err(mcap_err(path))?;
    drop(writer);
    let bytes = std::fs::metadata(path).map_or(0, |m| m.len());
    Ok(RecordSummary {
        file: path.clone(),
        messages: subs
            .iter()
            .zip(&counts)
            .map(|(s, n)| (s.info().service, *n))
            .collect(),
        lost: subs.iter().map(|s| (s.info().service, s.lost())).collect(),
        duration_s: (started.elapsed().as_secs_f64() * 100.0).round() / 100.0,
        bytes,
        views: view_channels
            .iter()
            .map(|(v, (_, n))| (v.topic(), *n))
            .collect(),
        view_dropped: converter.dropped().clone(),
    })
}
