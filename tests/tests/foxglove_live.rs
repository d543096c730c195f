//! `observe live` serves the pipeline's Foxglove views over the Foxglove WebSocket protocol: a
//! client (tungstenite, subprotocol `foxglove.sdk.v1`) gets `serverInfo` and the `advertise` of
//! the view channels with their schemas, subscribes, and receives `messageData` (opcode 0x01)
//! for a camera frame of a running `capture --images` (a `foxglove.RawImage`, decoded here
//! with a protobuf field walker of its own) and for a whistle event (JSON) published by this
//! test standing in for whistle-inference.

mod foxglove;

use std::collections::HashMap;
use std::io::{BufRead as _, BufReader};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use foxglove::{Events, images};
use refsense_tests::{Proc, isolate};
use refsense_transport::Transport;
use serde_json::{Value, json};
use tungstenite::client::IntoClientRequest as _;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// The protobuf fields of a message: field number -> (varint/fixed value, or bytes).
fn protobuf_fields(mut b: &[u8]) -> HashMap<u32, Vec<u8>> {
    fn varint(b: &mut &[u8]) -> u64 {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let (byte, rest) = b.split_first().expect("truncated varint");
            *b = rest;
            v |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                break;
            }
        }
        v
    }
    let mut out = HashMap::new();
    while !b.is_empty() {
        let key = varint(&mut b);
        let (field, wire) = ((key >> 3) as u32, key & 7);
        let value = match wire {
            0 => varint(&mut b).to_le_bytes().to_vec(),
            1 => {
                let (v, rest) = b.split_at(8);
                b = rest;
                v.to_vec()
            }
            2 => {
                let n = varint(&mut b) as usize;
                let (v, rest) = b.split_at(n);
                b = rest;
                v.to_vec()
            }
            5 => {
                let (v, rest) = b.split_at(4);
                b = rest;
                v.to_vec()
            }
            w => panic!("wire type {w} in field {field}"),
        };
        out.insert(field, value);
    }
    out
}

fn fixed32(f: &HashMap<u32, Vec<u8>>, n: u32) -> u32 {
    u32::from_le_bytes(f[&n][..4].try_into().unwrap())
}

type Ws = WebSocket<MaybeTlsStream<TcpStream>>;

/// The next text message's JSON, within `deadline`.
fn next_text(ws: &mut Ws, deadline: Instant) -> Value {
    loop {
        assert!(Instant::now() < deadline, "no text message in time");
        match ws.read() {
            Ok(Message::Text(t)) => return serde_json::from_str(t.as_str()).unwrap(),
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => panic!("websocket: {e}"),
        }
    }
}

#[test]
fn a_viewer_receives_camera_frames_and_events_over_the_foxglove_protocol() {
    isolate("foxlive");
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("images");
    images(&frames, 1);

    let mut live = Proc::start("observe", &["live", "--port", "0", "--duration", "120"]);
    let mut live_out = BufReader::new(live.child.stdout.take().unwrap());
    let mut line = String::new();
    live_out.read_line(&mut line).unwrap();
    let ready: Value = serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line:?}"));
    let port = ready["port"].as_u64().expect("port") as u16;
    assert!(port > 0, "{ready}");

    let _capture = Proc::start(
        "capture",
        &[
            "--images",
            frames.to_str().unwrap(),
            "--fps",
            "10",
            "--loop",
            "--camera-format",
            "rgb",
        ],
    );
    let transport = Transport::new("foxglove-live-test").unwrap();
    let mut events = Events::new(&transport);

    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, response) = tungstenite::connect(request).expect("connect to observe live");
    assert_eq!(
        response
            .headers()
            .get("Sec-WebSocket-Protocol")
            .map(|v| v.to_str().unwrap()),
        Some("foxglove.sdk.v1")
    );
    if let MaybeTlsStream::Plain(s) = ws.get_mut() {
        s.set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
    }
    let deadline = Instant::now() + Duration::from_secs(30);
    let info = next_text(&mut ws, deadline);
    assert_eq!(info["op"], "serverInfo", "{info}");

    // Advertisements (one or more messages) until both channels are known.
    let mut advertised: HashMap<String, Value> = HashMap::new();
    while !(advertised.contains_key("/foxglove/camera")
        && advertised.contains_key("/foxglove/whistle"))
    {
        let m = next_text(&mut ws, deadline);
        if m["op"] == "advertise" {
            for c in m["channels"].as_array().unwrap() {
                advertised.insert(c["topic"].as_str().unwrap().to_string(), c.clone());
            }
        }
    }
    let camera = &advertised["/foxglove/camera"];
    assert_eq!(camera["schemaName"], "foxglove.RawImage", "{camera}");
    assert_eq!(camera["encoding"], "protobuf", "{camera}");
    let whistle = &advertised["/foxglove/whistle"];
    assert_eq!(whistle["encoding"], "json", "{whistle}");
    assert_eq!(whistle["schemaEncoding"], "jsonschema", "{whistle}");
    let schema: Value = serde_json::from_str(whistle["schema"].as_str().unwrap()).unwrap();
    assert_eq!(
        schema["properties"]["kind"]["enum"],
        json!(["onset", "whole"])
    );

    ws.send(Message::text(
        json!({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": camera["id"]},
            {"id": 2, "channelId": whistle["id"]},
        ]})
        .to_string(),
    ))
    .unwrap();

    let (mut image, mut event) = (None, None);
    let mut last_whistle = Instant::now() - Duration::from_secs(1);
    while image.is_none() || event.is_none() {
        assert!(
            Instant::now() < deadline,
            "camera frame {} and whistle event {} received within 30 s",
            image.is_some(),
            event.is_some()
        );
        // observe may take a moment to see the subscription: publish until one arrives.
        if event.is_none() && last_whistle.elapsed() > Duration::from_millis(200) {
            events.whistle();
            last_whistle = Instant::now();
        }
        let data = match ws.read() {
            Ok(Message::Binary(b)) => b,
            Ok(_) => continue,
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue;
            }
            Err(e) => panic!("websocket: {e}"),
        };
        assert_eq!(data[0], 0x01, "messageData opcode");
        let sub = u32::from_le_bytes(data[1..5].try_into().unwrap());
        let log_time = u64::from_le_bytes(data[5..13].try_into().unwrap());
        assert!(log_time > 0);
        let payload = &data[13..];
        match sub {
            1 => image = Some(protobuf_fields(payload)),
            2 => event = Some(serde_json::from_slice::<Value>(payload).unwrap()),
            s => panic!("data for subscription {s}, which does not exist"),
        }
    }
    let image = image.unwrap();
    // capture fits the test image (360x640) into 640x480, keeping its aspect ratio.
    let (width, height) = (fixed32(&image, 2), fixed32(&image, 3));
    // PNG: the IHDR chunk's width and height, big-endian, at bytes 16..24.
    let png = std::fs::read(frames.join("frame000.png")).unwrap();
    let be = |o: usize| u32::from_be_bytes(png[o..o + 4].try_into().unwrap());
    let png = (be(16), be(20));
    assert!(
        width <= 640 && height <= 480 && (width == 640 || height == 480),
        "{width}x{height} fits 640x480"
    );
    let aspect = |w: u32, h: u32| f64::from(w) / f64::from(h);
    assert!(
        (aspect(width, height) - aspect(png.0, png.1)).abs() < 0.01,
        "{width}x{height}, source {png:?}"
    );
    assert_eq!(image[&4], b"rgb8", "encoding");
    assert_eq!(fixed32(&image, 5), width * 3, "step");
    assert_eq!(image[&6].len(), (width * height * 3) as usize, "pixels");
    assert_eq!(image[&7], b"camera", "frame_id");
    let event = event.unwrap();
    assert_eq!(event["kind"], "whole", "{event}");
    assert_eq!(event["peak_frequency_hz"], 3150.0, "{event}");

    ws.close(None).ok();
    drop(ws);
    live.terminate();
    assert!(live.wait(Duration::from_secs(10)).success());
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut live_out, &mut rest).unwrap();
    let summary: Value = serde_json::from_str(rest.trim()).unwrap();
    assert!(
        summary["messages"]["/foxglove/camera"].as_u64().unwrap() > 0,
        "{summary}"
    );
    assert!(
        summary["dropped"].as_object().unwrap().is_empty(),
        "{summary}"
    );
    // Nobody subscribed to the spectrogram (and nothing published spectra): nothing sent.
    assert_eq!(summary["messages"]["/foxglove/spectrogram"], 0, "{summary}");
}
