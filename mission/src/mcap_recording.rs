//! Recording what the robot saw and decided as an MCAP file that Foxglove Studio opens
//! (`contextslam search --record FILE.mcap`).
//!
//! Every channel carries JSON messages (message encoding `json`) described by a JSON schema
//! (schema encoding `jsonschema`) named after the Foxglove schema it follows, so Foxglove's 3D
//! panel draws them without configuration:
//!
//! | topic | schema | when |
//! | --- | --- | --- |
//! | `/scan` | `foxglove.LaserScan`, frame `base_link` | every scan, at the scan's stamp |
//! | `/map` | `foxglove.Grid`, frame `map` | a new map snapshot, at most one per [`MAP_PERIOD_US`] |
//! | `/landmarks` | `foxglove.SceneUpdate` (texts) | with a recorded map, when the landmarks changed |
//! | `/tf` | `foxglove.FrameTransform` `map`→`base_link` | every control tick |
//! | `/people` | `foxglove.SceneUpdate` (spheres) | every tick that reports people |
//! | `/aisles` | `foxglove.SceneUpdate` (axis lines, entrance cubes) | when the aisles changed |
//! | `/plan` | `foxglove.PosesInFrame` | when the global path changed (empty: no goal) |
//! | `/state` | `contextslam.State` `{"state": string}` | when the deliberation state changed |
//! | `/trajectory`, `/truth` | `foxglove.PosesInFrame` | once, at the end |
//!
//! The messages go to a temporary file beside the destination, which [`Recorder::finish`]
//! completes (summary section, footer), syncs and renames over the destination — the pattern of
//! [`crate::atomic_file`]: a reader of the destination sees no file, the old one or a complete
//! recording, never a truncated one. The file is not compressed (the `mcap` crate is built
//! without its zstd and lz4 features, so the tree holds no C code for it).
//!
//! A recording must not stop the robot: a write that fails is remembered, later writes are
//! skipped, and the first failure is returned by [`Recorder::finish`] (the destination is then
//! left as it was).
//!
//! The same messages can be served live (`--live`): [`Recorder::open`] with [`LiveOptions`]
//! starts a [`LiveServer`] (Foxglove's WebSocket protocol, [`crate::foxglove_live`]) that
//! advertises every topic above at once and publishes each message as it is recorded, with the
//! map, landmarks, aisles, plan, state and final paths latched for late subscribers and `/tf`'s
//! time as the server's clock. A recorder may write a file, serve, or both.

use crate::filter_worker::MapSnapshot;
use crate::foxglove_live::{LiveError, LiveOptions, LiveServer, LiveSummary};
use contextslam_core::aisle_detection::Aisle;
use contextslam_core::planning_grid::CellState;
use contextslam_core::{BeamReading, Pose2, ScanGeometry};
use serde::Serialize;
use serde_json::Value;
use std::collections::{BTreeMap, HashMap};
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};

/// The `mcap` crate this module writes with, for readers of its files (the tests) to use the
/// same version.
pub use mcap;
/// The JSON library of the messages, for readers of its files (the tests).
pub use serde_json;

/// Least simulated time between two recorded maps (µs): a map snapshot is a few hundred
/// kilobytes of base64, and the filter answers up to ten times a second; one a second shows
/// the map grow and keeps the file a fraction of that size.
pub const MAP_PERIOD_US: i64 = 1_000_000;

/// How long a recorded person stays drawn without being reported again (ns): two control
/// ticks, so people vanish from the picture when the leg detector stops seeing them.
const PERSON_LIFETIME_NS: u64 = 200_000_000;

/// Occupancy values of the `/map` grid's one `uint8` field: percent occupied, as in a ROS map,
/// with never-observed cells at 50 (neither), so a grey gradient colour map shows free space
/// dark, unknown space grey and walls bright.
pub const OCCUPANCY_FREE: u8 = 0;
/// See [`OCCUPANCY_FREE`].
pub const OCCUPANCY_UNKNOWN: u8 = 50;
/// See [`OCCUPANCY_FREE`].
pub const OCCUPANCY_OCCUPIED: u8 = 100;

/// The map frame.
pub const MAP_FRAME: &str = "map";
/// The robot's base frame (the laser scans' frame; the sensor's offset is the scan's pose).
pub const BASE_FRAME: &str = "base_link";

/// Recording failed. The destination was not written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file operation failed.
    #[error("cannot record `{}`: {action}: {source}", path.display())]
    Io {
        /// The destination.
        path: PathBuf,
        /// What was being done.
        action: &'static str,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The MCAP writer failed (it wraps the I/O errors of writing).
    #[error("cannot record `{}`: MCAP writer: {source}", path.display())]
    Mcap {
        /// The destination.
        path: PathBuf,
        /// Why.
        #[source]
        source: mcap::McapError,
    },
    /// The temporary file could not be made, synced or renamed into place.
    #[error(transparent)]
    Output(#[from] crate::atomic_file::OutputError),
    /// The live server could not be started.
    #[error(transparent)]
    Live(#[from] LiveError),
    /// A message could not be encoded as JSON.
    #[error("cannot record `{}`: encoding a {topic} message: {source}", path.display())]
    Json {
        /// The destination.
        path: PathBuf,
        /// The channel.
        topic: &'static str,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
}

impl RecordError {
    /// The destination that could not be written (`None`: the live server failed).
    #[must_use]
    pub fn path(&self) -> Option<&Path> {
        match self {
            RecordError::Io { path, .. }
            | RecordError::Mcap { path, .. }
            | RecordError::Json { path, .. } => Some(path),
            RecordError::Output(e) => Some(e.path()),
            RecordError::Live(_) => None,
        }
    }
}

/// A finished recording.
#[derive(Clone, Debug)]
pub struct RecordSummary {
    /// Where it is.
    pub path: PathBuf,
    /// Its size (bytes).
    pub bytes: u64,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
}

impl std::fmt::Display for RecordSummary {
    /// `recorded PATH (N messages, S MB)`, as the commands print it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let messages: u64 = self.messages.values().sum();
        write!(
            f,
            "recorded {} ({messages} messages, {:.1} MB)",
            self.path.display(),
            self.bytes as f64 / 1e6
        )
    }
}

/// What a recorder made: the file's summary, the live server's, or both.
#[derive(Clone, Debug, Default)]
pub struct Recorded {
    /// The MCAP file (`--record`).
    pub file: Option<RecordSummary>,
    /// The live server (`--live`).
    pub live: Option<LiveSummary>,
}

impl std::fmt::Display for Recorded {
    /// One line for each, as the commands print them.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut lines = Vec::new();
        if let Some(file) = &self.file {
            lines.push(file.to_string());
        }
        if let Some(live) = &self.live {
            lines.push(live.to_string());
        }
        write!(f, "{}", lines.join("\n"))
    }
}

/// The channels: topic and schema (name, JSON schema).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum Topic {
    Scan,
    Map,
    Tf,
    Trajectory,
    Truth,
    Landmarks,
    Aisles,
    People,
    Plan,
    State,
}

impl Topic {
    const ALL: [Topic; 10] = [
        Topic::Scan,
        Topic::Map,
        Topic::Tf,
        Topic::Trajectory,
        Topic::Truth,
        Topic::Landmarks,
        Topic::Aisles,
        Topic::People,
        Topic::Plan,
        Topic::State,
    ];

    /// Whether the topic's last message is the state to show (kept for a live client that
    /// subscribes later), rather than one of a stream.
    fn latched(self) -> bool {
        !matches!(self, Topic::Scan | Topic::Tf | Topic::People)
    }

    fn name(self) -> &'static str {
        match self {
            Topic::Scan => "/scan",
            Topic::Map => "/map",
            Topic::Tf => "/tf",
            Topic::Trajectory => "/trajectory",
            Topic::Truth => "/truth",
            Topic::Landmarks => "/landmarks",
            Topic::Aisles => "/aisles",
            Topic::People => "/people",
            Topic::Plan => "/plan",
            Topic::State => "/state",
        }
    }

    fn schema_name(self) -> &'static str {
        match self {
            Topic::Scan => "foxglove.LaserScan",
            Topic::Map => "foxglove.Grid",
            Topic::Tf => "foxglove.FrameTransform",
            Topic::Trajectory | Topic::Truth | Topic::Plan => "foxglove.PosesInFrame",
            Topic::Landmarks | Topic::Aisles | Topic::People => "foxglove.SceneUpdate",
            Topic::State => "contextslam.State",
        }
    }

    fn schema(self) -> Value {
        match self {
            Topic::Scan => schemas::laser_scan(),
            Topic::Map => schemas::grid(),
            Topic::Tf => schemas::frame_transform(),
            Topic::Trajectory | Topic::Truth | Topic::Plan => schemas::poses_in_frame(),
            Topic::Landmarks | Topic::Aisles | Topic::People => schemas::scene_update(),
            Topic::State => schemas::state(),
        }
    }
}

/// The JSON schema texts: the fields of the Foxglove schemas this module fills, with their
/// JSON types (bytes as base64 strings, times as `{sec, nsec}`, enums as integers).
pub mod schemas {
    use serde_json::{Value, json};

    fn object(properties: Value) -> Value {
        let required: Vec<String> = properties
            .as_object()
            .map(|p| p.keys().cloned().collect())
            .unwrap_or_default();
        json!({"type": "object", "properties": properties, "required": required})
    }

    fn number() -> Value {
        json!({"type": "number"})
    }

    fn integer(minimum: u64) -> Value {
        json!({"type": "integer", "minimum": minimum})
    }

    fn string() -> Value {
        json!({"type": "string"})
    }

    fn array(items: Value) -> Value {
        json!({"type": "array", "items": items})
    }

    fn time() -> Value {
        object(json!({"sec": integer(0), "nsec": integer(0)}))
    }

    fn vector3() -> Value {
        object(json!({"x": number(), "y": number(), "z": number()}))
    }

    fn quaternion() -> Value {
        object(json!({"x": number(), "y": number(), "z": number(), "w": number()}))
    }

    fn pose() -> Value {
        object(json!({"position": vector3(), "orientation": quaternion()}))
    }

    fn color() -> Value {
        object(json!({"r": number(), "g": number(), "b": number(), "a": number()}))
    }

    fn with_title(mut schema: Value, title: &str) -> Value {
        if let Some(o) = schema.as_object_mut() {
            o.insert("title".into(), Value::from(title));
        }
        schema
    }

    /// `foxglove.LaserScan`.
    #[must_use]
    pub fn laser_scan() -> Value {
        with_title(
            object(json!({
                "timestamp": time(),
                "frame_id": string(),
                "pose": pose(),
                "start_angle": number(),
                "end_angle": number(),
                "ranges": array(number()),
                "intensities": array(number()),
            })),
            "foxglove.LaserScan",
        )
    }

    /// `foxglove.Grid` (with `foxglove.PackedElementField`; `type` 1 is `UINT8`).
    #[must_use]
    pub fn grid() -> Value {
        with_title(
            object(json!({
                "timestamp": time(),
                "frame_id": string(),
                "pose": pose(),
                "column_count": integer(0),
                "cell_size": object(json!({"x": number(), "y": number()})),
                "row_stride": integer(0),
                "cell_stride": integer(0),
                "fields": array(object(json!({
                    "name": string(),
                    "offset": integer(0),
                    "type": integer(0),
                }))),
                "data": {"type": "string", "contentEncoding": "base64"},
            })),
            "foxglove.Grid",
        )
    }

    /// `foxglove.FrameTransform`.
    #[must_use]
    pub fn frame_transform() -> Value {
        with_title(
            object(json!({
                "timestamp": time(),
                "parent_frame_id": string(),
                "child_frame_id": string(),
                "translation": vector3(),
                "rotation": quaternion(),
            })),
            "foxglove.FrameTransform",
        )
    }

    /// `foxglove.PosesInFrame`.
    #[must_use]
    pub fn poses_in_frame() -> Value {
        with_title(
            object(json!({
                "timestamp": time(),
                "frame_id": string(),
                "poses": array(pose()),
            })),
            "foxglove.PosesInFrame",
        )
    }

    /// `foxglove.SceneUpdate` with the primitives this module draws (spheres, cubes, lines,
    /// texts); the entity's other primitive lists are written empty.
    #[must_use]
    pub fn scene_update() -> Value {
        let sized = || object(json!({"pose": pose(), "size": vector3(), "color": color()}));
        let entity = object(json!({
            "timestamp": time(),
            "frame_id": string(),
            "id": string(),
            "lifetime": time(),
            "frame_locked": {"type": "boolean"},
            "metadata": array(object(json!({"key": string(), "value": string()}))),
            "arrows": array(json!({"type": "object"})),
            "cubes": array(sized()),
            "spheres": array(sized()),
            "cylinders": array(json!({"type": "object"})),
            "lines": array(object(json!({
                "type": integer(0),
                "pose": pose(),
                "thickness": number(),
                "scale_invariant": {"type": "boolean"},
                "points": array(vector3()),
                "color": color(),
                "colors": array(color()),
                "indices": array(integer(0)),
            }))),
            "triangles": array(json!({"type": "object"})),
            "texts": array(object(json!({
                "pose": pose(),
                "billboard": {"type": "boolean"},
                "font_size": number(),
                "scale_invariant": {"type": "boolean"},
                "color": color(),
                "text": string(),
            }))),
            "models": array(json!({"type": "object"})),
        }));
        with_title(
            object(json!({
                "deletions": array(object(json!({
                    "timestamp": time(),
                    "type": integer(0),
                    "id": string(),
                }))),
                "entities": array(entity),
            })),
            "foxglove.SceneUpdate",
        )
    }

    /// `contextslam.State`: the Action Deliberation state's name.
    #[must_use]
    pub fn state() -> Value {
        with_title(object(json!({"state": string()})), "contextslam.State")
    }
}

// --- Message bodies (serialised straight from borrowed data: a scan is written every tick).

#[derive(Serialize)]
struct Time {
    sec: u64,
    nsec: u32,
}

impl Time {
    fn of_ns(ns: u64) -> Time {
        Time {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

#[derive(Serialize, Clone, Copy)]
struct Vector3 {
    x: f32,
    y: f32,
    z: f32,
}

#[derive(Serialize, Clone, Copy)]
struct Quaternion {
    x: f32,
    y: f32,
    z: f32,
    w: f32,
}

impl Quaternion {
    /// The rotation by `theta` about +z.
    fn yaw(theta: f32) -> Quaternion {
        let half = 0.5 * theta;
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: half.sin(),
            w: half.cos(),
        }
    }
}

#[derive(Serialize, Clone, Copy)]
struct FoxPose {
    position: Vector3,
    orientation: Quaternion,
}

impl FoxPose {
    fn planar(x: f32, y: f32, theta: f32) -> FoxPose {
        FoxPose {
            position: Vector3 { x, y, z: 0.0 },
            orientation: Quaternion::yaw(theta),
        }
    }

    fn at(p: [f32; 2], z: f32) -> FoxPose {
        FoxPose {
            position: Vector3 {
                x: p[0],
                y: p[1],
                z,
            },
            orientation: Quaternion::yaw(0.0),
        }
    }
}

#[derive(Serialize, Clone, Copy)]
struct Color {
    r: f32,
    g: f32,
    b: f32,
    a: f32,
}

const LANDMARK_COLOR: Color = Color {
    r: 1.0,
    g: 0.85,
    b: 0.2,
    a: 1.0,
};
const AISLE_COLOR: Color = Color {
    r: 0.2,
    g: 0.8,
    b: 0.3,
    a: 0.9,
};
const PERSON_COLOR: Color = Color {
    r: 0.9,
    g: 0.2,
    b: 0.2,
    a: 0.8,
};

#[derive(Serialize)]
struct LaserScanMsg<'a> {
    timestamp: Time,
    frame_id: &'a str,
    pose: FoxPose,
    start_angle: f32,
    end_angle: f32,
    ranges: &'a [f32],
    intensities: [f32; 0],
}

#[derive(Serialize)]
struct PackedElementField {
    name: &'static str,
    offset: u32,
    /// Foxglove's `NumericType`: 1 is `UINT8`.
    #[serde(rename = "type")]
    kind: u8,
}

#[derive(Serialize)]
struct Vector2 {
    x: f32,
    y: f32,
}

#[derive(Serialize)]
struct GridMsg<'a> {
    timestamp: Time,
    frame_id: &'a str,
    pose: FoxPose,
    column_count: u32,
    cell_size: Vector2,
    row_stride: u32,
    cell_stride: u32,
    fields: [PackedElementField; 1],
    data: String,
}

#[derive(Serialize)]
struct FrameTransformMsg<'a> {
    timestamp: Time,
    parent_frame_id: &'a str,
    child_frame_id: &'a str,
    translation: Vector3,
    rotation: Quaternion,
}

#[derive(Serialize)]
struct PosesInFrameMsg<'a> {
    timestamp: Time,
    frame_id: &'a str,
    poses: Vec<FoxPose>,
}

#[derive(Serialize)]
struct SizedPrimitive {
    pose: FoxPose,
    size: Vector3,
    color: Color,
}

#[derive(Serialize)]
struct LinePrimitive {
    /// Foxglove's `LineType`: 0 is `LINE_STRIP`.
    #[serde(rename = "type")]
    kind: u8,
    pose: FoxPose,
    thickness: f32,
    scale_invariant: bool,
    points: Vec<Vector3>,
    color: Color,
    colors: [Color; 0],
    indices: [u32; 0],
}

#[derive(Serialize)]
struct TextPrimitive {
    pose: FoxPose,
    billboard: bool,
    font_size: f32,
    scale_invariant: bool,
    color: Color,
    text: String,
}

#[derive(Serialize)]
struct KeyValue {
    key: String,
    value: String,
}

#[derive(Serialize)]
struct SceneEntity {
    timestamp: Time,
    frame_id: &'static str,
    id: String,
    lifetime: Time,
    frame_locked: bool,
    metadata: Vec<KeyValue>,
    arrows: [Value; 0],
    cubes: Vec<SizedPrimitive>,
    spheres: Vec<SizedPrimitive>,
    cylinders: [Value; 0],
    lines: Vec<LinePrimitive>,
    triangles: [Value; 0],
    texts: Vec<TextPrimitive>,
    models: [Value; 0],
}

impl SceneEntity {
    fn new(ns: u64, id: String, lifetime_ns: u64) -> SceneEntity {
        SceneEntity {
            timestamp: Time::of_ns(ns),
            frame_id: MAP_FRAME,
            id,
            lifetime: Time::of_ns(lifetime_ns),
            frame_locked: false,
            metadata: Vec::new(),
            arrows: [],
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: [],
            lines: Vec::new(),
            triangles: [],
            texts: Vec::new(),
            models: [],
        }
    }
}

#[derive(Serialize)]
struct Deletion {
    timestamp: Time,
    /// Foxglove's `SceneEntityDeletion.Type`: 1 is `ALL`.
    #[serde(rename = "type")]
    kind: u8,
    id: &'static str,
}

#[derive(Serialize)]
struct SceneUpdateMsg {
    deletions: Vec<Deletion>,
    entities: Vec<SceneEntity>,
}

impl SceneUpdateMsg {
    /// Replaces everything drawn on the channel with `entities`: the set can shrink (a
    /// landmark removed, an aisle merged), which updating entities by id would not show.
    fn replacing(ns: u64, entities: Vec<SceneEntity>) -> SceneUpdateMsg {
        SceneUpdateMsg {
            deletions: vec![Deletion {
                timestamp: Time::of_ns(ns),
                kind: 1,
                id: "",
            }],
            entities,
        }
    }
}

#[derive(Serialize)]
struct StateMsg<'a> {
    state: &'a str,
}

/// A log time (ns) from a time in µs; times before the epoch are written as 0 (MCAP log times
/// are unsigned; the simulator's and the robot's clocks start at or after it).
fn log_ns(us: i64) -> u64 {
    u64::try_from(us).unwrap_or(0).saturating_mul(1000)
}

/// Standard base64 (RFC 4648 §4, with padding): JSON carries the grid's bytes this way.
#[must_use]
pub fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        let sextet = |k: u32| char::from(ALPHABET[((n >> (18 - 6 * k)) & 63) as usize]);
        out.push(sextet(0));
        out.push(sextet(1));
        out.push(if chunk.len() > 1 { sextet(2) } else { '=' });
        out.push(if chunk.len() > 2 { sextet(3) } else { '=' });
    }
    out
}

/// The `/map` grid's cell value of a cell state.
#[must_use]
pub fn occupancy(state: CellState) -> u8 {
    match state {
        CellState::Free => OCCUPANCY_FREE,
        CellState::Unknown => OCCUPANCY_UNKNOWN,
        CellState::Occupied => OCCUPANCY_OCCUPIED,
    }
}

type FileWriter = mcap::Writer<BufWriter<tempfile::NamedTempFile>>;

/// What of an aisle `/aisles` draws: its number, axis and entrances.
type AisleKey = (u16, [[f32; 2]; 2], [[f32; 2]; 2]);

/// The MCAP recording of one mission (see the [module docs](self)).
pub struct Recorder {
    /// The file's destination (`None`: live only).
    path: Option<PathBuf>,
    /// `None` once a write failed (then `error` holds why), or without a file.
    writer: Option<FileWriter>,
    error: Option<RecordError>,
    /// The live server and its channel for each topic.
    live: Option<(LiveServer, HashMap<Topic, u32>)>,
    channels: HashMap<Topic, u16>,
    sequence: HashMap<Topic, u32>,
    /// Message bodies are encoded into this buffer, reused.
    buffer: Vec<u8>,
    ranges: Vec<f32>,
    last_map_us: Option<i64>,
    map_period_us: i64,
    last_landmarks: Option<Vec<(String, [f32; 2], f32)>>,
    last_aisles: Option<Vec<AisleKey>>,
    last_plan: Option<Vec<[f32; 2]>>,
    last_state: Option<String>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("live", &self.live.as_ref().map(|(l, _)| l))
            .field("failed", &self.error.is_some())
            .finish_non_exhaustive()
    }
}

impl Recorder {
    /// Starts a recording to `path` (written by [`Recorder::finish`]; nothing appears there
    /// before).
    ///
    /// # Errors
    /// [`RecordError`] naming `path` when the temporary file beside it cannot be created.
    pub fn create(path: &Path) -> Result<Recorder, RecordError> {
        let temp = crate::atomic_file::temporary_beside(path)?;
        let writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .create(BufWriter::with_capacity(1 << 20, temp))
            .map_err(|source| RecordError::Mcap {
                path: path.to_path_buf(),
                source,
            })?;
        let mut r = Recorder::empty();
        r.path = Some(path.to_path_buf());
        r.writer = Some(writer);
        Ok(r)
    }

    /// A recorder for what a run was asked for: an MCAP file at `file`, a live server by
    /// `live` (listening when this returns; with [`LiveOptions::wait_s`] > 0, after a client
    /// subscribed or that long passed), both, or `None` for neither.
    ///
    /// # Errors
    /// [`RecordError`] when the file's temporary cannot be created or the server cannot
    /// listen.
    pub fn open(
        file: Option<&Path>,
        live: Option<&LiveOptions>,
    ) -> Result<Option<Recorder>, RecordError> {
        let mut r = match (file, live) {
            (None, None) => return Ok(None),
            (Some(p), _) => Recorder::create(p)?,
            (None, Some(_)) => Recorder::empty(),
        };
        if let Some(options) = live {
            let server = LiveServer::bind(options)?;
            let schemas: Vec<String> = Topic::ALL
                .iter()
                .map(|t| serde_json::to_string(&t.schema()).unwrap_or_default())
                .collect();
            let specs: Vec<(&str, &str, &str)> = Topic::ALL
                .iter()
                .zip(&schemas)
                .map(|(t, s)| (t.name(), t.schema_name(), s.as_str()))
                .collect();
            // One advertisement of every channel: a client that connects now subscribes to
            // them all at once.
            let ids = server.advertise_all(&specs);
            let channels = Topic::ALL.iter().copied().zip(ids).collect();
            if options.wait_s > 0.0 {
                eprintln!(
                    "--live: waiting up to {:.0} s for Foxglove on ws://{} …",
                    options.wait_s,
                    server.local_addr()
                );
                if !server.wait_for_subscriber(std::time::Duration::from_secs_f64(options.wait_s)) {
                    eprintln!("--live: no client subscribed; running anyway");
                }
            } else {
                eprintln!("--live: serving Foxglove on ws://{}", server.local_addr());
            }
            r.live = Some((server, channels));
        }
        Ok(Some(r))
    }

    fn empty() -> Recorder {
        Recorder {
            path: None,
            writer: None,
            error: None,
            live: None,
            channels: HashMap::new(),
            sequence: HashMap::new(),
            buffer: Vec::new(),
            ranges: Vec::new(),
            last_map_us: None,
            map_period_us: MAP_PERIOD_US,
            last_landmarks: None,
            last_aisles: None,
            last_plan: None,
            last_state: None,
        }
    }

    /// Records a map at most once per `period_us` (at least 1 µs) instead of
    /// [`MAP_PERIOD_US`]: `map --record` keeps a long recording's maps to one per 10 s of log.
    #[must_use]
    pub fn with_map_period(mut self, period_us: i64) -> Recorder {
        self.map_period_us = period_us.max(1);
        self
    }

    /// Whether [`Recorder::map`] at `now_us` would record (a caller can skip making the
    /// snapshot when not).
    #[must_use]
    pub fn map_due(&self, now_us: i64) -> bool {
        self.last_map_us
            .is_none_or(|t| now_us.saturating_sub(t) >= self.map_period_us)
    }

    /// The file's destination (`None`: live only).
    #[must_use]
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// The live server's address (`None`: no server).
    #[must_use]
    pub fn live_addr(&self) -> Option<std::net::SocketAddr> {
        self.live.as_ref().map(|(l, _)| l.local_addr())
    }

    fn file_path(&self) -> PathBuf {
        self.path.clone().unwrap_or_default()
    }

    /// Remembers the first failure and gives up the writer (its temporary file is removed).
    fn fail(&mut self, error: RecordError) {
        if self.error.is_none() {
            self.error = Some(error);
        }
        if let Some(w) = self.writer.take() {
            // `into_inner` does not try to complete a writer that already failed.
            drop(w.into_inner());
        }
    }

    fn put<T: Serialize>(&mut self, topic: Topic, log_us: i64, message: &T) {
        if self.writer.is_none() && self.live.is_none() {
            return;
        }
        self.buffer.clear();
        if let Err(source) = serde_json::to_writer(&mut self.buffer, message) {
            let path = self.file_path();
            self.fail(RecordError::Json {
                path,
                topic: topic.name(),
                source,
            });
            return;
        }
        let ns = log_ns(log_us);
        if let Some((server, channels)) = &self.live
            && let Some(&channel) = channels.get(&topic)
        {
            server.publish(channel, ns, &self.buffer, topic.latched());
        }
        let result = self.write_buffer(topic, ns);
        if let Err(source) = result {
            let path = self.file_path();
            self.fail(RecordError::Mcap { path, source });
        }
    }

    fn write_buffer(&mut self, topic: Topic, log_ns: u64) -> Result<(), mcap::McapError> {
        let Some(writer) = self.writer.as_mut() else {
            return Ok(());
        };
        let channel_id = match self.channels.get(&topic) {
            Some(&id) => id,
            None => {
                // Channels are added at their first message: the file lists what it holds.
                let schema = serde_json::to_vec(&topic.schema()).unwrap_or_default();
                let schema_id = writer.add_schema(topic.schema_name(), "jsonschema", &schema)?;
                let id = writer.add_channel(schema_id, topic.name(), "json", &BTreeMap::new())?;
                self.channels.insert(topic, id);
                id
            }
        };
        let sequence = self.sequence.entry(topic).or_insert(0);
        *sequence = sequence.wrapping_add(1);
        writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence: *sequence,
                log_time: log_ns,
                publish_time: log_ns,
            },
            &self.buffer,
        )
    }

    /// `/scan`: one laser scan at its stamp, in `base_link` with the sensor's pose. A beam
    /// without a valid range (no return, or outside the sensor's limits) is written as 0 m:
    /// JSON has no NaN, and 0 draws at the sensor, inside the robot.
    pub fn scan(&mut self, stamp_us: i64, geometry: &ScanGeometry, readings: &[BeamReading]) {
        let mut ranges = std::mem::take(&mut self.ranges);
        ranges.clear();
        ranges.extend(readings.iter().map(|r| match *r {
            BeamReading::Range(m)
                if m.is_finite() && m >= geometry.min_range && m <= geometry.max_range =>
            {
                m
            }
            _ => 0.0,
        }));
        let last = readings.len().saturating_sub(1) as f32;
        let s = geometry.sensor_pose;
        let message = LaserScanMsg {
            timestamp: Time::of_ns(log_ns(stamp_us)),
            frame_id: BASE_FRAME,
            pose: FoxPose::planar(s.x, s.y, s.theta),
            start_angle: geometry.angle_min,
            end_angle: geometry.angle_min + last * geometry.angle_increment,
            ranges: &ranges,
            intensities: [],
        };
        self.put(Topic::Scan, stamp_us, &message);
        self.ranges = ranges;
    }

    /// `/map` (and `/landmarks` when they changed): the best particle's map at `now_us`,
    /// unless one was recorded less than the map period ([`MAP_PERIOD_US`] unless set by
    /// [`Recorder::with_map_period`]) before. True when it was recorded.
    pub fn map(&mut self, now_us: i64, map: &MapSnapshot) -> bool {
        if !self.map_due(now_us) {
            return false;
        }
        self.last_map_us = Some(now_us);
        let bytes: Vec<u8> = map.cells.iter().map(|&c| occupancy(c)).collect();
        let ns = log_ns(now_us);
        let message = GridMsg {
            timestamp: Time::of_ns(ns),
            frame_id: MAP_FRAME,
            // Cell (cx, cy) is `cells[cy · width + cx]` from the window's corner, rows along
            // +y: Foxglove's grid layout with the corner as the grid's pose.
            pose: FoxPose::planar(map.origin[0], map.origin[1], 0.0),
            column_count: map.width,
            cell_size: Vector2 {
                x: map.resolution,
                y: map.resolution,
            },
            row_stride: map.width,
            cell_stride: 1,
            fields: [PackedElementField {
                name: "occupancy",
                offset: 0,
                kind: 1,
            }],
            data: base64(&bytes),
        };
        self.put(Topic::Map, now_us, &message);
        if self.last_landmarks.as_ref() != Some(&map.landmarks) {
            let entities = map
                .landmarks
                .iter()
                .enumerate()
                .map(|(i, (text, at, trace))| {
                    let mut e = SceneEntity::new(ns, format!("landmark {i}"), 0);
                    e.texts.push(TextPrimitive {
                        pose: FoxPose::at(*at, 0.5),
                        billboard: true,
                        font_size: 14.0,
                        scale_invariant: true,
                        color: LANDMARK_COLOR,
                        text: text.clone(),
                    });
                    e.metadata.push(KeyValue {
                        key: "covariance trace".into(),
                        value: format!("{trace:.4}"),
                    });
                    e
                })
                .collect();
            self.put(
                Topic::Landmarks,
                now_us,
                &SceneUpdateMsg::replacing(ns, entities),
            );
            self.last_landmarks = Some(map.landmarks.clone());
        }
        true
    }

    /// `/tf`: map → `base_link` from the estimated pose.
    pub fn transform(&mut self, now_us: i64, pose: Pose2) {
        let message = FrameTransformMsg {
            timestamp: Time::of_ns(log_ns(now_us)),
            parent_frame_id: MAP_FRAME,
            child_frame_id: BASE_FRAME,
            translation: Vector3 {
                x: pose.x,
                y: pose.y,
                z: 0.0,
            },
            rotation: Quaternion::yaw(pose.theta),
        };
        self.put(Topic::Tf, now_us, &message);
        if let Some((server, _)) = &self.live {
            server.time(log_ns(now_us));
        }
    }

    /// `/people`: the people the leg detector reports (map frame); nothing when there are none
    /// (each is drawn for two ticks, so they fade when no longer seen).
    pub fn people(&mut self, now_us: i64, people: &[[f32; 2]]) {
        if people.is_empty() {
            return;
        }
        let ns = log_ns(now_us);
        let entities = people
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let mut e = SceneEntity::new(ns, format!("person {i}"), PERSON_LIFETIME_NS);
                e.spheres.push(SizedPrimitive {
                    pose: FoxPose::at(*p, 0.4),
                    size: Vector3 {
                        x: 0.4,
                        y: 0.4,
                        z: 0.8,
                    },
                    color: PERSON_COLOR,
                });
                e
            })
            .collect();
        self.put(
            Topic::People,
            now_us,
            &SceneUpdateMsg::replacing(ns, entities),
        );
    }

    /// `/aisles`: each aisle's axis (a line) and entrances (cubes), when they changed.
    pub fn aisles(&mut self, now_us: i64, aisles: &[Aisle]) {
        let key: Vec<_> = aisles
            .iter()
            .map(|a| (a.number, a.axis, a.entrances))
            .collect();
        if self.last_aisles.as_ref() == Some(&key) {
            return;
        }
        let ns = log_ns(now_us);
        let entities = aisles
            .iter()
            .map(|a| {
                let mut e = SceneEntity::new(ns, format!("aisle {}", a.number), 0);
                e.lines.push(LinePrimitive {
                    kind: 0,
                    pose: FoxPose::planar(0.0, 0.0, 0.0),
                    thickness: 0.08,
                    scale_invariant: false,
                    points: a
                        .axis
                        .iter()
                        .map(|p| Vector3 {
                            x: p[0],
                            y: p[1],
                            z: 0.05,
                        })
                        .collect(),
                    color: AISLE_COLOR,
                    colors: [],
                    indices: [],
                });
                for entrance in a.entrances {
                    e.cubes.push(SizedPrimitive {
                        pose: FoxPose::at(entrance, 0.1),
                        size: Vector3 {
                            x: 0.2,
                            y: 0.2,
                            z: 0.2,
                        },
                        color: AISLE_COLOR,
                    });
                }
                e.texts.push(TextPrimitive {
                    pose: FoxPose::at(a.center(), 0.3),
                    billboard: true,
                    font_size: 12.0,
                    scale_invariant: true,
                    color: AISLE_COLOR,
                    text: format!("aisle {} ({:.1} m wide)", a.number, a.width_m),
                });
                e
            })
            .collect();
        self.put(
            Topic::Aisles,
            now_us,
            &SceneUpdateMsg::replacing(ns, entities),
        );
        self.last_aisles = Some(key);
    }

    /// `/plan`: the current global path (map frame), when it changed; an empty path (no goal)
    /// is written once, so the last one does not stay drawn.
    pub fn plan(&mut self, now_us: i64, path: &[[f32; 2]]) {
        if self.last_plan.as_deref() == Some(path) || (self.last_plan.is_none() && path.is_empty())
        {
            return;
        }
        let poses = path
            .iter()
            .enumerate()
            .map(|(i, p)| {
                // Each point faces the next (the last keeps its predecessor's heading).
                let (a, b) = match (i.checked_sub(1), path.get(i + 1)) {
                    (_, Some(next)) => (*p, *next),
                    (Some(before), None) => (path[before], *p),
                    (None, None) => (*p, *p),
                };
                FoxPose::planar(p[0], p[1], (b[1] - a[1]).atan2(b[0] - a[0]))
            })
            .collect();
        let message = PosesInFrameMsg {
            timestamp: Time::of_ns(log_ns(now_us)),
            frame_id: MAP_FRAME,
            poses,
        };
        self.put(Topic::Plan, now_us, &message);
        self.last_plan = Some(path.to_vec());
    }

    /// `/state`: the deliberation state's name, when it changed.
    pub fn state(&mut self, now_us: i64, name: &str) {
        if self.last_state.as_deref() == Some(name) {
            return;
        }
        self.put(Topic::State, now_us, &StateMsg { state: name });
        self.last_state = Some(name.to_owned());
    }

    fn path_message(&mut self, topic: Topic, now_us: i64, poses: Vec<FoxPose>) {
        let message = PosesInFrameMsg {
            timestamp: Time::of_ns(log_ns(now_us)),
            frame_id: MAP_FRAME,
            poses,
        };
        self.put(topic, now_us, &message);
    }

    /// `/trajectory`: the estimated path (map frame), one message at `now_us`.
    pub fn trajectory(&mut self, now_us: i64, estimate: &[(i64, Pose2)]) {
        let poses = estimate
            .iter()
            .map(|(_, p)| FoxPose::planar(p.x, p.y, p.theta))
            .collect();
        self.path_message(Topic::Trajectory, now_us, poses);
    }

    /// `/truth`: the simulator's true path `(t µs, x, y, θ)` (map frame), one message at
    /// `now_us`.
    pub fn truth(&mut self, now_us: i64, truth: &[(i64, f32, f32, f32)]) {
        let poses = truth
            .iter()
            .map(|&(_, x, y, theta)| FoxPose::planar(x, y, theta))
            .collect();
        self.path_message(Topic::Truth, now_us, poses);
    }

    /// Completes the file and renames it over the destination, and stops the live server
    /// (after writing to its clients what was queued for them).
    ///
    /// # Errors
    /// The first [`RecordError`] of the recording, or of completing it; the destination is
    /// then untouched and the temporary file removed.
    pub fn finish(mut self) -> Result<Recorded, RecordError> {
        let live = self.live.take().map(|(server, _)| server.shutdown());
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        let Some(path) = self.path.clone() else {
            return Ok(Recorded { file: None, live });
        };
        let Some(mut writer) = self.writer.take() else {
            return Err(RecordError::Io {
                path,
                action: "finishing",
                source: io::Error::other("the recording was already given up"),
            });
        };
        let mcap_err = |source| RecordError::Mcap {
            path: path.clone(),
            source,
        };
        let io_err = |action: &'static str| {
            let path = path.clone();
            move |source: io::Error| RecordError::Io {
                path,
                action,
                source,
            }
        };
        let summary = writer.finish().map_err(mcap_err)?;
        let temp = writer
            .into_inner()
            .into_inner()
            .map_err(|e| io_err("writing")(e.into_error()))?;
        let bytes = temp
            .as_file()
            .metadata()
            .map_err(io_err("reading the size"))?
            .len();
        crate::atomic_file::persist(temp, &path)?;
        let counts = summary
            .stats
            .map(|s| s.channel_message_counts)
            .unwrap_or_default();
        let messages = summary
            .channels
            .values()
            .map(|c| (c.topic.clone(), counts.get(&c.id).copied().unwrap_or(0)))
            .collect();
        Ok(Recorded {
            file: Some(RecordSummary {
                path,
                bytes,
                messages,
            }),
            live,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use contextslam_core::aisle_detection::Aisle;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        // RFC 4648 §10.
        for (plain, encoded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), encoded, "{plain:?}");
        }
        assert_eq!(base64(&[0xff, 0xfe, 0x00]), "//4A");
    }

    #[test]
    fn schemas_are_json_objects_requiring_their_fields() {
        for (schema, fields) in [
            (
                schemas::laser_scan(),
                &["timestamp", "frame_id", "pose", "start_angle", "ranges"][..],
            ),
            (
                schemas::grid(),
                &["column_count", "cell_size", "row_stride", "fields", "data"][..],
            ),
            (
                schemas::frame_transform(),
                &["parent_frame_id", "child_frame_id", "rotation"][..],
            ),
            (schemas::poses_in_frame(), &["frame_id", "poses"][..]),
            (schemas::scene_update(), &["deletions", "entities"][..]),
            (schemas::state(), &["state"][..]),
        ] {
            assert_eq!(schema["type"], "object");
            let required: Vec<&str> = schema["required"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_str().unwrap())
                .collect();
            for f in fields {
                assert!(schema["properties"].get(f).is_some(), "{f} in {schema}");
                assert!(required.contains(f), "{f} required in {schema}");
            }
        }
        assert_eq!(
            schemas::grid()["properties"]["data"]["contentEncoding"],
            "base64"
        );
    }

    fn read(path: &Path) -> Vec<(String, u64, serde_json::Value)> {
        let bytes = std::fs::read(path).unwrap();
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (
                    m.channel.topic.clone(),
                    m.log_time,
                    serde_json::from_slice(&m.data).unwrap(),
                )
            })
            .collect()
    }

    #[test]
    fn writes_nothing_at_the_destination_before_finish() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let mut r = Recorder::create(&path).unwrap();
        r.transform(100_000, Pose2::new(1.0, 2.0, 0.5));
        assert!(!path.exists());
        drop(r);
        // Given up without finishing: no destination, no temporary left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn deduplicates_and_throttles() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let mut r = Recorder::create(&path).unwrap();
        let map = MapSnapshot {
            cells: vec![CellState::Unknown, CellState::Free, CellState::Occupied],
            width: 3,
            height: 1,
            resolution: 0.05,
            origin: [-1.0, -2.0],
            landmarks: vec![("TEA".into(), [1.0, 1.0], 0.01)],
        };
        assert!(r.map(0, &map));
        assert!(!r.map(MAP_PERIOD_US - 1, &map), "within the period");
        assert!(r.map(MAP_PERIOD_US, &map));
        r.state(0, "explore");
        r.state(100_000, "explore");
        r.state(200_000, "aisle found");
        r.plan(0, &[]);
        r.plan(0, &[[0.0, 0.0], [1.0, 0.0]]);
        r.plan(100_000, &[[0.0, 0.0], [1.0, 0.0]]);
        r.plan(200_000, &[]);
        let aisle = Aisle {
            number: 1,
            axis: [[0.0, 0.0], [4.0, 0.0]],
            entrances: [[-0.5, 0.0], [4.5, 0.0]],
            ..Aisle::default()
        };
        r.aisles(0, &[aisle]);
        r.aisles(100_000, &[aisle]);
        r.people(0, &[]);
        r.people(0, &[[1.0, 1.0]]);
        let summary = r.finish().unwrap().file.unwrap();
        assert_eq!(summary.bytes, std::fs::metadata(&path).unwrap().len());
        let count = |t: &str| summary.messages.get(t).copied().unwrap_or(0);
        assert_eq!(count("/map"), 2);
        // The landmarks did not change between the two maps.
        assert_eq!(count("/landmarks"), 1);
        assert_eq!(count("/state"), 2);
        // The path, then its clearing; the leading empty plan and the repeat are not written.
        assert_eq!(count("/plan"), 2);
        assert_eq!(count("/aisles"), 1);
        assert_eq!(count("/people"), 1);

        let messages = read(&path);
        let (_, t, grid) = messages.iter().find(|(t, ..)| t == "/map").unwrap();
        assert_eq!(*t, 0);
        // Unknown, free, occupied → 50, 0, 100 → base64 of [0x32, 0x00, 0x64].
        assert_eq!(grid["data"], base64(&[50, 0, 100]));
        assert_eq!(grid["pose"]["position"]["x"], -1.0);
        let (_, _, plan) = messages.iter().find(|(t, ..)| t == "/plan").unwrap();
        assert_eq!(plan["poses"].as_array().unwrap().len(), 2);
        let (.., aisles) = messages.iter().find(|(t, ..)| t == "/aisles").unwrap();
        let entity = &aisles["entities"][0];
        assert_eq!(entity["lines"][0]["points"][1]["x"], 4.0);
        assert_eq!(entity["cubes"].as_array().unwrap().len(), 2);
        let (.., text) = messages.iter().find(|(t, ..)| t == "/landmarks").unwrap();
        assert_eq!(text["entities"][0]["texts"][0]["text"], "TEA");
    }

    #[test]
    fn scan_marks_invalid_beams_and_spans_the_beams() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scan.mcap");
        let mut r = Recorder::create(&path).unwrap();
        let geometry = ScanGeometry {
            angle_min: -1.0,
            angle_increment: 0.5,
            min_range: 0.1,
            max_range: 10.0,
            sensor_pose: Pose2::new(0.2, 0.0, 0.0),
        };
        let readings = [
            BeamReading::Range(1.5),
            BeamReading::NoReturn,
            BeamReading::Range(f32::NAN),
            BeamReading::Range(11.0),
            BeamReading::Range(0.05),
        ];
        r.scan(1_234_567, &geometry, &readings);
        r.finish().unwrap();
        let messages = read(&path);
        assert_eq!(messages.len(), 1);
        let (topic, t, scan) = &messages[0];
        assert_eq!(topic, "/scan");
        assert_eq!(*t, 1_234_567_000);
        assert_eq!(scan["timestamp"]["sec"], 1);
        assert_eq!(scan["timestamp"]["nsec"], 234_567_000);
        assert_eq!(scan["frame_id"], BASE_FRAME);
        assert_eq!(scan["end_angle"], 1.0);
        assert_eq!(scan["pose"]["position"]["x"], 0.2f32);
        let ranges: Vec<f64> = scan["ranges"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(ranges, [1.5, 0.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn missing_directory_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no/such/dir/run.mcap");
        let err = Recorder::create(&path).unwrap_err();
        assert_eq!(err.path(), Some(path.as_path()));
        assert!(err.to_string().contains("no/such/dir/run.mcap"), "{err}");
    }

    #[test]
    fn finish_replaces_an_older_recording_whole() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        std::fs::write(&path, b"an older recording").unwrap();
        let mut r = Recorder::create(&path).unwrap();
        r.state(0, "explore");
        // Until finished, the old file is what a reader sees.
        assert_eq!(std::fs::read(&path).unwrap(), b"an older recording");
        r.finish().unwrap();
        assert_eq!(read(&path).len(), 1);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
