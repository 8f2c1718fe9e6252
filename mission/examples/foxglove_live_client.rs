//! A headless Foxglove WebSocket client for `--live`: connects to ADDR (retrying for up to
//! 60 s while the server starts), subscribes to every advertised channel, and when the server
//! closes prints the messages and bytes received per topic, the clock frames, and the largest
//! gap between two messages.
//!
//! ```sh
//! cargo run --release -p contextslam-mission --features live --example foxglove_live_client -- 127.0.0.1:8765
//! ```

use contextslam_mission::foxglove_live::tungstenite::{self, Message};
use contextslam_mission::foxglove_live::{DEFAULT_ADDR, ServerFrame, connect, decode_server_frame};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

fn main() -> Result<(), String> {
    let addr = std::env::args()
        .nth(1)
        .unwrap_or_else(|| DEFAULT_ADDR.to_owned());
    let mut ws = connect(&addr, Duration::from_secs(60)).map_err(|e| e.to_string())?;
    let mut topics: BTreeMap<u64, String> = BTreeMap::new();
    let mut received: BTreeMap<String, (u64, u64)> = BTreeMap::new();
    let (mut clock, mut last, mut max_gap) = (0u64, None::<Instant>, Duration::ZERO);
    let t0 = Instant::now();
    loop {
        let message = match ws.read() {
            Ok(m) => m,
            Err(tungstenite::Error::ConnectionClosed) => break,
            Err(e) => return Err(format!("reading from {addr}: {e}")),
        };
        match message {
            Message::Text(t) => {
                let v: serde_json::Value =
                    serde_json::from_str(t.as_str()).map_err(|e| format!("not JSON: {e}"))?;
                match v["op"].as_str() {
                    Some("advertise") => {
                        let mut subscriptions = Vec::new();
                        for c in v["channels"].as_array().into_iter().flatten() {
                            if let (Some(id), Some(topic)) = (c["id"].as_u64(), c["topic"].as_str())
                            {
                                topics.insert(id, topic.to_owned());
                                subscriptions.push(serde_json::json!({"id": id, "channelId": id}));
                            }
                        }
                        let op =
                            serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
                        ws.send(Message::text(op.to_string()))
                            .map_err(|e| format!("subscribing: {e}"))?;
                    }
                    Some("serverInfo") => println!("server: {v}"),
                    _ => println!("{v}"),
                }
            }
            Message::Binary(b) => match decode_server_frame(&b) {
                Some(ServerFrame::Message {
                    subscription,
                    payload,
                    ..
                }) => {
                    let topic = topics
                        .get(&u64::from(subscription))
                        .cloned()
                        .unwrap_or_else(|| format!("subscription {subscription}"));
                    let e = received.entry(topic).or_default();
                    e.0 += 1;
                    e.1 += payload.len() as u64;
                    let now = Instant::now();
                    if let Some(l) = last {
                        max_gap = max_gap.max(now - l);
                    }
                    last = Some(now);
                }
                Some(ServerFrame::Time(_)) => clock += 1,
                None => println!("an unknown binary frame ({} bytes)", b.len()),
            },
            Message::Close(_) => {}
            _ => {}
        }
    }
    let (mut n, mut bytes) = (0, 0);
    for (topic, (count, size)) in &received {
        println!(
            "{topic:12} {count:7} messages {:9.1} kB",
            *size as f64 / 1e3
        );
        n += count;
        bytes += size;
    }
    println!(
        "{n} messages, {:.1} MB, {clock} clock frames in {:.1} s; largest gap between messages {:.0} ms",
        bytes as f64 / 1e6,
        t0.elapsed().as_secs_f64(),
        max_gap.as_secs_f64() * 1e3
    );
    Ok(())
}
