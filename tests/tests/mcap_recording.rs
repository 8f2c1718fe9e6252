//! Seeing what the robot saw (issue 7): `contextslam search --record FILE.mcap` writes an MCAP
//! file of JSON messages with Foxglove's schemas. A short search in the store is recorded and
//! read back with the `mcap` crate's reader: the channels and their schemas, the number of
//! messages against what the mission loop did (its trace and its scan count), time order, and
//! the content of a scan and of a map.

use contextslam_mission::mcap_recording::mcap::{self, MessageStream, Summary};
use contextslam_mission::mcap_recording::serde_json::{self, Value};
use contextslam_mission::mcap_recording::{
    MAP_PERIOD_US, OCCUPANCY_FREE, OCCUPANCY_OCCUPIED, OCCUPANCY_UNKNOWN,
};
use contextslam_mission::search::search_command::{SearchOptions, SearchRun, run_search};
use contextslam_mission::sim_run::load_sim_config;
use contextslam_tests::committed_settings;
use std::collections::{BTreeMap, BTreeSet};

/// Simulated seconds of the recorded search: long enough for a map, aisles and a plan.
const SECONDS: f64 = 30.0;

/// Standard base64 decoding (RFC 4648 §4), the encoding of the grid's bytes in JSON.
fn decode_base64(text: &str) -> Vec<u8> {
    let value = |c: u8| -> u32 {
        match c {
            b'A'..=b'Z' => u32::from(c - b'A'),
            b'a'..=b'z' => u32::from(c - b'a') + 26,
            b'0'..=b'9' => u32::from(c - b'0') + 52,
            b'+' => 62,
            b'/' => 63,
            _ => panic!("not base64: {c:?}"),
        }
    };
    let bytes = text.as_bytes();
    assert_eq!(bytes.len() % 4, 0, "base64 comes in groups of four");
    let mut out = Vec::with_capacity(bytes.len() / 4 * 3);
    for group in bytes.chunks(4) {
        let pad = group.iter().rev().take_while(|&&c| c == b'=').count();
        let n = group[..4 - pad]
            .iter()
            .enumerate()
            .fold(0u32, |n, (i, &c)| n | (value(c) << (18 - 6 * i)));
        out.extend_from_slice(&n.to_be_bytes()[1..4 - pad]);
    }
    out
}

struct Recorded {
    run: SearchRun,
    bytes: Vec<u8>,
}

fn options() -> SearchOptions {
    SearchOptions {
        // Shoppers, so the leg detector has people to report.
        people: Some(4),
        max_seconds: SECONDS,
        ..SearchOptions::default()
    }
}

fn record() -> Recorded {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let options = SearchOptions {
        record: Some(path.clone()),
        ..options()
    };
    let run = run_search(&committed_settings(), &options).expect("the search runs");
    let bytes = std::fs::read(&path).expect("the recording is at the destination");
    // Only the recording is left in the directory: its temporary file was renamed.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    Recorded { run, bytes }
}

#[test]
fn a_recorded_search_holds_what_the_loop_saw_and_did() {
    let Recorded { run, bytes } = record();
    let recorded = run.recording.as_ref().expect("a recording was asked for");
    assert!(recorded.live.is_none());
    let summary = recorded.file.as_ref().expect("a file was asked for");
    assert_eq!(summary.bytes, bytes.len() as u64);

    // The channels, each with its Foxglove schema in JSON schema form and JSON messages.
    let expected: BTreeMap<&str, &str> = [
        ("/scan", "foxglove.LaserScan"),
        ("/map", "foxglove.Grid"),
        ("/tf", "foxglove.FrameTransform"),
        ("/trajectory", "foxglove.PosesInFrame"),
        ("/truth", "foxglove.PosesInFrame"),
        ("/plan", "foxglove.PosesInFrame"),
        ("/landmarks", "foxglove.SceneUpdate"),
        ("/aisles", "foxglove.SceneUpdate"),
        ("/people", "foxglove.SceneUpdate"),
        ("/state", "contextslam.State"),
    ]
    .into_iter()
    .collect();
    let file_summary = Summary::read(&bytes)
        .expect("the summary section reads")
        .expect("the file has a summary section");
    let channels: BTreeMap<String, (String, String, String)> = file_summary
        .channels
        .values()
        .map(|c| {
            let schema = c.schema.as_ref().expect("every channel has a schema");
            (
                c.topic.clone(),
                (
                    schema.name.clone(),
                    schema.encoding.clone(),
                    c.message_encoding.clone(),
                ),
            )
        })
        .collect();
    let topics: BTreeSet<&str> = channels.keys().map(String::as_str).collect();
    assert_eq!(topics, expected.keys().copied().collect(), "{channels:?}");
    for (topic, (schema, schema_encoding, encoding)) in &channels {
        assert_eq!(expected[topic.as_str()], schema, "{topic}");
        assert_eq!(schema_encoding, "jsonschema", "{topic}");
        assert_eq!(encoding, "json", "{topic}");
    }
    for schema in file_summary.schemas.values() {
        let text: Value = serde_json::from_slice(&schema.data).expect("a schema is JSON");
        assert_eq!(text["type"], "object", "{}", schema.name);
        assert_eq!(text["title"], schema.name.as_str());
    }

    // Every message, in file order.
    let messages: Vec<mcap::Message<'static>> = MessageStream::new(&bytes)
        .expect("the file reads")
        .collect::<Result<_, _>>()
        .expect("every message reads");
    let mut by_topic: BTreeMap<&str, Vec<&mcap::Message<'static>>> = BTreeMap::new();
    for m in &messages {
        by_topic
            .entry(m.channel.topic.as_str())
            .or_default()
            .push(m);
    }
    let count = |topic: &str| by_topic.get(topic).map_or(0, Vec::len);
    for m in &messages {
        let _: Value = serde_json::from_slice(&m.data)
            .unwrap_or_else(|e| panic!("{} message is not JSON: {e}", m.channel.topic));
    }
    let stats = file_summary.stats.as_ref().expect("statistics are written");
    assert_eq!(stats.message_count, messages.len() as u64);
    assert_eq!(
        summary.messages.values().sum::<u64>(),
        messages.len() as u64
    );

    // Counts against what the loop did.
    let ticks = run.trace.len();
    assert!(ticks as f64 >= SECONDS * 10.0 - 1.0, "{ticks} ticks");
    assert_eq!(count("/tf"), ticks, "one transform per tick");
    assert_eq!(count("/scan") as u64, run.scans, "every scan the loop took");
    // The lidar runs at the tick's rate.
    assert!(run.scans.abs_diff(ticks as u64) <= 1, "{} scans", run.scans);
    let with_people = run.trace.iter().filter(|r| r.people > 0).count();
    assert!(with_people > 0, "the shoppers were never seen");
    assert_eq!(count("/people"), with_people, "one per tick with people");
    let state_changes = 1 + run
        .trace
        .windows(2)
        .filter(|w| w[0].state != w[1].state)
        .count();
    assert_eq!(count("/state"), state_changes);
    assert_eq!(count("/trajectory"), 1);
    assert_eq!(count("/truth"), 1);
    assert!(count("/plan") >= 1 && count("/aisles") >= 1 && count("/landmarks") >= 1);
    // At most one map a second, and one at least every few seconds while mapping.
    let maps = count("/map");
    assert!(maps >= 5 && maps as f64 <= SECONDS + 1.0, "{maps} maps");
    assert!(
        count("/landmarks") <= maps,
        "landmarks go with a recorded map"
    );

    // Time order: each channel's log times never go back (the scans' strictly forward), and
    // every message lies within the mission's time.
    let end_ns = (run.report.total_time_s * 1e9).round() as u64;
    for (topic, list) in &by_topic {
        for w in list.windows(2) {
            assert!(w[0].log_time <= w[1].log_time, "{topic} goes back in time");
            if *topic == "/scan" {
                assert!(w[0].log_time < w[1].log_time, "two scans at one time");
            }
            if *topic == "/map" {
                assert!(
                    w[1].log_time - w[0].log_time >= MAP_PERIOD_US as u64 * 1000,
                    "two maps within a second"
                );
            }
        }
        assert!(list.iter().all(|m| m.log_time <= end_ns), "{topic}");
    }
    assert_eq!(stats.message_end_time, end_ns, "the true path closes it");

    // The estimated path's poses are the loop's, in order.
    let trajectory: Value = serde_json::from_slice(&by_topic["/trajectory"][0].data).unwrap();
    let poses = trajectory["poses"].as_array().unwrap();
    assert_eq!(poses.len(), ticks);
    let last = &run.trace[ticks - 1];
    let x = poses[ticks - 1]["position"]["x"].as_f64().unwrap();
    assert!((x - f64::from(last.x)).abs() < 1e-6, "{x} vs {}", last.x);

    // A scan: the lidar's beams over its field of view, in base_link, at its stamp.
    let lidar = load_sim_config(None).unwrap().lidar;
    let m = by_topic["/scan"][run.scans as usize / 2];
    let scan: Value = serde_json::from_slice(&m.data).unwrap();
    assert_eq!(scan["frame_id"], "base_link");
    let ranges = scan["ranges"].as_array().unwrap();
    assert_eq!(ranges.len(), lidar.beams);
    let span = scan["end_angle"].as_f64().unwrap() - scan["start_angle"].as_f64().unwrap();
    let increment = f64::from(lidar.fov) / lidar.beams as f64;
    assert!(
        (span - increment * (lidar.beams - 1) as f64).abs() < 1e-4,
        "{span}"
    );
    let hits = ranges
        .iter()
        .map(|r| r.as_f64().unwrap())
        .filter(|&r| r > 0.0)
        .inspect(|&r| assert!(r <= f64::from(lidar.max_range)))
        .count();
    assert!(
        hits > lidar.beams / 2,
        "a scan in a store sees its walls: {hits}"
    );
    let stamp = &scan["timestamp"];
    let stamp_ns = stamp["sec"].as_u64().unwrap() * 1_000_000_000 + stamp["nsec"].as_u64().unwrap();
    assert_eq!(stamp_ns, m.log_time);

    // A map: one uint8 occupancy field per cell, in the map frame, with free and occupied
    // cells.
    let grid: Value = serde_json::from_slice(&by_topic["/map"][maps - 1].data).unwrap();
    assert_eq!(grid["frame_id"], "map");
    let columns = grid["column_count"].as_u64().unwrap() as usize;
    assert_eq!(grid["row_stride"].as_u64().unwrap() as usize, columns);
    assert_eq!(grid["cell_stride"], 1);
    assert_eq!(grid["fields"].as_array().unwrap().len(), 1);
    assert_eq!(grid["fields"][0]["name"], "occupancy");
    assert_eq!(grid["fields"][0]["type"], 1, "UINT8");
    let cell = grid["cell_size"]["x"].as_f64().unwrap();
    let resolution = f64::from(committed_settings().slam.grid.resolution_m);
    assert!(cell >= resolution - 1e-9, "{cell}");
    let data = decode_base64(grid["data"].as_str().unwrap());
    assert!(columns > 0 && data.len().is_multiple_of(columns) && data.len() > columns);
    let share = |v: u8| data.iter().filter(|&&c| c == v).count() as f64 / data.len() as f64;
    assert!(
        data.iter()
            .all(|c| [OCCUPANCY_FREE, OCCUPANCY_UNKNOWN, OCCUPANCY_OCCUPIED].contains(c))
    );
    assert!(share(OCCUPANCY_FREE) > 0.05, "{}", share(OCCUPANCY_FREE));
    assert!(
        share(OCCUPANCY_OCCUPIED) > 0.001,
        "{}",
        share(OCCUPANCY_OCCUPIED)
    );
}

/// The recorder only observes: the same search without it drives the same way.
#[test]
fn recording_does_not_change_the_mission() {
    let recorded = record().run;
    let plain = run_search(&committed_settings(), &options()).expect("the search runs");
    assert!(plain.recording.is_none());
    assert_eq!(plain.scans, recorded.scans);
    assert_eq!(plain.estimate, recorded.estimate);
    let rows = |run: &SearchRun| serde_json::to_value(&run.trace).unwrap();
    assert_eq!(rows(&plain), rows(&recorded));
}

/// `search --realtime` (for watching `--live`) keeps simulated time behind the wall clock and
/// changes nothing else: the same 5 s search paced and unpaced drive the same way.
#[test]
fn pacing_to_the_wall_clock_changes_nothing_but_the_wall_time() {
    let short = SearchOptions {
        max_seconds: 5.0,
        ..options()
    };
    let plain = run_search(&committed_settings(), &short).expect("the search runs");
    let t0 = std::time::Instant::now();
    let paced = run_search(
        &committed_settings(),
        &SearchOptions {
            realtime: true,
            ..short.clone()
        },
    )
    .expect("the paced search runs");
    let wall = t0.elapsed().as_secs_f64();
    let simulated = paced.trace.len() as f64 * 0.1;
    assert!(simulated >= 4.9, "{simulated} s simulated");
    assert!(
        wall >= simulated - 0.1,
        "{wall} s of wall time for {simulated} s"
    );
    assert_eq!(plain.estimate, paced.estimate);
    let rows = |run: &SearchRun| serde_json::to_value(&run.trace).unwrap();
    assert_eq!(rows(&plain), rows(&paced));
}

/// `contextslam map --record`: the first 6 000 lines of the Intel log mapped and recorded. The
/// file holds one `/scan` and one `/tf` per reading, a map every 10 s of log (at most) that
/// matches the last one's shape, and the final trajectory with one pose per reading; the
/// mapping's outputs are those of the same replay unrecorded.
#[test]
fn a_recorded_map_holds_every_scan_pose_and_the_growing_map() {
    use contextslam_mission::log_replay::ReplayOptions;
    use contextslam_mission::map_command::{MAP_RECORD_PERIOD_US, MapSource, run_map_source};
    use std::io::{BufRead, Write};
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("intel-head.clf");
    {
        let full = std::fs::File::open(contextslam_tests::shared_data("intel/intel.clf"))
            .expect("../shared/data holds the Intel log");
        let mut head = std::fs::File::create(&log).unwrap();
        for line in std::io::BufReader::new(full).lines().take(6000) {
            writeln!(head, "{}", line.unwrap()).unwrap();
        }
    }
    let settings = committed_settings();
    let options = ReplayOptions::default();
    let file = dir.path().join("map.mcap");
    let (replay, stats, summary) = run_map_source(
        MapSource::Carmen(&log),
        &dir.path().join("recorded"),
        &settings,
        &options,
        Some(&file),
        None,
    )
    .expect("maps and records");
    let (plain, plain_stats, none) = run_map_source(
        MapSource::Carmen(&log),
        &dir.path().join("plain"),
        &settings,
        &options,
        None,
        None,
    )
    .expect("maps");
    assert!(none.is_none());
    assert_eq!(
        replay.trajectory, plain.trajectory,
        "recording changed the map"
    );
    assert_eq!(stats.readings, plain_stats.readings);
    let summary = summary
        .and_then(|r| r.file)
        .expect("a recording was asked for");
    let bytes = std::fs::read(&file).expect("the recording is at the destination");
    assert_eq!(summary.bytes, bytes.len() as u64);

    let messages: Vec<mcap::Message<'static>> = MessageStream::new(&bytes)
        .expect("the file reads")
        .collect::<Result<_, _>>()
        .expect("every message reads");
    let of = |topic: &str| -> Vec<&mcap::Message<'static>> {
        messages
            .iter()
            .filter(|m| m.channel.topic == topic)
            .collect()
    };
    let topics: BTreeSet<&str> = messages.iter().map(|m| m.channel.topic.as_str()).collect();
    assert_eq!(
        topics,
        ["/scan", "/tf", "/map", "/landmarks", "/trajectory"]
            .into_iter()
            .filter(|t| *t != "/landmarks" || !of("/landmarks").is_empty())
            .collect()
    );
    let readings = replay.trajectory.len();
    assert!(readings > 1000, "{readings} readings");
    assert_eq!(of("/scan").len(), readings);
    assert_eq!(of("/tf").len(), readings);
    let maps = of("/map");
    let span_us = (replay.log_seconds * 1e6) as i64;
    assert!(
        !maps.is_empty() && maps.len() as i64 <= span_us / MAP_RECORD_PERIOD_US + 1,
        "{} maps over {span_us} µs",
        maps.len()
    );
    for pair in maps.windows(2) {
        assert!(pair[1].log_time - pair[0].log_time >= MAP_RECORD_PERIOD_US as u64 * 1000);
    }
    let last: Value = serde_json::from_slice(&maps[maps.len() - 1].data).unwrap();
    let columns = last["column_count"].as_u64().unwrap() as usize;
    let cells = decode_base64(last["data"].as_str().unwrap());
    assert!(columns > 10 && cells.len().is_multiple_of(columns) && cells.len() / columns > 10);
    assert!(cells.contains(&OCCUPANCY_OCCUPIED) && cells.contains(&OCCUPANCY_FREE));
    let trajectory = of("/trajectory");
    assert_eq!(trajectory.len(), 1);
    let t: Value = serde_json::from_slice(&trajectory[0].data).unwrap();
    let poses = t["poses"].as_array().unwrap();
    assert_eq!(poses.len(), readings);
    let (x, y) = (
        poses[readings - 1]["position"]["x"].as_f64().unwrap(),
        poses[readings - 1]["position"]["y"].as_f64().unwrap(),
    );
    let end = replay.trajectory[readings - 1].1;
    assert!((x - end.x).abs() < 1e-4 && (y - end.y).abs() < 1e-4);
    // The scan of the first reading is the log's first laser line's.
    let scan: Value = serde_json::from_slice(&of("/scan")[0].data).unwrap();
    assert_eq!(scan["frame_id"], "base_link");
    assert!(scan["ranges"].as_array().unwrap().len() >= 180);
}

/// `contextslam search --record FILE --live ADDR --live-wait SECS`: a Foxglove WebSocket
/// client on loopback subscribes to every advertised channel before the search starts; what
/// it receives is what the file holds — the same channels with the same schemas, the same
/// number of messages on each, the same bytes — and the server's clock runs with `/tf`.
#[test]
fn a_live_search_serves_a_subscribed_client_what_the_file_holds() {
    use contextslam_mission::foxglove_live::tungstenite::{self, Message};
    use contextslam_mission::foxglove_live::{
        LiveOptions, ServerFrame, connect, decode_server_frame,
    };
    use std::net::TcpListener;
    use std::time::Duration;

    // A free port: taken and given back (another process could take it in between; the
    // search then fails at once, naming the address).
    let addr = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let client = std::thread::spawn(move || {
        let mut ws = connect(&addr.to_string(), Duration::from_secs(60))
            .expect("connects, and the server selects the protocol");
        ws.get_ref()
            .set_read_timeout(Some(Duration::from_secs(120)))
            .unwrap();
        let mut text = || -> Value {
            match ws.read().expect("a message") {
                Message::Text(t) => serde_json::from_str(t.as_str()).unwrap(),
                other => panic!("expected JSON, got {other:?}"),
            }
        };
        let info = text();
        assert_eq!(info["op"], "serverInfo");
        // The first advertisement may come before the recorder's (a client that connects
        // between the server's start and its channels sees none yet): the first with channels
        // lists them all.
        let advertise = loop {
            let op = text();
            assert_eq!(op["op"], "advertise", "{op}");
            if op["channels"].as_array().is_some_and(|c| !c.is_empty()) {
                break op;
            }
        };
        assert_eq!(advertise["channels"].as_array().unwrap().len(), 10);
        let channels: BTreeMap<u64, (String, String, String)> = advertise["channels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                (
                    c["id"].as_u64().unwrap(),
                    (
                        c["topic"].as_str().unwrap().to_owned(),
                        c["schemaName"].as_str().unwrap().to_owned(),
                        c["schema"].as_str().unwrap().to_owned(),
                    ),
                )
            })
            .collect();
        // Subscription id = channel id + 100, so a mix-up shows.
        let subscriptions: Vec<Value> = channels
            .keys()
            .map(|&id| serde_json::json!({"id": id + 100, "channelId": id}))
            .collect();
        ws.send(Message::text(
            serde_json::json!({"op": "subscribe", "subscriptions": subscriptions}).to_string(),
        ))
        .unwrap();
        let mut messages: Vec<(String, u64, Vec<u8>)> = Vec::new();
        let mut times: Vec<u64> = Vec::new();
        loop {
            match ws.read() {
                Ok(Message::Binary(b)) => match decode_server_frame(&b) {
                    Some(ServerFrame::Message {
                        subscription,
                        log_ns,
                        payload,
                    }) => {
                        let topic = &channels[&(u64::from(subscription) - 100)].0;
                        messages.push((topic.clone(), log_ns, payload.to_vec()));
                    }
                    Some(ServerFrame::Time(ns)) => times.push(ns),
                    None => panic!("an unknown binary frame {:?}", &b[..b.len().min(16)]),
                },
                Ok(Message::Text(t)) => panic!("unexpected status: {t}"),
                Ok(Message::Close(_)) | Err(tungstenite::Error::ConnectionClosed) => break,
                Ok(_) => {}
                Err(e) => panic!("the connection failed: {e}"),
            }
        }
        (channels, messages, times)
    });

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let options = SearchOptions {
        record: Some(path.clone()),
        live: Some(LiveOptions::parse(&addr.to_string(), 60.0).unwrap()),
        ..options()
    };
    let run = run_search(&committed_settings(), &options).expect("the search runs");
    let (channels, live, times) = client.join().expect("the client");
    let recorded = run.recording.expect("recorded");
    let summary = recorded.live.expect("served");
    assert_eq!(summary.clients, 1);
    assert_eq!(summary.dropped, 0, "{summary:?}");

    let bytes = std::fs::read(&path).unwrap();
    let file: Vec<mcap::Message<'static>> = MessageStream::new(&bytes)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    // Every topic the file has is advertised, with the file's schema.
    let advertised: BTreeMap<&str, (&str, &str)> = channels
        .values()
        .map(|(t, n, s)| (t.as_str(), (n.as_str(), s.as_str())))
        .collect();
    for m in &file {
        let schema = m.channel.schema.as_ref().unwrap();
        let (name, text) = advertised[m.channel.topic.as_str()];
        assert_eq!(name, schema.name, "{}", m.channel.topic);
        assert_eq!(text.as_bytes(), &schema.data[..], "{}", m.channel.topic);
    }
    // The same messages, in the same order, with the same times and bytes.
    assert_eq!(live.len(), file.len(), "{summary:?}");
    assert_eq!(summary.sent, file.len() as u64);
    for (k, ((topic, ns, payload), m)) in live.iter().zip(&file).enumerate() {
        assert_eq!(topic, &m.channel.topic, "message {k}");
        assert_eq!(*ns, m.log_time, "message {k} ({topic})");
        assert_eq!(&payload[..], &m.data[..], "message {k} ({topic})");
    }
    // One clock tick per transform, increasing.
    let tf = file.iter().filter(|m| m.channel.topic == "/tf").count();
    assert_eq!(times.len(), tf);
    assert!(times.windows(2).all(|w| w[0] < w[1]));
}
