//! # apprentice-viewer
//!
//! The live view: the bus served over the Foxglove WebSocket protocol
//! (Foxglove's SDK, `foxglove` crate), so Foxglove's "Open connection"
//! shows the arm as it moves.
//!
//! What it serves is what the recorder writes, from the same conversion
//! ([`apprentice_recorder::record::views_of`]): the same topics, schema
//! names and JSON, so a Foxglove layout made on a recording works live and
//! back. On top, every service is served as JSON of its fields by the
//! `shm_schemas` names ([`FIELDS_SUFFIX`]; the camera: its header), where
//! a recording has the exact `#[repr(C)]` bytes: Foxglove's Raw Messages
//! and Plot panels read them (the status, the traces, any raw field).
//!
//! [`ViewChannels`] owns one SDK channel per topic; [`ViewChannels::log`]
//! converts a sample only when a client subscribed to one of its topics,
//! so an idle viewer costs the bus copies and nothing more.

use std::collections::BTreeMap;
use std::sync::Arc;

use apprentice_recorder::catalog::{Service, View};
use apprentice_recorder::foxglove::{self as views, RobotInfo, SceneInfo};
use apprentice_recorder::record::{Received, Sample, exact_schema, views_of};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema};
use serde_json::{Value, json};

/// Suffix of the topic of a service's fields (`/apprentice/status/fields`).
pub const FIELDS_SUFFIX: &str = "/fields";

/// A channel could not be made.
#[derive(Debug, thiserror::Error)]
#[error("channel {topic}: {source}")]
pub struct ChannelError {
    /// The topic.
    pub topic: String,
    /// The SDK's error.
    #[source]
    pub source: foxglove::FoxgloveError,
}

/// What [`ViewChannels::log`] did with one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Logged {
    /// No client subscribed to any of the sample's topics.
    Unwatched,
    /// Sent as this many messages.
    Sent(usize),
    /// The sample cannot be shown (its fields channel, if any, still got it).
    Invalid,
}

/// One SDK channel per topic of the chosen services.
pub struct ViewChannels {
    views: BTreeMap<View, Arc<RawChannel>>,
    fields: BTreeMap<Service, Arc<RawChannel>>,
    robot: RobotInfo,
    scene: SceneInfo,
    /// Send every n-th camera image (0: none).
    camera_every: u32,
    camera_frames: u64,
    /// Wall clock minus CLOCK_MONOTONIC, ns: the log time of a message is
    /// its receive time on the wall clock, as in a recording.
    wall_minus_monotonic_ns: i64,
    scratch: Vec<u8>,
}

/// The topic of a service's fields.
pub fn fields_topic(s: Service) -> String {
    format!("{}{FIELDS_SUFFIX}", s.exact_topic())
}

impl ViewChannels {
    /// Channels for `services` in `ctx`: their Foxglove views (the camera
    /// also feeds `/tf`), and each one's fields channel.
    ///
    /// # Errors
    /// [`ChannelError`] when the SDK refuses a channel.
    pub fn new(
        ctx: &Arc<Context>,
        services: &[Service],
        robot: RobotInfo,
        scene: SceneInfo,
        camera_every: u32,
        wall_minus_monotonic_ns: i64,
    ) -> Result<Self, ChannelError> {
        let mut views = BTreeMap::new();
        let mut fields = BTreeMap::new();
        let build = |topic: &str, schema_name: &str, schema: &Value, service: &str| {
            let data = serde_json::to_vec(schema).unwrap_or_default();
            ChannelBuilder::new(topic)
                .context(ctx)
                .message_encoding(views::MESSAGE_ENCODING)
                .schema(Schema::new(schema_name, views::SCHEMA_ENCODING, data))
                .add_metadata("service", service)
                .build_raw()
                .map_err(|source| ChannelError {
                    topic: topic.to_owned(),
                    source,
                })
        };
        for &s in services {
            let mut vs = s.views().to_vec();
            if s == Service::CameraTop {
                vs.push(View::Transforms);
            }
            for v in vs {
                if views.contains_key(&v) {
                    continue;
                }
                let c = build(
                    v.topic(),
                    v.schema_name(),
                    &views::schema(v),
                    s.service_name(),
                )?;
                views.insert(v, c);
            }
            let (type_name, _) = exact_schema(s);
            let schema = json!({
                "title": type_name,
                "description": format!(
                    "Every field of {type_name} by its shm_schemas name (docs/SCHEMAS.md)"
                ),
                "type": "object",
            });
            let c = build(&fields_topic(s), &type_name, &schema, s.service_name())?;
            fields.insert(s, c);
        }
        Ok(Self {
            views,
            fields,
            robot,
            scene,
            camera_every,
            camera_frames: 0,
            wall_minus_monotonic_ns,
            scratch: Vec::new(),
        })
    }

    /// The topics served.
    pub fn topics(&self) -> Vec<String> {
        self.views
            .values()
            .chain(self.fields.values())
            .map(|c| c.topic().to_owned())
            .collect()
    }

    /// Whether a client watches any topic `s` feeds.
    fn watched(&self, s: Service) -> bool {
        let camera_tf = s == Service::CameraTop;
        s.views()
            .iter()
            .chain(camera_tf.then_some(&View::Transforms))
            .any(|v| self.views.get(v).is_some_and(|c| c.has_sinks()))
            || self.fields.get(&s).is_some_and(|c| c.has_sinks())
    }

    /// Sends `r` to the clients watching its topics.
    pub fn log(&mut self, r: &Received) -> Logged {
        let s = &r.sample;
        let service = s.service();
        let image_too = if matches!(s, Sample::Camera { .. }) {
            let every = u64::from(self.camera_every);
            let yes = every > 0 && self.camera_frames.is_multiple_of(every);
            self.camera_frames += 1;
            yes
        } else {
            false
        };
        if !self.watched(service) {
            return Logged::Unwatched;
        }
        let meta = PartialMetadata {
            log_time: Some(
                r.log_time_ns
                    .saturating_add_signed(self.wall_minus_monotonic_ns),
            ),
        };
        let mut sent = 0;
        if let Some(c) = self.fields.get(&service)
            && c.has_sinks()
        {
            sent += usize::from(send(c, &s.to_json(), &mut self.scratch, meta));
        }
        match views_of(s, &self.robot, &self.scene, image_too) {
            Ok(vs) => {
                for (view, value) in &vs {
                    if let Some(c) = self.views.get(view)
                        && c.has_sinks()
                    {
                        sent += usize::from(send(c, value, &mut self.scratch, meta));
                    }
                }
                Logged::Sent(sent)
            }
            Err(_) => Logged::Invalid,
        }
    }
}

/// Serialises `value` into `buf` and logs it on `c`; false if it does not
/// serialise (it always does: the views are built from finite numbers).
fn send(c: &RawChannel, value: &Value, buf: &mut Vec<u8>, meta: PartialMetadata) -> bool {
    buf.clear();
    if serde_json::to_writer(&mut *buf, value).is_err() {
        return false;
    }
    c.log_with_meta(buf, meta);
    true
}
