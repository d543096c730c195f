//! `observe live`: the Foxglove views of a running pipeline over the Foxglove WebSocket protocol
//! (the Foxglove SDK's server, subprotocol `foxglove.sdk.v1`), for a laptop on the robot's
//! network: Foxglove's "Open connection" to `ws://<robot>:8765`.
//!
//! Cost: observe is one more zero-copy subscriber; the pipeline's processes do nothing more for
//! it. While no viewer subscribes to any view, observe does not even receive the samples (the
//! transport drops the oldest of its buffer, as for any slow subscriber) and only looks every
//! [`IDLE_POLL`] whether someone subscribed. With viewers, each sample is converted only for
//! the views someone subscribed to (`has_sinks`); the camera view copies the frame once, from
//! shared memory into the WebSocket message.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use foxglove::{ChannelBuilder, PartialMetadata, RawChannel, WebSocketServer};
use refsense_transport::{Transport, Waiter, Wakeable};
use serde::Serialize;

use crate::ports;
use crate::views::{Converter, View, views_of};

/// How often an idle `observe live` (no view subscribed) looks for a subscription.
pub const IDLE_POLL: Duration = Duration::from_millis(100);
/// Messages queued per viewer before the oldest are dropped: a slow viewer must not hold
/// hundreds of camera frames in memory.
pub const BACKLOG: usize = 64;

#[derive(Debug)]
pub struct LiveOptions {
    pub host: String,
    pub port: u16,
    /// Source topics whose views are served.
    pub topics: Vec<&'static str>,
    pub duration: Option<Duration>,
}

#[derive(Debug, Serialize)]
pub struct LiveSummary {
    /// Messages sent per view channel (to all its subscribers at once).
    pub messages: BTreeMap<&'static str, u64>,
    /// Samples per topic that could not be shown.
    pub dropped: BTreeMap<&'static str, u64>,
    /// Seconds during which some view had a subscriber.
    pub active_s: f64,
    pub duration_s: f64,
}

pub fn live(opts: &LiveOptions) -> anyhow::Result<LiveSummary> {
    let views = views_of(&opts.topics);
    anyhow::ensure!(
        !views.is_empty(),
        "--topics {}: none of these topics has a Foxglove view (views: camera/frame, \
         pose/keypoints, audio/spectrum, whistle/event, gesture/event, team/decision)",
        opts.topics.join(",")
    );
    let ctx = foxglove::Context::new();
    let mut channels: Vec<(View, Arc<RawChannel>)> = Vec::new();
    for v in &views {
        let ch = ChannelBuilder::new(v.topic())
            .schema(v.schema())
            .message_encoding(v.message_encoding())
            .metadata(v.channel_metadata())
            .context(&ctx)
            .build_raw()
            .with_context(|| format!("creating the view channel {}", v.topic()))?;
        channels.push((*v, ch));
    }
    // The source topics actually needed by the views (the Log view shares the events' ones).
    let sources: Vec<&'static str> = opts
        .topics
        .iter()
        .copied()
        .filter(|t| views.iter().any(|v| v.sources().contains(t)))
        .collect();
    let transport = Transport::new("observe-live")?;
    let subs = ports::subscribe(&transport, &sources)?;

    let server = WebSocketServer::new()
        .name("refsense observe live")
        .bind(opts.host.clone(), opts.port)
        .message_backlog_size(BACKLOG)
        .context(&ctx)
        .start_blocking()
        .map_err(|e| {
            anyhow::anyhow!(
                "starting the Foxglove WebSocket server on {}:{}: {e}",
                opts.host,
                opts.port
            )
        })?;
    let url = format!("ws://{}:{}", opts.host, server.port());
    println!(
        "{}",
        serde_json::json!({"live": url, "port": server.port(), "topics": sources,
            "views": views.iter().map(|v| v.topic()).collect::<Vec<_>>()})
    );
    std::io::stdout().flush().ok();
    tracing::info!(%url, "serving Foxglove views; open it in Foxglove (Open connection)");

    let started = Instant::now();
    let mut active = Duration::ZERO;
    let mut converter = Converter::new();
    let over = |started: Instant| opts.duration.is_some_and(|d| started.elapsed() >= d);
    let any_sinks =
        |channels: &[(View, Arc<RawChannel>)]| channels.iter().any(|(_, c)| c.has_sinks());
    let mut counts: BTreeMap<View, u64> = BTreeMap::new();
    loop {
        if over(started) {
            break;
        }
        if !any_sinks(&channels) {
            if transport.sleep(IDLE_POLL).is_break() {
                break;
            }
            continue;
        }
        tracing::info!("a viewer subscribed: converting");
        let since = Instant::now();
        let wakeables: Vec<&dyn Wakeable> = subs.iter().map(|s| s.wakeable()).collect();
        Waiter::new()?.run(&wakeables, Some(IDLE_POLL), || -> anyhow::Result<_> {
            for s in &subs {
                let topic = s.info().service;
                s.drain(&mut |h, payload, received_ns| {
                    converter.convert(
                        topic,
                        h,
                        payload,
                        &|v| channels.iter().any(|(cv, c)| *cv == v && c.has_sinks()),
                        &mut |v, bytes| {
                            if let Some((_, c)) = channels.iter().find(|(cv, _)| *cv == v) {
                                c.log_with_meta(
                                    bytes,
                                    PartialMetadata {
                                        log_time: Some(received_ns),
                                    },
                                );
                                *counts.entry(v).or_default() += 1;
                            }
                        },
                    );
                });
            }
            if over(started) || !any_sinks(&channels) {
                return Ok(core::ops::ControlFlow::Break(()));
            }
            Ok(core::ops::ControlFlow::Continue(()))
        })?;
        active += since.elapsed();
        if refsense_transport::shutdown_requested() {
            break;
        }
        tracing::info!("no viewer subscribed: idle");
    }
    server.stop().wait_blocking();
    Ok(LiveSummary {
        messages: channels
            .iter()
            .map(|(v, _)| (v.topic(), counts.get(v).copied().unwrap_or(0)))
            .collect(),
        dropped: converter.dropped().clone(),
        active_s: (active.as_secs_f64() * 100.0).round() / 100.0,
        duration_s: (started.elapsed().as_secs_f64() * 100.0).round() / 100.0,
    })
}
